"""How the process runs: the thread wait policy and kernel cache (set before numba starts), and stop requests.

Imported first by the package's ``__init__``, before any module imports numba, because both
settings are read once: numba reads ``NUMBA_CACHE_DIR`` when its configuration loads, and the
OpenMP runtime reads its wait policy when its thread pool starts. Neither overrides what a user set.

The wait policy.
    Numba's default threading layer here is OpenMP (GNU libgomp). Between parallel regions its
    threads spin for 300,000 iterations before they sleep. On a quiet machine that saves a
    wake-up; on a busy one the spinning threads take the cores the working thread needs: with one
    other CPU-bound process on two cores a 10^4-agent RK4 step took 7 to 72 ms instead of 2 ms.
    Sleeping at once (``OMP_WAIT_POLICY=PASSIVE``) cures that but costs 2.4 times on a quiet
    machine at 10^4 agents (5.0 ms). A short spin, ``GOMP_SPINCOUNT=3000``, keeps the quiet speed
    (2.2 ms) and bounds the busy one (6 ms); docs/benchmarks.md, "A busy machine", has the table.
    It is set only when neither ``OMP_WAIT_POLICY`` nor ``GOMP_SPINCOUNT`` is (a user's choice
    wins; other OpenMP runtimes read their own variables).

The kernel cache.
    Kernels are compiled with ``cache=True``; numba writes the cache beside the source, or else
    in the user's cache directory, and raises ``RuntimeError: cannot cache function`` at import
    when neither is writable (a read-only site-packages and HOME, as in some containers). Then
    the cache goes to a directory of this user's under the system's temporary directory.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

#: Iterations an idle OpenMP thread spins before it sleeps (libgomp's default is 300,000).
SPIN_COUNT = 3000

__all__ = ["SPIN_COUNT", "configure", "cache_directory_needed", "request_stop", "stop_requested", "clear_stop"]

# A stop asked for by a signal (its number), honoured by the run at its next step: a handler that
# raised instead would interrupt compiled code mid-call (numba then reports a SystemError).
_stop: int | None = None


def request_stop(signum: int, _frame: object = None) -> None:
    """Signal handler: ask the run in progress to stop at its next step; a second signal stops at once."""
    global _stop
    if _stop is not None:
        raise KeyboardInterrupt  # asked twice: the user does not want to wait for the step
    _stop = int(signum)


def stop_requested() -> int | None:
    """The signal that asked for a stop, or None."""
    return _stop


def clear_stop() -> None:
    """Forget a stop request (the CLI, once a command has ended)."""
    global _stop
    _stop = None


def _writable(directory: Path) -> bool:
    """Whether files can be created in ``directory`` (made if missing), as numba's cache needs."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError:
        return False
    return True


def _user_cache() -> Path:
    """The per-user directory numba falls back to (its appdirs rule on Linux and macOS)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "numba"


def cache_directory_needed(package: Path, user_cache: Path) -> bool:
    """True when numba has nowhere to write its cache: neither beside the source nor per user."""
    return not _writable(package / "__pycache__") and not _writable(user_cache)


def configure(environ: os._Environ[str] | dict[str, str] | None = None) -> None:
    """Set the wait policy and, where needed, the cache directory, unless the user set them.

    Parameters
    ----------
    environ : mapping, optional
        The environment to edit (``os.environ`` by default; tests pass a dict).
    """
    env = os.environ if environ is None else environ
    if "OMP_WAIT_POLICY" not in env and "GOMP_SPINCOUNT" not in env:
        env["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    if "NUMBA_CACHE_DIR" not in env and cache_directory_needed(Path(__file__).parent, _user_cache()):
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        env["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / f"swarmfield-numba-{uid}")


configure()  # on import: the package's __init__ imports this module before any other

"""How the process runs: threads, their wait policy and the kernel cache (set before numba starts), and stop requests.

Imported first by the package's ``__init__``, before any module imports numba, because both
settings are read once: numba reads ``NUMBA_CACHE_DIR`` when its configuration loads, and the
OpenMP runtime reads its wait policy when its thread pool starts. Neither overrides what a user set.

The wait policy.
    Numba's default threading layer here is OpenMP (GNU libgomp). Between parallel regions its
    threads spin for 300,000 iterations before they sleep. On a quiet machine that saves a
    wake-up; on a busy one the spinning threads take the cores the working thread needs, and a
    step takes many times longer. Sleeping at once (``OMP_WAIT_POLICY=PASSIVE``) cures that but
    slows a quiet machine's small steps, which wake the pool often. A short spin,
    ``GOMP_SPINCOUNT=3000``, keeps the quiet speed and bounds the busy one (docs/benchmarks.md,
    "A busy machine: the OpenMP spin", has the measurements).
    It is set only when neither ``OMP_WAIT_POLICY`` nor ``GOMP_SPINCOUNT`` is (a user's choice
    wins; other OpenMP runtimes read their own variables).

Threads.
    The compiled kernels use every core by default. ``SWARMFIELD_THREADS=N`` (read here, before
    numba starts: it sizes numba's pool through ``NUMBA_NUM_THREADS``) or ``swarmfield --threads N``
    (:func:`set_threads`, at most the pool's size) sets how many. The threading layer is chosen,
    not left to what happens to be installed: OpenMP first (``NUMBA_THREADING_LAYER_PRIORITY``,
    unless the user set it or ``NUMBA_THREADING_LAYER``), whose idle spin is bounded as above,
    then numba's own workqueue; TBB last, as its idle threads spin on their own terms. A parallel
    region over a little work costs more than it saves: kernels run on one thread below
    :data:`PARALLEL_FROM` units of work (:func:`threads_for`; docs/benchmarks.md has the
    measurement).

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

#: The environment variable that sets the compiled kernels' thread count.
THREADS_VARIABLE = "SWARMFIELD_THREADS"

#: Layers in the order numba tries them (see the module doc).
LAYER_PRIORITY = "omp workqueue tbb"

#: Below this much work (agent-neighbour pairs of one call), a kernel runs on one thread.
PARALLEL_FROM = 4096

__all__ = [
    "SPIN_COUNT",
    "THREADS_VARIABLE",
    "PARALLEL_FROM",
    "configure",
    "cache_directory_needed",
    "request_stop",
    "stop_requested",
    "clear_stop",
    "pid_alive",
    "threads_from_environment",
    "set_threads",
    "threads_for",
    "kernel_array",
    "kernel_args",
]

# A stop asked for by a signal (its number), honoured by the run at its next step: a handler that
# raised instead would interrupt compiled code mid-call (numba then reports a SystemError).
_stop: int | None = None


def request_stop(signum: int, _frame: object = None) -> None:
    """Signal handler: ask the run in progress to stop at its next step; a second signal stops at once."""
    global _stop
    if _stop is not None:
        # Asked twice: the user does not want to wait for the step. The latest signal is the one
        # said and the exit code's (128 + it), wherever either is read.
        _stop = int(signum)
        stop = KeyboardInterrupt()
        stop.signum = _stop
        raise stop
    _stop = int(signum)


def stop_requested() -> int | None:
    """The signal that asked for a stop, or None."""
    return _stop


def clear_stop() -> None:
    """Forget a stop request (the CLI, once a command has ended)."""
    global _stop
    _stop = None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this machine runs: signal 0 reaches it, or it exists and is another
    user's (PermissionError), which counts as running: not ours to judge. Zero and negative
    numbers name process groups (-1: every process), never one process: False."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except PermissionError:
        return True
    except (OSError, OverflowError):  # ProcessLookupError, or a pid out of range
        return False
    return True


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


def threads_from_environment(environ=None) -> int | None:
    """``SWARMFIELD_THREADS`` as a thread count, None when unset; ValueError naming it when not a positive integer."""
    env = os.environ if environ is None else environ
    text = env.get(THREADS_VARIABLE)
    if text is None or not text.strip():
        return None
    try:
        n = int(text)
    except ValueError:
        raise ValueError(f"{THREADS_VARIABLE}: expected a positive whole number of threads, got {text!r}") from None
    if n < 1:
        raise ValueError(f"{THREADS_VARIABLE}: expected a positive whole number of threads, got {text!r}")
    return n


def set_threads(n: int) -> None:
    """Run the compiled kernels on ``n`` threads from now on (at most the pool's size, see the module doc)."""
    import numba

    most = numba.config.NUMBA_NUM_THREADS
    if not 1 <= n <= most:
        raise ValueError(f"--threads: must be between 1 and {most} (the threads numba started with), got {n}")
    numba.set_num_threads(n)


class threads_for:
    """Context: one thread for the kernels inside when ``work`` is below :data:`PARALLEL_FROM`, else as set."""

    def __init__(self, work: int):
        self.serial = work < PARALLEL_FROM
        self.before = None

    def __enter__(self):
        if self.serial:
            import numba

            self.before = numba.get_num_threads()
            if self.before != 1:
                numba.set_num_threads(1)
        return self

    def __exit__(self, *exc):
        if self.before is not None and self.before != 1:
            import numba

            numba.set_num_threads(self.before)
        return False


def kernel_array(a, dtype=None, shape: tuple | None = None):
    """``a`` as a C-contiguous, writable array (of ``dtype`` where given, broadcast to ``shape``
    where given) for a compiled kernel.

    Numba compiles a kernel once for each type of its arguments, and an array's type includes its
    read-only flag: a view made by ``np.broadcast_to`` is read-only and ``np.ascontiguousarray``
    returns it as it is when it is already contiguous. The same kernel then compiled twice, once
    for each flag, on whichever inputs a run happened to broadcast (each second compilation cost
    1 to 10 s of a cold start). An input already of ``shape`` is not broadcast (that would make it
    a read-only view, then a copy); only a read-only, non-contiguous or broadcast one is copied.
    """
    import numpy as np

    out = np.asarray(a, dtype=dtype)
    if shape is not None and out.shape != tuple(shape):
        out = np.broadcast_to(out, shape)
    out = np.ascontiguousarray(out)
    return out if out.flags.writeable else out.copy()


def kernel_args(args: tuple) -> tuple:
    """``args`` with every array made a :func:`kernel_array` (scalars as they are)."""
    import numpy as np

    return tuple(kernel_array(a) if isinstance(a, np.ndarray) else a for a in args)


def configure(environ: os._Environ[str] | dict[str, str] | None = None) -> None:
    """Set the wait policy, the threading layer's order, the thread count and, where needed, the
    cache directory, unless the user set them.

    Parameters
    ----------
    environ : mapping, optional
        The environment to edit (``os.environ`` by default; tests pass a dict).
    """
    env = os.environ if environ is None else environ
    if "OMP_WAIT_POLICY" not in env and "GOMP_SPINCOUNT" not in env:
        env["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    if "NUMBA_THREADING_LAYER" not in env and "NUMBA_THREADING_LAYER_PRIORITY" not in env:
        env["NUMBA_THREADING_LAYER_PRIORITY"] = LAYER_PRIORITY
    try:
        threads = threads_from_environment(env)
    except ValueError:
        threads = None  # the CLI reports it (one line, exit 2); the library ignores it
    if threads is not None and "NUMBA_NUM_THREADS" not in env:
        env["NUMBA_NUM_THREADS"] = str(threads)
    if "NUMBA_CACHE_DIR" not in env and cache_directory_needed(Path(__file__).parent, _user_cache()):
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        env["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / f"swarmfield-numba-{uid}")


def _fork_warning() -> str | None:
    """Why a fork of this process now cannot run the compiled kernels (None: it can): numba's OpenMP
    layer refuses to run in a child forked after it started (GNU libgomp is not fork-safe)."""
    import sys

    numba = sys.modules.get("numba")
    if numba is None:
        return None
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run: the layer is not started
        return None
    if layer != "omp":
        return None
    return (
        "this process has run swarmfield's compiled kernels on GNU OpenMP, which a forked child cannot "
        "use (it stops with 'fork() called from a process already using GNU OpenMP'): start worker "
        "processes with the 'spawn' or 'forkserver' method (Gymnasium: AsyncVectorEnv(..., context='spawn'))"
    )


_fork_warned = False


def _before_fork() -> None:
    global _fork_warned
    if _fork_warned:
        return
    why = _fork_warning()
    if why is not None:
        import warnings

        _fork_warned = True
        warnings.warn(why, RuntimeWarning, stacklevel=2)  # runtime sits below swarmfield.errors


configure()  # on import: the package's __init__ imports this module before any other
if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_before_fork)

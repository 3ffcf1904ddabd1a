"""One writer per study folder: a lock file held while a sweep writes there.

Two sweeps on one ``--out`` would remove each other's temporary fragments and rewrite each other's
study record. The first takes an exclusive ``flock`` on ``DIR/_lock`` for as long as it writes;
a second is refused at once, in one line, before it writes anything. The lock is the open file's,
not the file's: a writer killed by SIGKILL releases it with its process, and the file left behind
(``_lock``: Parquet readers skip names that start with an underscore) locks nothing.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from swarmfield.errors import ScenarioError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock (one writer is then the user's to ensure)
    fcntl = None

__all__ = ["LOCK_FILE", "folder_lock"]

LOCK_FILE = "_lock"


@contextlib.contextmanager
def folder_lock(folder: Path, what: str = "sweep") -> Iterator[None]:
    """Hold ``folder``'s lock (the folder is made if missing); :class:`ScenarioError` on ``--out``
    when another process holds it."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:  # a read-only folder or disk: nothing can be written there
        raise ScenarioError("--out", f"cannot write in {folder}: {exc.strerror or exc}") from None
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
                raise ScenarioError(
                    "--out",
                    f"{folder} is in use by another {what} ({holder}); wait for it to finish, then run "
                    "the same command to go on, or give another folder",
                ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock

"""Finished rows of a study that writes its output only at the end (``degrade``, ``compare``), kept
as they finish.

Each finished run's row is one small JSON file in a folder beside ``--out``
(``.OUT.swarmfield-rows``), written to a temporary name and renamed, so a study killed at any point,
even by SIGKILL, leaves only whole rows. A row's file is named by a hash of everything its run
depends on (the swarmfield version, the run's identity and its scenario and values), so the
same command run again takes the rows it finds instead of running them again, and a row of another
command is never taken. Once the whole output is written the folder is removed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from pathlib import Path

from swarmfield.studies.rows import Row
from swarmfield.version import __version__
from swarmfield.view.output import new_file_beside

__all__ = ["RowJournal", "JOURNAL_TAG"]

JOURNAL_TAG = ".swarmfield-rows"


class RowJournal:
    """The finished rows of the study writing ``out``, in :attr:`folder` beside it."""

    def __init__(self, out: str | Path):
        out = Path(out)
        self.folder = out.absolute().parent / f".{out.name}{JOURNAL_TAG}"

    @staticmethod
    def key(identity: dict) -> str:
        """The name of a run's row: 24 hex digits of the SHA-256 of ``identity`` (with the version)."""
        text = json.dumps({"version": __version__, **identity}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def get(self, key: str) -> Row | None:
        """The row kept under ``key``, or None (never kept, or not whole: then its run runs again)."""
        try:
            values = json.loads((self.folder / f"row-{key}.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return Row(**values) if isinstance(values, dict) else None

    def get_array(self, key: str):
        """The array kept with the row under ``key`` (a cell's trajectory for its figure), or None."""
        import numpy as np

        try:
            return np.load(self.folder / f"row-{key}.npy", allow_pickle=False)
        except (OSError, ValueError):
            return None

    def put(self, key: str, row: Row, array=None) -> None:
        """Keep ``row`` under ``key``, whole or not at all, and ``array`` with it: the array first, so a
        row's file is there only when all it needs is."""
        import numpy as np

        self.folder.mkdir(exist_ok=True)
        if array is not None:
            self._replace(self.folder / f"row-{key}.npy", lambda fh: np.save(fh, np.asarray(array), allow_pickle=False))
        text = json.dumps(row.to_dict(), default=_plain).encode("utf-8")
        self._replace(self.folder / f"row-{key}.json", lambda fh: fh.write(text))

    @staticmethod
    def _replace(path: Path, write) -> None:
        """Write ``path`` whole through a new file of a unique name beside it (created exclusively, so a
        link planted in the folder is never written through), then rename it into place."""
        fd, tmp = new_file_beside(path, ".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                write(fh)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def __len__(self) -> int:
        return len(list(self.folder.glob("row-*.json"))) if self.folder.is_dir() else 0

    def clear(self) -> None:
        """Remove the kept rows: the whole output holds them now."""
        if self.folder.is_dir() and not self.folder.is_symlink():
            shutil.rmtree(self.folder, ignore_errors=True)
        elif self.folder.is_symlink():
            with contextlib.suppress(OSError):
                self.folder.unlink()


def _plain(value):
    """A NumPy scalar as the Python number it holds (JSON has no numpy.int64); anything else as text."""
    return value.item() if hasattr(value, "item") else str(value)

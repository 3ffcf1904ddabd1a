"""A progress bar for long study commands, on a terminal only (rich).

Shown when stdout is a terminal and the command prints its normal output; with ``--json`` or when
piped, nothing is drawn, so the output is the same as without it. It goes to stderr.
"""

from __future__ import annotations

import sys

__all__ = ["RunProgress", "progress_for"]


class RunProgress:
    """Runs done of total, failures, rate and ETA (``start``/``advance`` as :func:`~swarmfield.studies.sweep.sweep` calls them)."""

    def __init__(self, label: str):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.progress = Progress(
            TextColumn(f"{label}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("runs, {task.fields[errors]} failed, {task.fields[rate]}"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=False,
        )
        self.task = None
        self.errors = 0
        self.count = 0
        self.t0 = None

    def start(self, total: int, done: int) -> None:
        import time

        self.t0 = time.perf_counter()
        self.progress.start()
        self.task = self.progress.add_task("runs", total=total, completed=done, errors=0, rate="")

    def advance(self, ok: int, errors: int) -> None:
        import time

        self.errors += errors
        self.count += ok + errors
        rate = self.count / max(time.perf_counter() - self.t0, 1e-9)
        self.progress.update(self.task, advance=ok + errors, errors=self.errors, rate=f"{rate:.1f}/s")

    def stop(self) -> None:
        if self.task is not None:
            self.progress.stop()


def progress_for(label: str, quiet: bool) -> RunProgress | None:
    """A bar for ``label``, or None where none is drawn (``quiet``, or stdout is not a terminal)."""
    if quiet or not sys.stdout.isatty():
        return None
    return RunProgress(label)

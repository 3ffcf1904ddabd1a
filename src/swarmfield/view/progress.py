"""Progress bars for every long command, on a terminal only (rich).

:class:`Bars` is the engine's :class:`~swarmfield.engine.progress.Progress` protocol drawn: the
command line passes it when stdout is a terminal and neither ``--quiet`` nor ``--json`` was given
(:func:`bars_for`), so piped and ``--json`` output is exactly what it is without a bar; otherwise
:data:`~swarmfield.engine.progress.SILENT`. The bars go to stderr, each section on its own line
with its rate and time remaining.
"""

from __future__ import annotations

import sys
import time

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

from swarmfield.engine.progress import SILENT, Silent

__all__ = ["Bars", "bars_for"]


class Bars:
    """One rich bar per section, with its count, rate and ETA, drawn on stderr."""

    def __init__(self, label: str):
        self.label = label
        self.progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[count]}"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            refresh_per_second=8,
        )
        self.task = None
        self.started = False
        self._last = 0.0

    def section(self, label: str, total: float, unit: str = "runs") -> None:
        if not self.started:
            self.progress.start()
            self.started = True
        if self.task is not None:  # the previous section is done: show it full
            task = self.progress.tasks[-1]
            self.progress.update(self.task, completed=task.total, count=self._count(task.total, task.total))
        self.unit = unit
        self.task = self.progress.add_task(f"{self.label}: {label}", total=max(float(total), 1e-12), count="")
        self._last = 0.0

    def _count(self, done: float, total: float) -> str:
        if self.unit == "s":
            return f"{done:.3g} of {total:.3g} s simulated"
        return f"{int(done)} of {int(total)} {self.unit}"

    def advance(self, amount: float = 1.0) -> None:
        if self.task is None:
            return
        task = self.progress.tasks[-1]
        done = min(task.completed + amount, task.total)
        now = time.monotonic()
        # a run advances its bar every step: redraw the text at most 20 times a second
        if now - self._last >= 0.05 or done >= task.total:
            self._last = now
            self.progress.update(self.task, completed=done, count=self._count(done, task.total))
        else:
            self.progress.update(self.task, completed=done)

    def close(self) -> None:
        if self.started:
            if self.task is not None:
                task = self.progress.tasks[-1]
                self.progress.update(self.task, count=self._count(task.completed, task.total))
            self.progress.stop()
            self.started = False


def bars_for(label: str, quiet: bool) -> Bars | Silent:
    """Bars for ``label`` on a terminal; :data:`SILENT` with ``quiet`` (``--quiet``, ``--json``) or a pipe."""
    if quiet or not sys.stdout.isatty():
        return SILENT
    return Bars(label)

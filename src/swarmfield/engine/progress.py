"""What the engine asks of whatever watches a run: protocols of its own, so it imports no display.

An observer (:class:`Observer`) gets ``update(samples)`` with every block of samples, in order.

A library function that can take long accepts ``progress``: any object with
``section(label, total, unit)`` (a new bar: ``total`` of ``unit``, e.g. runs or
simulated seconds), ``advance(amount)`` and ``close()`` (the :class:`Progress`
protocol). :data:`SILENT` is the default and does nothing; the bars a terminal
shows are :class:`swarmfield.view.progress.Bars`, which the command line passes.

:class:`SimulatedTime` is an observer of a run that advances a progress in simulated seconds.
"""

from __future__ import annotations

from typing import Protocol

from swarmfield.metrics.sample import Samples

__all__ = ["Observer", "Progress", "Silent", "SILENT", "SimulatedTime"]


class Observer(Protocol):
    """The contract of whatever watches a run: ``update(samples)`` with every block, in order.

    An observer that keeps per-agent state in the engine's order also has ``permute(perm)``
    (new internal k is old internal perm[k]), called when the engine reorders its agents.
    """

    def update(self, samples: Samples) -> None: ...


class Progress(Protocol):
    """Whatever shows a long call's progress: sections of a total, advanced as the work is done."""

    def section(self, label: str, total: float, unit: str = "runs") -> None: ...

    def advance(self, amount: float = 1.0) -> None: ...

    def close(self) -> None: ...


class Silent:
    """Progress that is not shown (the library's default)."""

    def section(self, label: str, total: float, unit: str = "runs") -> None:
        pass

    def advance(self, amount: float = 1.0) -> None:
        pass

    def close(self) -> None:
        pass


SILENT = Silent()


class SimulatedTime:
    """A run's observer that advances ``progress`` by the simulated time of each block of samples."""

    def __init__(self, progress: Progress, label: str, duration: float):
        self.progress = progress
        self.t = 0.0
        progress.section(label, duration, unit="s")

    def update(self, samples: Samples) -> None:
        t = float(samples.t[-1])
        if t > self.t:
            self.progress.advance(t - self.t)
            self.t = t

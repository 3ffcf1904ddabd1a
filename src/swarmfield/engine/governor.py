"""How many threads a large run's steps use, chosen while it runs by timing them.

On a quiet machine a large swarm's step is fastest on every thread. When another process holds
a core, a parallel region waits for its slowest thread, the one that shares that core, and the
step can take longer than on one thread alone (docs/benchmarks.md, "Contention", measures it on
2 cores with one CPU-bound process beside the run). No setting is right for both, and the load changes during a
run, so the :class:`ThreadGovernor` measures: every :data:`PERIOD` steps it times
:data:`PROBE` steps at the other count (one thread, or all of them again) and keeps whichever
ran faster than the recent steps by :data:`MARGIN`. The thread count changes the time, never
the numbers (the kernels' results do not depend on it; ``tests/engine/test_governor.py``).
"""

from __future__ import annotations

import time
from collections import deque

import numba
import numpy as np

__all__ = ["ThreadGovernor", "PERIOD", "FIRST_PROBE", "PROBE", "MARGIN", "GOVERN_FROM"]

#: Steps between two probes of the other thread count (the first comes after :data:`FIRST_PROBE`).
PERIOD = 40
FIRST_PROBE = 5
#: Steps timed at the other count in one probe.
PROBE = 2
#: The other count is kept when its probe is faster than the recent median by this factor.
MARGIN = 0.85
#: Agents (all swarms together) from which a run is governed: below, a step is too short to time well.
GOVERN_FROM = 2000


class ThreadGovernor:
    """Times each step (``begin``, ``end``) and switches between all threads and one (module doc).

    Parameters
    ----------
    enabled : whether to govern at all (the run is large, and has more than one thread to use).
    """

    def __init__(self, enabled: bool = True):
        self.most = numba.get_num_threads()
        self.enabled = enabled and self.most > 1
        self.current = self.most
        self.recent: deque[float] = deque(maxlen=8)
        self.steps = 0
        self.next_probe = FIRST_PROBE
        self.trial = 0
        self.trial_times: list[float] = []
        self.switches = 0
        self._t0 = 0.0

    @classmethod
    def for_run(cls, agents: int) -> ThreadGovernor:
        """A governor for a run of ``agents`` agents in all (off below :data:`GOVERN_FROM`)."""
        return cls(enabled=agents >= GOVERN_FROM)

    @property
    def other(self) -> int:
        return 1 if self.current == self.most else self.most

    def begin(self) -> None:
        """Before a step: start a probe when one is due, and the step's clock."""
        if not self.enabled:
            return
        if self.trial == 0 and self.steps >= self.next_probe and len(self.recent) >= 3:
            self.trial = PROBE
            self.trial_times = []
            numba.set_num_threads(self.other)
        self._t0 = time.perf_counter()

    def end(self) -> None:
        """After a step: its time, and at the end of a probe the decision."""
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self._t0
        self.steps += 1
        if self.trial == 0:
            self.recent.append(elapsed)
            return
        self.trial_times.append(elapsed)
        self.trial -= 1
        if self.trial:
            return
        self.next_probe = self.steps + PERIOD
        if min(self.trial_times) < MARGIN * float(np.median(self.recent)):
            self.current = self.other  # the probe's count is already set
            self.recent.clear()
            self.recent.extend(self.trial_times)
            self.switches += 1
        else:
            numba.set_num_threads(self.current)

    def close(self) -> None:
        """Give the process back the thread count it had."""
        if self.enabled:
            numba.set_num_threads(self.most)

"""What followed each scheduled fault (:mod:`swarmfield.dynamics.faults`).

Per fault: ``kind``, ``agents``, ``onset`` (s, the first sample t_n >= at); ``violating_pairs``:
every pair with a faulty agent of this fault that came closer than its security distance at or
after the onset; ``reconvergence_time``: seconds from the onset until every agent with no fault
in the scenario is within the convergence tolerance of the final target for the rest of the run
(None if that never happens, 0 if it already was).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarmfield.dynamics.faults import FaultSchedule
from swarmfield.metrics.base import Metric, MetricContext, evaluate_record
from swarmfield.metrics.sample import Samples

if TYPE_CHECKING:
    from swarmfield.record.result import SimulationResult

__all__ = ["FaultResponse", "fault_response"]


class FaultResponse(Metric):
    """``fault_response``: per fault, the numbers of the module docstring ([] without faults)."""

    keys = ("fault_response",)
    structured = frozenset(keys)

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.faults = [] if ctx.scenario is None else list(ctx.scenario.faults)
        N, B = ctx.N, ctx.B
        self.healthy = FaultSchedule.of(self.faults, N, ctx.dt).healthy
        self.onset = [int(np.ceil(f.at / ctx.dt - 1e-9)) for f in self.faults]  # the first sample t_n >= at
        self.members = [np.isin(np.arange(N), f.agents) for f in self.faults]
        self.pairs = [[np.zeros(0, dtype=np.int64) for _ in self.faults] for _ in range(B)]
        self.last_bad = np.full(B, -1)  # last sample at which the healthy agents were not re-converged
        self.samples = 0

    def update(self, s: Samples) -> None:
        if not self.faults:
            return
        healthy = self.healthy if s.ids is None else self.healthy[s.ids]
        e = s.v - s.v_target
        ee = np.where(healthy, np.einsum("sbnk,sbnk->sbn", e, e), 0.0)
        err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=2, initial=0.0)  # (S, B)
        bad = (err > self.ctx.eps) | (s.target_index != len(self.ctx.targets) - 1)
        last = s.S - 1 - np.argmax(bad[::-1], axis=0)
        self.last_bad = np.where(bad.any(axis=0), s.n[last], self.last_bad)
        self.samples = int(s.n[-1]) + 1
        if self.ctx.N < 2:
            return
        N = self.ctx.N
        if not s.inside.any():  # no search at samples with nobody inside
            return
        rows = s.pairs
        lo, hi = rows[:, 2] // N, rows[:, 2] % N
        for f, (member, start) in enumerate(zip(self.members, self.onset)):
            hit = (s.n[rows[:, 0]] >= start) & (member[lo] | member[hi])
            for b in np.unique(rows[hit, 1]):
                self.pairs[b][f] = np.union1d(self.pairs[b][f], rows[hit & (rows[:, 1] == b), 2])

    def result(self, b: int, ids=None) -> dict:
        out = []
        last_bad = int(self.last_bad[b])
        for f, fault in enumerate(self.faults):
            start = self.onset[f]
            if start >= self.samples or last_bad == self.samples - 1:
                t_re = None
            else:
                t_re = 0.0 if last_bad < start else (last_bad + 1 - start) * self.ctx.dt
            N = self.ctx.N
            out.append(
                {
                    "kind": fault.kind,
                    "agents": list(fault.agents),
                    "onset": start * self.ctx.dt + 0.0,
                    "violating_pairs": [[int(k // N), int(k % N)] for k in self.pairs[b][f]],
                    "reconvergence_time": t_re,
                }
            )
        return {"fault_response": out}


def fault_response(result: SimulationResult) -> list[dict]:
    """:class:`FaultResponse` of a whole record."""
    return evaluate_record(result, ["fault_response"]).fault_response

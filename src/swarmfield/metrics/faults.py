"""What followed each scheduled fault (:mod:`swarmfield.dynamics.faults`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarmfield.dynamics.faults import FaultSchedule
from swarmfield.metrics.sample import Sample
from swarmfield.scenario.targets import target_velocities

if TYPE_CHECKING:
    from swarmfield.results.result import SimulationResult

__all__ = [
    "fault_response",
    "OnlineFaultResponse",
]


def fault_response(result: SimulationResult) -> list[dict]:
    """What followed each scheduled fault (:mod:`swarmfield.faults`); [] without faults.

    Per fault: ``kind``, ``agents``, ``onset`` (s, the first sample t_n >= at);
    ``violating_pairs``: pairs with a faulty agent of this fault that came closer than their
    security distance at or after the onset; ``reconvergence_time``: seconds from the onset until
    every agent with no fault in the scenario is within the convergence tolerance of the final
    target for the rest of the run (None if that never happens, 0 if it already was).
    """
    faults = getattr(result.scenario, "faults", None) or []
    if not faults:
        return []
    sched = FaultSchedule.of(faults, result.n_agents, result.dt)
    healthy = sched.healthy
    e = (result.velocities - target_velocities(result))[:, healthy]
    err = np.einsum("snk,snk->sn", e, e).max(axis=1) if healthy.any() else np.zeros(len(result.t))
    ok = (err <= result.convergence_tolerance) & (result.target_index == len(result.targets) - 1)
    x, c = result.positions, result.security_distance
    out = []
    for f in faults:
        onset = float(np.ceil(f.at / result.dt - 1e-9) * result.dt) + 0.0
        after = result.t >= onset - 1e-12
        pairs = set()
        for a in f.agents:
            r = x[after][:, [a], :] - x[after]
            d = np.sqrt(np.einsum("snk,snk->sn", r, r))
            close = (d < np.maximum(c[a], c)[None, :]).any(axis=0)
            close[a] = False
            pairs.update(tuple(sorted((int(a), int(b)))) for b in np.flatnonzero(close))
        tail = ok[after]
        if not tail.size or not tail[-1]:
            t_re = None
        else:
            bad = np.flatnonzero(~tail)
            t_re = 0.0 if not len(bad) else float(result.t[after][bad[-1] + 1] - onset)
        out.append(
            {
                "kind": f.kind,
                "agents": list(f.agents),
                "onset": onset,
                "violating_pairs": sorted(pairs),
                "reconvergence_time": t_re,
            }
        )
    return out


class OnlineFaultResponse:
    """:func:`fault_response` accumulated step by step (runs that keep only part of the record).

    The same numbers, except ``violating_pairs``: the nearest-neighbour pairs with a faulty agent
    found closer than their security distance (a subset of the offline list). Arrays passed to
    :meth:`update` are in the simulator's internal order; ``ids`` maps internal index -> agent.
    """

    def __init__(self, faults, n_agents: int, B: int, dt: float, eps: float, last_target: int):
        sched = FaultSchedule.of(faults, n_agents, dt)
        self.faults, self.N, self.dt, self.eps, self.last = faults, n_agents, dt, eps, last_target
        self.healthy = sched.healthy
        self.onset = [int(np.ceil(f.at / dt - 1e-9)) for f in faults]  # the first sample t_n >= at
        self.members = [np.zeros(n_agents, dtype=bool) for _ in faults]
        for m, f in zip(self.members, faults):
            m[list(f.agents)] = True
        self.pairs = [[np.zeros(0, dtype=np.int64) for _ in faults] for _ in range(B)]
        self.last_bad = np.full(B, -1)  # last sample at which the healthy agents were not re-converged
        self.samples = 0

    def update(self, sample: Sample) -> None:
        """Fold in a :class:`~swarmfield.metrics.sample.Sample` (internal order)."""
        n, v, vt, tidx, ids = sample.n, sample.v, sample.v_target, sample.target_index, sample.ids
        two = v.shape[1] >= 2
        inside = sample.inside if two else None
        j = sample.nearest if two else None
        healthy = self.healthy if ids is None else self.healthy[ids]
        e = v - vt
        ee = np.where(healthy[None], np.einsum("bnk,bnk->bn", e, e), 0.0)
        err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=1, initial=0.0)
        bad = (err > self.eps) | (np.asarray(tidx) != self.last)
        self.last_bad = np.where(bad, n, self.last_bad)
        if inside is not None:
            for b in np.flatnonzero(inside.any(axis=1)):
                p = np.flatnonzero(inside[b])
                q = j[b, p]
                if ids is not None:
                    p, q = ids[p], ids[q]
                for f, (member, start) in enumerate(zip(self.members, self.onset)):
                    if n < start:
                        continue
                    hit = member[p] | member[q]
                    if hit.any():
                        keys = np.minimum(p[hit], q[hit]).astype(np.int64) * self.N + np.maximum(p[hit], q[hit])
                        self.pairs[b][f] = np.union1d(self.pairs[b][f], keys)
        self.samples = n + 1

    def summary(self, b: int) -> list[dict]:
        """Per fault, as :func:`fault_response` gives it."""
        out = []
        for f, fault in enumerate(self.faults):
            start = self.onset[f]
            last_bad = int(self.last_bad[b])
            if start >= self.samples or last_bad == self.samples - 1:
                t_re = None
            else:
                t_re = 0.0 if last_bad < start else (last_bad + 1 - start) * self.dt
            pairs = [(int(k // self.N), int(k % self.N)) for k in self.pairs[b][f]]
            out.append(
                {
                    "kind": fault.kind,
                    "agents": list(fault.agents),
                    "onset": start * self.dt + 0.0,
                    "violating_pairs": sorted(pairs),
                    "reconvergence_time": t_re,
                }
            )
        return out

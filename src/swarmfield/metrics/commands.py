"""What followed each command of the timeline (or each ``targets`` entry): see :mod:`swarmfield.scenario.targets`.

Per command: its onset, the re-alignment time, the overshoot, the violating
pairs, the control effort and, under a formation shape, the formation time
and error. :func:`command_response` reads a whole record;
:class:`OnlineCommandResponse` accumulates the same numbers step by step.
"""

from __future__ import annotations

import numpy as np

from swarmfield.laws.shapes import shape_error
from swarmfield.metrics.distances import closest_pairs_of
from swarmfield.metrics.sample import Sample
from swarmfield.scenario.targets import command_kind, entry_velocity, target_velocities

__all__ = ["command_response", "OnlineCommandResponse"]


def _velocity_error(result, k: int, samples: slice) -> np.ndarray:
    """max_i |v_i - v*_i|^2 under entry k at the given samples (whichever entry was in force), (S',)."""
    v = result.velocities[samples]
    vstar = entry_velocity(
        result.scenario, result.targets, getattr(result, "formation", None), k, result.positions[samples]
    )
    e = v - vstar
    err = np.einsum("snk,snk->sn", e, e)
    return np.where(np.isnan(err), 0.0, err).max(axis=1) if err.shape[1] else np.zeros(len(v))


def command_response(result) -> list[dict]:
    """Per command (or target entry), what followed it; see the module docstring. Needs the whole record."""
    scn = result.scenario
    entries = scn.targets
    vstar = target_velocities(result)
    eps = result.convergence_tolerance
    a = np.sqrt(np.einsum("snk,snk->sn", result.acceleration, result.acceleration))
    x, c = result.positions, result.security_distance
    out = []
    plan = getattr(result, "formation", None)
    for k, tgt in enumerate(entries):
        kind = command_kind(scn, k)
        on = np.flatnonzero(result.target_index == k)
        if not len(on):
            out.append(
                {
                    "index": k,
                    "kind": kind,
                    "onset": None,
                    "realignment_time": None,
                    "overshoot": None,
                    "violating_pairs": [],
                    "effort": None,
                    "formation_time": None,
                    "formation_error": None,
                }
            )
            continue
        s0, s1 = int(on[0]), int(on[-1])
        onset = float(result.t[s0])
        window = slice(s0, s1 + 1)
        # "to the end of the command": up to the sample at which the next one took over, judged under this one
        judged = slice(s0, min(s1 + 2, len(result.t)))
        err = _velocity_error(result, k, judged)
        ok = err <= eps
        bad = np.flatnonzero(~ok)
        realign = None if not ok[-1] else (0.0 if not len(bad) else float(result.t[s0 + bad[-1] + 1] - onset))
        overshoot = None
        if tgt.waypoint is None and k > 0 and entries[k - 1].waypoint is None:
            change = vstar[s0] - result.targets[k - 1]  # (N, 3): the previous v* broadcast or per agent
            size = np.sqrt(np.einsum("nk,nk->n", change, change))
            moved = size > 0
            if moved.any():
                u = change[moved] / size[moved, None]
                e = result.velocities[window] - vstar[window]
                past = np.einsum("snk,nk->sn", e[:, moved], u) / size[moved]
                overshoot = float(max(0.0, np.nanmax(past)))
        pairs = []
        if x.shape[1] >= 2:
            bad = closest_pairs_of(x[window], c)[3]
            pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(bad, 1)))]
        t = result.t[window]
        aw = a[window]
        effort = float(np.mean(np.sum(0.5 * (aw[1:] + aw[:-1]) * np.diff(t)[:, None], axis=0))) if len(t) > 1 else 0.0
        shaped = None
        if plan is not None and result.complete and plan.has_shape[k]:
            shaped = shape_error(result.positions[judged], np.full(judged.stop - s0, k), plan)
        formed = None if shaped is None else shaped <= plan.tolerance[k]
        off = None if formed is None else np.flatnonzero(~formed)
        formation_time = (
            None
            if formed is None or not formed[-1]
            else (0.0 if not len(off) else float(result.t[s0 + off[-1] + 1] - onset))
        )
        out.append(
            {
                "index": k,
                "kind": kind,
                "onset": onset,
                "realignment_time": realign,
                "overshoot": overshoot,
                "violating_pairs": pairs,
                "effort": effort,
                "formation_time": formation_time,
                "formation_error": None if shaped is None else float(shaped[-1]),
            }
        )
    return out


class OnlineCommandResponse:
    """:func:`command_response` accumulated step by step, for runs that keep only part of the record.

    The engine hands it every sample; the numbers are those of
    :func:`command_response` on the whole record, except ``violating_pairs``,
    which lists the nearest-neighbour pairs found closer than their
    security distance (a subset of the offline list, as for the run's own
    ``violating_pairs``). Arrays are in the simulator's internal agent order;
    ``ids`` maps internal index -> agent index.
    """

    def __init__(self, scn, plan, B: int, N: int, targets: np.ndarray, eps: float, dt: float):
        K = len(scn.targets)
        self.scn, self.plan, self.targets, self.eps, self.dt, self.N = scn, plan, targets, eps, dt, N
        self.onset = np.full((B, K), -1)  # first sample under command k
        self.judged = np.full((B, K), -1)  # last sample judged under k (its own, then the take-over sample)
        self.bad_v = np.full((B, K), -1)  # last judged sample with the velocity not realigned
        self.bad_shape = np.full((B, K), -1)  # ... with the shape not held
        self.last_v_ok = np.zeros((B, K), dtype=bool)
        self.shape_end = np.full((B, K), np.nan)
        self.effort = np.zeros((B, K))
        self.overshoot = np.full((B, K), -np.inf)
        self.pairs: list[list[np.ndarray]] = [[np.zeros(0, dtype=np.int64) for _ in range(K)] for _ in range(B)]
        self.prev_a = None
        self.prev_tidx = None

    def _vstar(self, k: int, b: int, x: np.ndarray, ids) -> np.ndarray:
        """v* under entry k for swarm b's agents at positions ``x`` (N, 3), internal order."""
        return entry_velocity(self.scn, self.targets, self.plan, k, x, ids)

    def _judge(self, b: int, k: int, n: int, x, v, nearest_d, ids, err=None) -> None:
        """Sample n judged under entry k; ``err``: max_i |v_i - v*_i|^2 if already known."""
        if err is None:
            e = v - self._vstar(k, b, x, ids)
            ee = np.einsum("nk,nk->n", e, e)
            err = np.max(np.where(np.isnan(ee), 0.0, ee), initial=0.0)
        ok = bool(err <= self.eps)
        if not ok:
            self.bad_v[b, k] = n
        self.last_v_ok[b, k] = ok
        if self.plan is not None and self.plan.has_shape[k]:
            shape = _shape_error_now(self.plan, k, x, nearest_d, ids)
            if not shape <= self.plan.tolerance[k]:
                self.bad_shape[b, k] = n
            self.shape_end[b, k] = shape
        self.judged[b, k] = n

    def update(self, sample: Sample) -> None:
        """Fold in a :class:`~swarmfield.metrics.sample.Sample` (internal order)."""
        n, x, v, tidx, ids = sample.n, sample.x, sample.v, sample.target_index, sample.ids
        anorm = sample.anorm
        e = v - sample.v_target
        ee = np.einsum("bnk,bnk->bn", e, e)
        err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=1, initial=0.0)
        two = x.shape[1] >= 2
        d = sample.nearest_distance if two else np.full(x.shape[:2], np.inf)
        entries = self.scn.targets
        for b in range(x.shape[0]):
            k = int(tidx[b])
            if self.onset[b, k] < 0:
                self.onset[b, k] = n
                if k > 0:  # the take-over sample ends the command before: judged under it
                    self._judge(b, k - 1, n, x[b], v[b], d[b], ids)
            self._judge(b, k, n, x[b], v[b], d[b], ids, err[b])
            if self.prev_tidx is not None and self.prev_tidx[b] == k:
                self.effort[b, k] += 0.5 * self.dt * float(np.sum(self.prev_a[b] + anorm[b]))
            if k > 0 and entries[k].waypoint is None and entries[k - 1].waypoint is None:
                now = np.broadcast_to(self._vstar(k, b, x[b], ids), v[b].shape)
                change = now - self._vstar(k - 1, b, x[b], ids)
                size = np.sqrt(np.einsum("nk,nk->n", change, change))
                moved = size > 0
                if moved.any():
                    e = (v[b] - now)[moved]
                    past = np.einsum("nk,nk->n", e, change[moved] / size[moved, None]) / size[moved]
                    self.overshoot[b, k] = max(self.overshoot[b, k], float(np.nanmax(past, initial=-np.inf)))
            if two and sample.inside[b].any():
                self.pairs[b][k] = np.union1d(self.pairs[b][k], sample.agent_pairs(b, self.N))
        self.prev_a, self.prev_tidx = anorm, np.asarray(tidx).copy()

    def permute(self, perm: np.ndarray) -> None:
        """The simulator reordered its agents: new internal k is old internal perm[k]."""
        if self.prev_a is not None:
            self.prev_a = self.prev_a[:, perm]

    def summary(self, b: int) -> list[dict]:
        """Per command, as :func:`command_response` gives it."""
        out = []
        dt = self.dt
        for k in range(len(self.scn.targets)):
            kind = command_kind(self.scn, k)
            s0 = int(self.onset[b, k])
            if s0 < 0:
                out.append(
                    {
                        "index": k,
                        "kind": kind,
                        "onset": None,
                        "realignment_time": None,
                        "overshoot": None,
                        "violating_pairs": [],
                        "effort": None,
                        "formation_time": None,
                        "formation_error": None,
                    }
                )
                continue
            bad = int(self.bad_v[b, k])
            realign = None if not self.last_v_ok[b, k] else (0.0 if bad < 0 else (bad + 1 - s0) * dt)
            shaped = self.plan is not None and self.plan.has_shape[k]
            bad_s = int(self.bad_shape[b, k])
            held = shaped and self.bad_shape[b, k] != self.judged[b, k]
            formation_time = None if not held else (0.0 if bad_s < 0 else (bad_s + 1 - s0) * dt)
            over = self.overshoot[b, k]
            out.append(
                {
                    "index": k,
                    "kind": kind,
                    "onset": s0 * dt + 0.0,
                    "realignment_time": realign,
                    "overshoot": None if not np.isfinite(over) else max(0.0, float(over)),
                    "violating_pairs": [(int(q // self.N), int(q % self.N)) for q in self.pairs[b][k]],
                    "effort": float(self.effort[b, k] / self.N) if self.N else 0.0,
                    "formation_time": formation_time,
                    "formation_error": float(self.shape_end[b, k]) if shaped else None,
                }
            )
        return out


def _shape_error_now(plan, k: int, x: np.ndarray, nearest_d: np.ndarray, ids) -> float:
    """The formation error under entry k of one swarm's positions ``x`` (N, 3), internal order, m."""
    if np.isfinite(plan.spacing[k]):  # from the true nearest-neighbour distances already at hand
        dev = np.abs(nearest_d - plan.spacing[k])
        return float(np.max(np.where(np.isfinite(dev), dev, -np.inf), initial=0.0))
    slots = plan.slots[k] if ids is None else plan.slots[k][ids]
    one = type(plan)(slots=slots[None], spacing=plan.spacing[k : k + 1], tolerance=plan.tolerance[k : k + 1])
    return float(shape_error(x[None], np.zeros(1, dtype=np.int64), one)[0])

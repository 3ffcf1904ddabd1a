"""What followed each command of the timeline (or each ``targets`` entry): see :mod:`swarmfield.scenario.targets`.

Per command: its ``onset`` (s); the ``realignment_time`` (from the onset until
max_i |v_i - v*_i|^2 <= eps holds to the end of the command, judged up to the sample at which
the next one took over); the ``overshoot`` (velocity commands after the first: the largest
excursion past the new target along the change, as a fraction of the change); the
``violating_pairs`` while it was in force; the mean control ``effort`` during it (m/s); under a
formation shape the ``formation_time`` (from the onset until the formation error is within the
shape's tolerance to the end of the command) and the ``formation_error`` at its end (m).
"""

from __future__ import annotations

import numpy as np

from swarmfield.laws.shapes import shape_error
from swarmfield.metrics.base import Metric, MetricContext, evaluate_record
from swarmfield.metrics.distances import PairSets
from swarmfield.metrics.sample import Samples
from swarmfield.scenario.targets import command_kind, entry_velocity

__all__ = ["CommandResponse", "command_response"]

#: The numbers of a command's response (None for a command never in force).
NUMBERS = ("onset", "realignment_time", "overshoot", "effort", "formation_time", "formation_error")


class CommandResponse(Metric):
    """``command_response``: per command, the numbers of the module docstring (None without a scenario)."""

    keys = ("command_response",)
    structured = frozenset(keys)

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        B, N = ctx.B, ctx.N
        self.scn, self.plan, self.targets, self.eps, self.dt, self.N = (
            ctx.scenario,
            ctx.plan,
            ctx.targets,
            ctx.eps,
            ctx.dt,
            N,
        )
        K = 0 if ctx.scenario is None else len(ctx.scenario.targets)
        self.onset = np.full((B, K), -1)  # first sample under command k
        self.judged = np.full((B, K), -1)  # last sample judged under k (its own, then the take-over sample)
        self.bad_v = np.full((B, K), -1)  # last judged sample with the velocity not realigned
        self.bad_shape = np.full((B, K), -1)  # ... with the shape not held
        self.last_v_ok = np.zeros((B, K), dtype=bool)
        self.shape_end = np.full((B, K), np.nan)
        self.effort = np.zeros((B, K))
        self.overshoot = np.full((B, K), -np.inf)
        self.pairs = [PairSets(N) for _ in range(K)]  # per entry, every swarm's pairs under it
        self.prev_a = None
        self.prev_tidx = None

    def _vstar(self, k: int, b: int, x: np.ndarray, ids) -> np.ndarray:
        """v* under entry k for swarm b's agents at positions ``x`` (N, 3), internal order."""
        return entry_velocity(self.scn, self.targets, self.plan, k, x, ids)

    def _judge(self, b: int, k: int, ns: np.ndarray, err: np.ndarray, x: np.ndarray, d: np.ndarray, ids) -> None:
        """Samples ``ns`` (in order) judged under entry k: ``err`` max_i |v_i - v*_i|^2 under k,
        positions ``x`` (m, N, 3) and nearest-neighbour distances ``d`` (m, N) for the shape."""
        ok = err <= self.eps
        if not ok.all():
            self.bad_v[b, k] = ns[np.flatnonzero(~ok)[-1]]
        self.last_v_ok[b, k] = bool(ok[-1])
        if self.plan is not None and self.plan.has_shape[k]:
            shape = _shape_errors(self.plan, k, x, d, ids)
            held = shape <= self.plan.tolerance[k]
            if not held.all():
                self.bad_shape[b, k] = ns[np.flatnonzero(~held)[-1]]
            self.shape_end[b, k] = shape[-1]
        self.judged[b, k] = ns[-1]

    def _error_under(self, k: int, b: int, x: np.ndarray, v: np.ndarray, ids) -> np.ndarray:
        """max_i |v_i - v*_i|^2 under entry k at positions x and velocities v (m, N, 3), (m,)."""
        e = v - self._vstar(k, b, x, ids)
        ee = np.einsum("mnk,mnk->mn", e, e)
        return np.max(np.where(np.isnan(ee), 0.0, ee), axis=1, initial=0.0)

    def _update_one_entry(self, s: Samples) -> None:
        """:meth:`update` when the scenario has one entry and no formation shape: every swarm at once."""
        ns = s.n
        first = self.onset[:, 0] < 0
        self.onset[first, 0] = ns[0]
        err = s.velocity_error  # (S, B)
        ok = err <= self.eps
        not_ok = ~ok
        last_bad = np.where(not_ok.any(axis=0), ns[len(ns) - 1 - np.argmax(not_ok[::-1], axis=0)], -1)
        self.bad_v[:, 0] = np.where(last_bad >= 0, last_bad, self.bad_v[:, 0])
        self.last_v_ok[:, 0] = ok[-1]
        self.judged[:, 0] = ns[-1]
        a = s.anorm  # (S, B, N)
        dt = self.dt
        # the trapezoids summed swarm by swarm exactly as :meth:`update` sums them (a batch's
        # values bit for bit those of each swarm alone)
        for b in range(a.shape[1]):
            if self.prev_a is not None:  # the step from the last block's last sample
                self.effort[b, 0] += 0.5 * dt * float(np.sum(self.prev_a[b] + a[0, b]))
            if len(ns) > 1:
                self.effort[b, 0] += 0.5 * dt * float(np.sum(a[1:, b] + a[:-1, b]))
        if self.N >= 2 and s.inside.any():
            rows = s.pairs
            self.pairs[0].add(rows[:, 1], rows[:, 2])
        self.prev_a = a[-1]
        self.prev_tidx = s.target_index[-1].copy()

    def update(self, s: Samples) -> None:
        if self.scn is None:
            return
        if len(self.scn.targets) == 1 and self.plan is None:
            self._update_one_entry(s)
            return
        entries = self.scn.targets
        two = self.N >= 2
        ids, dt = s.ids, self.dt
        rows = s.pairs if two and s.inside.any() else None  # no search at samples with nobody inside
        by_swarm = {}
        if rows is not None:  # each swarm's rows once (not a pass over every row for every swarm)
            order = np.argsort(rows[:, 1], kind="stable")
            bs, starts = np.unique(rows[order, 1], return_index=True)
            by_swarm = dict(zip(bs.tolist(), np.split(rows[order], starts[1:])))
        for b in range(s.x.shape[1]):
            tidx = s.target_index[:, b]
            a = s.anorm[:, b]
            d = s.nearest_distance[:, b] if two else np.full(a.shape, np.inf)
            # the block's stretches under one entry each (entries only ever advance)
            cuts = np.flatnonzero(np.diff(tidx)) + 1
            for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(tidx)]):
                k = int(tidx[lo])
                ns, x, v = s.n[lo:hi], s.x[lo:hi, b], s.v[lo:hi, b]
                if self.onset[b, k] < 0:
                    self.onset[b, k] = ns[0]
                    if k > 0:  # the take-over sample ends the command before: judged under it
                        err = self._error_under(k - 1, b, x[:1], v[:1], ids)
                        self._judge(b, k - 1, ns[:1], err, x[:1], d[lo : lo + 1], ids)
                self._judge(b, k, ns, s.velocity_error[lo:hi, b], x, d[lo:hi], ids)
                # effort: the trapezoid of every step that starts and ends under k
                if lo == 0 and self.prev_tidx is not None and self.prev_tidx[b] == k:  # from the last block
                    self.effort[b, k] += 0.5 * dt * float(np.sum(self.prev_a[b] + a[lo]))
                if hi - lo > 1:
                    self.effort[b, k] += 0.5 * dt * float(np.sum(a[lo + 1 : hi] + a[lo : hi - 1]))
                if k > 0 and entries[k].waypoint is None and entries[k - 1].waypoint is None:
                    now = np.broadcast_to(self._vstar(k, b, x, ids), v.shape)
                    change = now - self._vstar(k - 1, b, x, ids)
                    size = np.sqrt(np.einsum("mnk,mnk->mn", change, change))
                    moved = size > 0
                    if moved.any():
                        along = np.einsum("mnk,mnk->mn", v - now, change) / np.where(moved, size * size, 1.0)
                        past = np.where(moved, along, -np.inf)
                        self.overshoot[b, k] = max(self.overshoot[b, k], float(np.nanmax(past, initial=-np.inf)))
                own = by_swarm.get(b)
                if own is not None:
                    mine = (own[:, 0] >= lo) & (own[:, 0] < hi)
                    if mine.any():
                        self.pairs[k].add(np.full(int(mine.sum()), b), own[mine, 2])
        self.prev_a = s.anorm[-1]
        self.prev_tidx = s.target_index[-1].copy()

    def permute(self, perm: np.ndarray) -> None:
        if self.prev_a is not None:
            self.prev_a = self.prev_a[:, perm]

    def result(self, b: int, ids=None) -> dict:
        out = []
        dt = self.dt
        for k in range(len(self.scn.targets)):
            kind = command_kind(self.scn, k)
            s0 = int(self.onset[b, k])
            if s0 < 0:  # never in force
                out.append({"index": k, "kind": kind, **dict.fromkeys(NUMBERS), "violating_pairs": []})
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
                    "violating_pairs": [[int(q // self.N), int(q % self.N)] for q in self.pairs[k].of(b)],
                    "effort": float(self.effort[b, k] / self.N) if self.N else 0.0,
                    "formation_time": formation_time,
                    "formation_error": float(self.shape_end[b, k]) if shaped else None,
                }
            )
        return {"command_response": out}


def command_response(result) -> list[dict]:
    """:class:`CommandResponse` of a whole record."""
    return evaluate_record(result, ["command_response"]).command_response


def _shape_errors(plan, k: int, x: np.ndarray, nearest_d: np.ndarray, ids) -> np.ndarray:
    """The formation error under entry k of one swarm's positions ``x`` (m, N, 3), internal order, (m,) m."""
    if np.isfinite(plan.spacing[k]):  # from the true nearest-neighbour distances already at hand
        dev = np.abs(nearest_d - plan.spacing[k])
        return np.max(np.where(np.isfinite(dev), dev, -np.inf), axis=1, initial=0.0)
    slots = plan.slots[k] if ids is None else plan.slots[k][ids]
    one = type(plan)(slots=slots[None], spacing=plan.spacing[k : k + 1], tolerance=plan.tolerance[k : k + 1])
    return shape_error(x, np.zeros(len(x), dtype=np.int64), one)

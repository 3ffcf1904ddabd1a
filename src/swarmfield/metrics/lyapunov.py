"""Eq. 2.15 checked on a record: is every V_i non-increasing where the law is in force?"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit, prange

from swarmfield.metrics.base import Metric, MetricContext, evaluate_record, lyapunov_applies
from swarmfield.metrics.per_agent import lyapunov_increases
from swarmfield.metrics.sample import Samples
from swarmfield.runtime import kernel_array

if TYPE_CHECKING:
    from swarmfield.record.result import SimulationResult

__all__ = ["Lyapunov", "lyapunov_applies", "lyapunov_nonincreasing", "lyapunov_rounding"]


class Lyapunov(Metric):
    """``lyapunov_nonincreasing``: see :func:`lyapunov_nonincreasing`."""

    keys = ("lyapunov_nonincreasing",)
    quantities = {
        "lyapunov_nonincreasing": ("V_i non-increasing", "fraction of runs"),
    }
    flags = frozenset(keys)
    table = {"lyapunov_nonincreasing": "lyapunov_nonincreasing"}
    rtol = 1e-9

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.ok = np.ones(ctx.B, dtype=bool)
        self.prev: dict | None = None  # the block's last sample, carried to the next block

    def update(self, s: Samples) -> None:
        if not self.ctx.lyapunov:
            return
        S, B, N = s.V.shape
        flat = lambda a: a.reshape(S * B, *a.shape[2:])  # noqa: E731 - the kernel takes (L, N)
        noise = lyapunov_rounding(
            flat(s.V),
            flat(s.v),
            flat(s.v_target),
            flat(s.x),
            flat(s.neighbour),
            s.c[0],
            flat(s.obstacle),
            self.ctx.obstacles,
            s.b[0],
        ).reshape(S, B, N)
        # steps the filter changed are out of the check, like saturated ones
        excluded = s.saturated if s.filtered is None else s.saturated | s.filtered
        now = {
            "V": s.V,
            "nbr": s.neighbour,
            "obs": s.obstacle,
            "tidx": s.target_index,
            "noise": noise,
            "excluded": excluded,
        }
        self.ok &= ~lyapunov_increases(now, self.prev, self.rtol).any(axis=1)
        self.prev = {k: a[-1:] for k, a in now.items()}

    def permute(self, perm: np.ndarray) -> None:
        if self.prev is None:
            return
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))
        nbr = self.prev["nbr"]
        self.prev = {k: (a[..., perm] if a.ndim == 3 else a) for k, a in self.prev.items()}
        self.prev["nbr"] = np.where(nbr >= 0, inv[np.maximum(nbr, 0)], -1)[..., perm]

    def result(self, b: int, ids=None) -> dict:
        return {"lyapunov_nonincreasing": bool(self.ok[b]) if self.ctx.lyapunov else None}


def lyapunov_nonincreasing(result: SimulationResult) -> bool | None:
    """Whether every V_i(t) is non-increasing where the law is in force (None for a law without V_i).

    Checked over each step [t_n, t_n+1] in which agent i is unsaturated and
    unfiltered (no safety filter change) at both ends and its neighbour, its nearest obstacle and the target are the
    same at both ends (the thesis's V_i is only defined piecewise between
    switches, reading R7, docs/method.md). An increase counts only beyond the
    allowed error: ``1e-9 V_i(t_n)`` for integration, plus the rounding of
    V_i itself at each end. That has two parts: V_a's, ``32 eps S |e| (|v| +
    |v*|)`` with S = V_i / V_a and e = v - v*, and the potential's, ``64 eps
    V_i d^2 / |d^2 - c^2|`` for the neighbour at distance d (likewise for the
    obstacle): D = (d^2 - c^2)^2 loses digits to cancellation near the
    sphere, and a family of logarithmic slope up to 4 passes that on. Both
    matter only where V_a is tiny and S huge, e.g. a gradient potential
    holding an agent at the security sphere.
    """
    return evaluate_record(result, ["lyapunov_nonincreasing"]).lyapunov_nonincreasing


def lyapunov_rounding(V, velocities, v_target, positions, neighbour, c, obstacle, obstacles, b) -> np.ndarray:
    """Rounding error of V_i, for arrays with any leading axis (L, N): samples or swarms.

    ``V`` (L, N); ``velocities``, ``positions`` (L, N, 3); ``v_target``
    (L, 1, 3) or (L, N, 3); ``neighbour``, ``obstacle`` (L, N) indices (-1: none); ``c``,
    ``b`` (N,) clearances; ``obstacles`` (M, 3). See
    :func:`lyapunov_nonincreasing` for the model.
    """
    shape = np.shape(velocities)
    state = (
        kernel_array(V, np.float64),
        kernel_array(velocities, np.float64),
        # (L, 1, 3) stays so: the kernel reads a shared target without a copy per agent
        kernel_array(v_target, np.float64, (*shape[:-2], np.shape(v_target)[-2], 3)),
        kernel_array(positions, np.float64),
    )
    pair = (kernel_array(neighbour, np.int64), kernel_array(c, np.float64))
    obstacle_ = (
        kernel_array(obstacle, np.int64),
        kernel_array(obstacles, np.float64).reshape(-1, 3),
        kernel_array(b, np.float64),
    )
    return _rounding_compiled(state, pair, obstacle_)


@njit(cache=True, parallel=True)
def _rounding_compiled(state, pair, obstacle):  # pragma: no cover - compiled
    """``state`` (V, v, vt, x), ``pair`` (nbr, c), ``obstacle`` (oidx, obstacles, b): :func:`lyapunov_rounding`."""
    V, v, vt, x = state
    nbr, c = pair
    oidx, obstacles, b = obstacle
    L, N = V.shape
    shared = vt.shape[1] == 1  # one v* for the whole swarm
    eps = 2.220446049250313e-16
    out = np.empty((L, N))
    for m in prange(L * N):
        s = m // N
        i = m % N
        k = 0 if shared else i
        e0 = v[s, i, 0] - vt[s, k, 0]
        e1 = v[s, i, 1] - vt[s, k, 1]
        e2 = v[s, i, 2] - vt[s, k, 2]
        en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        Va = 0.5 * en * en
        shape = V[s, i] / Va if Va > 0 else 1.0
        mag = np.sqrt(v[s, i, 0] ** 2 + v[s, i, 1] ** 2 + v[s, i, 2] ** 2) + np.sqrt(
            vt[s, k, 0] ** 2 + vt[s, k, 1] ** 2 + vt[s, k, 2] ** 2
        )
        noise = 32 * eps * abs(shape) * en * mag
        j = nbr[s, i]
        if j >= 0:
            r0 = x[s, i, 0] - x[s, j, 0]
            r1 = x[s, i, 1] - x[s, j, 1]
            r2 = x[s, i, 2] - x[s, j, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            den = abs(d2 - c[i] ** 2)
            cond = d2 / den if den > 0 else 1e300
            noise += 64 * eps * abs(V[s, i]) * min(cond, 1e300)
        o = oidx[s, i]
        if o >= 0 and obstacles.shape[0] > 0:
            r0 = x[s, i, 0] - obstacles[o, 0]
            r1 = x[s, i, 1] - obstacles[o, 1]
            r2 = x[s, i, 2] - obstacles[o, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            den = abs(d2 - b[i] ** 2)
            cond = d2 / den if den > 0 else 1e300
            noise += 64 * eps * abs(V[s, i]) * min(cond, 1e300)
        out[s, i] = noise
    return out

"""Eq. 2.15 checked on a record: is every V_i non-increasing where the law is in force?"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit, prange

if TYPE_CHECKING:
    from swarmfield.results.result import SimulationResult

__all__ = [
    "lyapunov_applies",
    "lyapunov_nonincreasing",
    "lyapunov_rounding",
    "lyapunov_steps",
]


def lyapunov_applies(scenario) -> bool:
    """Whether V_i (Eq. 2.44) exists and Eq. 2.47 applies: the thesis's law on its own plant
    (point masses in still air, with perfect sensing; a vehicle model, the wind or sensing
    errors change the system it was derived for)."""
    return (
        scenario.controller.law == "thesis"
        and scenario.point_masses_in_still_air
        and scenario.sensing is None
        and not scenario.faults
        and not scenario.has_waypoints
        and not scenario.shaped_obstacles
    )


def lyapunov_nonincreasing(result: SimulationResult, rtol: float = 1e-9) -> bool | None:
    """Whether every V_i(t) is non-increasing where the law is in force (None for a law without V_i).

    Checked over each step [t_n, t_n+1] in which agent i is unsaturated and
    unfiltered (no safety filter change) at both ends and its neighbour, its nearest obstacle and the target are the
    same at both ends (the thesis's V_i is only defined piecewise between
    switches, reading R7, docs/method.md). An increase counts only beyond the
    allowed error: ``rtol * V_i(t_n)`` for integration, plus the rounding of
    V_i itself at each end. That has two parts: V_a's, ``32 eps S |e| (|v| +
    |v*|)`` with S = V_i / V_a and e = v - v*, and the potential's, ``64 eps
    V_i d^2 / |d^2 - c^2|`` for the neighbour at distance d (likewise for the
    obstacle): D = (d^2 - c^2)^2 loses digits to cancellation near the
    sphere, and a family of logarithmic slope up to 4 passes that on. Both
    matter only where V_a is tiny and S huge, e.g. a gradient potential
    holding an agent at the security sphere.
    """
    if not lyapunov_applies(result.scenario):
        return None
    dV, mask = lyapunov_steps(result)
    noise = _lyapunov_rounding(result)
    allowed = rtol * np.abs(result.V[:-1]) + noise[:-1] + noise[1:] + 1e-300
    return bool(np.all(~mask | (dV <= allowed)))


def _lyapunov_rounding(result: SimulationResult) -> np.ndarray:
    """(S, N) rounding error of the recorded V_i (see :func:`lyapunov_nonincreasing`)."""
    tv = result.target_velocity
    return lyapunov_rounding(
        result.V,
        result.velocities,
        tv if tv.ndim == 3 else tv[:, None, :],
        result.positions,
        result.neighbour,
        result.security_distance,
        result.obstacle,
        result.obstacles,
        result.obstacle_clearance,
    )


def lyapunov_rounding(V, velocities, v_target, positions, neighbour, c, obstacle, obstacles, b) -> np.ndarray:
    """Rounding error of V_i, for arrays with any leading axis (L, N): samples or swarms.

    ``V`` (L, N); ``velocities``, ``positions`` (L, N, 3); ``v_target``
    (L, 1, 3) or (L, N, 3); ``neighbour``, ``obstacle`` (L, N) indices (-1: none); ``c``,
    ``b`` (N,) clearances; ``obstacles`` (M, 3). See
    :func:`lyapunov_nonincreasing` for the model.
    """
    args = (
        np.ascontiguousarray(V, dtype=np.float64),
        np.ascontiguousarray(velocities, dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(v_target, np.shape(velocities)), dtype=np.float64),
        np.ascontiguousarray(positions, dtype=np.float64),
        np.ascontiguousarray(neighbour, dtype=np.int64),
        np.ascontiguousarray(c, dtype=np.float64),
        np.ascontiguousarray(obstacle, dtype=np.int64),
        np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 3),
        np.ascontiguousarray(b, dtype=np.float64),
    )
    return _rounding_compiled(*args)


@njit(cache=True, parallel=True)
def _rounding_compiled(V, v, vt, x, nbr, c, oidx, obstacles, b):  # pragma: no cover - compiled
    L, N = V.shape
    eps = 2.220446049250313e-16
    out = np.empty((L, N))
    for m in prange(L * N):
        s = m // N
        i = m % N
        e0 = v[s, i, 0] - vt[s, i, 0]
        e1 = v[s, i, 1] - vt[s, i, 1]
        e2 = v[s, i, 2] - vt[s, i, 2]
        en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        Va = 0.5 * en * en
        shape = V[s, i] / Va if Va > 0 else 1.0
        mag = np.sqrt(v[s, i, 0] ** 2 + v[s, i, 1] ** 2 + v[s, i, 2] ** 2) + np.sqrt(
            vt[s, i, 0] ** 2 + vt[s, i, 1] ** 2 + vt[s, i, 2] ** 2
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


def lyapunov_steps(result: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """Per-step change of V_i and the mask of steps where Eq. 2.15 should hold. Both (S-1, N)."""
    V = result.V
    tid = result.target_index[:, None]
    same = (
        (~result.saturated[:-1])
        & (~result.saturated[1:])
        & (result.neighbour[:-1] == result.neighbour[1:])
        & (result.obstacle[:-1] == result.obstacle[1:])
        & (tid[:-1] == tid[1:])
    )
    if result.filtered is not None:
        same &= ~result.filtered[:-1] & ~result.filtered[1:]
    return V[1:] - V[:-1], same

"""Which pairs the ``backup`` filter guards: every pair that can come within reach, however many.

The backup form (:mod:`swarmfield.safety.backup`) keeps each pair's barrier h_ij >= 0 by each
agent keeping its own share of the pair's slack. A pair neither agent guards is safe over the next
control period only if it cannot come within reach before the next decision. Over one period T
agent i holds some command |u| <= a_i and then (on its new braking trajectory) brakes; every
point of that path is within

    D(s_i) = s_i T + a_i T^2 / 2 + phi(s_i + a_i T)

of where it is now, s_i its speed and phi(s) the distance the backup brakes from speed s (the
held period moves it at most s T + a T^2/2 and leaves it at most s + a T fast). So a pair with

    |x_i - x_j| >= c_ij + D(s_i) + D(s_j)                              (the pair's reach)

stays c_ij apart over the period and on both new braking trajectories, whatever the two do
within their bounds: its h stays >= 0 at the next decision. Each agent therefore guards its
``controller.cbf.neighbours`` nearest (as before: a performance hint, the pairs it always guards)
*and every neighbour within the pair's reach*, however many there are. The test is symmetric
(both agents compute the same reach from the same exact states), so a pair within reach is
guarded by both, and one out of reach needs no guard. :func:`guards` is the test, compiled for the
kernels, and :func:`guard_mask` the same test on a neighbourhood's arrays.

Completeness: the filter can guard only what it senses. The run's nearest-neighbour search grows
its capacity until every agent's farthest sensed neighbour is beyond the largest reach it could
need (:func:`covered`), so no pair within reach is left out by a fixed k. Where the *agent's own*
sensing cannot give them all (a finite ``swarm.sensing_range`` shorter than the reach to the
fastest neighbour it could have, ``controller.cbf.max_speed``, or the agent itself above that bound;
or more neighbours within reach than ``controller.cbf.capacity`` it can track), the agent is in
*shortfall* (:func:`shortfall`): it brakes, which keeps its share of every pair whose h >= 0
whether it senses the pair or not, and the step is counted (``filter_shortfall``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarmfield.safety.braking import braked_distance

__all__ = ["reach_within", "guards", "guard_mask", "reach_of", "covered", "shortfall", "brake_command"]


@njit(cache=True, inline="always")
def reach_within(s, a, T):  # pragma: no cover - compiled
    """D(s): the farthest an agent at speed s with bound a gets in one held period and its braking after."""
    return s * T + 0.5 * a * T * T + braked_distance(s + a * T, a, T)


@njit(cache=True, inline="always")
def guards(q, k0, d, cq, d_i, s_j, a_j, T):  # pragma: no cover - compiled
    """Whether slot q (distance d, pair distance cq with the tolerance) is guarded: one of the
    ``k0`` nearest, or within the pair's reach cq + D(s_i) + D(s_j) (``d_i`` = D(s_i))."""
    return q < k0 or d < cq + d_i + reach_within(s_j, a_j, T)


@njit(cache=True)
def _guarded_slots(own, sensed, errors, k0, T):  # pragma: no cover - compiled
    """``own`` (v, a), ``sensed`` (p, vj, aj, cq, present), ``errors`` (r_p, r_v): :func:`guard_mask`."""
    v, a = own
    p, vj, aj, cq, present = sensed
    r_p, r_v = errors
    L, K = present.shape
    out = np.zeros((L, K), dtype=np.bool_)
    for i in range(L):
        si = math.sqrt(v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
        d_i = reach_within(si, a[i], T)
        for q in range(K):
            if not present[i, q]:
                continue
            p0, p1, p2 = p[i, q, 0], p[i, q, 1], p[i, q, 2]
            w0, w1, w2 = vj[i, q, 0], vj[i, q, 1], vj[i, q, 2]
            d = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2) - r_p[i, q]
            sj = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2) + r_v[i, q]
            out[i, q] = guards(q, k0, d, cq[i, q], d_i, sj, aj[i, q], T)
    return out


def guard_mask(p, v, vj, a, aj, cq, present, k0: int, T: float, r_p=None, r_v=None) -> np.ndarray:
    """The guarded slots (L, K) of flat per-agent rows (as the backup kernels take them).

    ``cq`` (L, K) is the pair distance with margin and tolerance; ``r_p``, ``r_v`` (L, K) how far a
    sensed position and speed can be from the truth (the robust form; None: exact), so that the
    sensed test covers every pair whose *true* reach it is in.
    """
    zero = np.zeros(present.shape)
    r_p = zero if r_p is None else np.ascontiguousarray(r_p, dtype=np.float64)
    r_v = zero if r_v is None else np.ascontiguousarray(r_v, dtype=np.float64)
    return _guarded_slots((v, a), (p, vj, aj, cq, present), (r_p, r_v), int(k0), float(T))


@njit(cache=True)
def _reach_all(s, a, T):  # pragma: no cover - compiled
    out = np.empty(s.shape)
    for i in range(s.shape[0]):
        out[i] = reach_within(s[i], a[i], T)
    return out


def reach_of(v: np.ndarray, max_acceleration: np.ndarray, T: float) -> np.ndarray:
    """D(|v|) of every agent, (B, N), m."""
    B, N = v.shape[:2]
    s = np.sqrt(np.einsum("bnd,bnd->bn", v, v)).reshape(-1)
    a = np.ascontiguousarray(np.broadcast_to(max_acceleration, (B, N)), dtype=np.float64).reshape(-1)
    return _reach_all(np.ascontiguousarray(s), a, float(T)).reshape(B, N)


#: Relative slack on the search's coverage radius: the exact test is made in the kernels.
_SLACK = 1e-9


def largest_reach(x, v, max_acceleration, index, c_bound: float, T: float) -> np.ndarray:
    """Each agent's largest pair reach c + D(s_i) + max_j D(s_j) (B, N), m, and the distance to its
    last sensed slot (inf where that slot is empty)."""
    D = reach_of(v, max_acceleration, T)
    far = c_bound + D + D.max(axis=1, keepdims=True)
    far = far * (1.0 + _SLACK) + _SLACK
    last = index[..., -1]
    has = last >= 0
    xl = np.take_along_axis(x, np.where(has, last, 0)[..., None], axis=1)
    d = np.where(has, np.sqrt(np.einsum("bnd,bnd->bn", x - xl, x - xl)), np.inf)
    return far, d


def covered(x, v, max_acceleration, index, c_bound: float, T: float) -> bool:
    """Whether ``index`` (B, N, K, nearest first) holds every neighbour within any pair's reach:
    each agent's last slot is empty or beyond its largest reach."""
    if index.shape[2] == 0:
        return True
    far, d = largest_reach(x, v, max_acceleration, index, c_bound, T)
    return bool((d >= far).all())


def shortfall(
    x, v, max_acceleration, index, c_bound: float, T: float, sensing_range: float, max_speed, capacity
) -> np.ndarray | None:
    """The agents (B, N) whose sensing cannot give every neighbour within reach, or None (none can be).

    Range: c + D(s_i) + D(max_speed) beyond ``sensing_range`` (with ``max_speed`` declared; the
    declared bound on every agent's speed and the largest bound on acceleration), or the agent
    itself faster than ``max_speed``: the others' range test counts on the bound, so an agent
    above it brakes back under it (from at most ``max_speed`` at a decision an agent moves within
    D(max_speed) until the next; above it, braking, within phi(max_speed + a T) <= D(max_speed)).
    Capacity: the ``capacity``-th sensed neighbour (``index`` holds exactly ``capacity`` slots)
    still within the agent's largest reach.
    """
    out = None
    if math.isfinite(sensing_range) and max_speed is not None:
        D = reach_of(v, max_acceleration, T)
        a_max = float(np.max(max_acceleration))
        D_far = float(_reach_all(np.array([float(max_speed)]), np.array([a_max]), float(T))[0])
        fast = np.einsum("bnd,bnd->bn", v, v) > float(max_speed) ** 2
        out = (c_bound + D + D_far > sensing_range) | fast
    if capacity is not None and index.shape[2] >= capacity:
        far, d = largest_reach(x, v, max_acceleration, index[..., :capacity], c_bound, T)
        full = d < far
        out = full if out is None else out | full
    return out


def brake_command(v: np.ndarray, max_acceleration: np.ndarray, T: float) -> np.ndarray:
    """The backup command u_b (B, N, 3): the bound against v, the last period what stops it."""
    B, N = v.shape[:2]
    a = np.broadcast_to(max_acceleration, (B, N))
    s = np.sqrt(np.einsum("bnd,bnd->bn", v, v))
    gain = np.where(s >= a * T, a / np.maximum(s, 1e-300), 1.0 / T)
    return np.where((s > 0)[..., None], -v * gain[..., None], 0.0)

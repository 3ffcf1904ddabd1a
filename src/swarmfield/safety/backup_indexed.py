"""The backup form from the agents' arrays and neighbour indices: each agent forms its pairs as it
filters (no (B, N, K, 3) array), the same numbers as :func:`~swarmfield.safety.backup.backup_filter`
from a neighbourhood, bit for bit; exact sensing of point obstacles only."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.runtime import kernel_args
from swarmfield.safety.backup import (
    FALLBACKS,
    ITERATIONS,
    PARALLEL_FROM,
    TOLERANCE,
    deviation_room,
    filter_agent,
    per_agent_rows,
)
from swarmfield.safety.braking import (
    backup_gain,
    braked_distance,
)
from swarmfield.safety.coverage import guards, reach_within
from swarmfield.sensing.neighbourhood import obstacle_offsets

__all__ = ["backup_filter_indexed", "filter_agent_in_place", "passes_cheap_bounds"]


@njit(cache=True, inline="always")
def passes_cheap_bounds(m, state, sensed, obstacles, search):  # pragma: no cover - compiled
    """Whether every pair and obstacle of agent m passes step 1 of :func:`~swarmfield.safety.backup.filter_agent` (its cheap bound
    leaves room for the nominal command), computed as :func:`~swarmfield.safety.backup.filter_agent` computes it, in scalars.

    Most agents of a large swarm stop there, and :func:`~swarmfield.safety.backup.filter_agent`'s arrays (a dozen small ones an agent
    and one more a pair, and views of the shared arrays, each an atomic reference count) then cost
    more than the bounds. The tests hold the form that takes this way (:func:`backup_filter_indexed`)
    to the one that does not (:func:`~swarmfield.safety.backup.backup_filter`), bit for bit. The
    arguments as :func:`filter_agent_in_place`'s.
    """
    u_nom, _, x, v, a, c = state
    index, k0, margin, N = sensed
    p_o, b, vert = obstacles
    T, tol = search[0], search[1]
    K = index.shape[1]
    base = (m // N) * N
    ai = a[m]
    vi0, vi1, vi2 = v[m, 0], v[m, 1], v[m, 2]
    si = math.sqrt(vi0 * vi0 + vi1 * vi1 + vi2 * vi2)
    scale = backup_gain(si, ai, T)
    ub0 = -vi0 * scale if si > 0.0 else 0.0
    ub1 = -vi1 * scale if si > 0.0 else 0.0
    ub2 = -vi2 * scale if si > 0.0 else 0.0
    un0, un1, un2 = u_nom[m, 0], u_nom[m, 1], u_nom[m, 2]
    nn = math.sqrt(un0 * un0 + un1 * un1 + un2 * un2)
    sc = ai / nn if nn > ai else 1.0
    du = math.sqrt((un0 * sc - ub0) ** 2 + (un1 * sc - ub1) ** 2 + (un2 * sc - ub2) ** 2)
    d_nom = (T * si / ai + 2.0 * T * T) * du
    reach_i = braked_distance(si, ai, T)
    d_i = reach_within(si, ai, T)
    for q in range(K):
        j = index[m, q]
        if j < 0:
            continue
        g = base + j
        cq = (max(c[m], c[g]) + margin) + tol
        p0, p1, p2 = x[m, 0] - x[g, 0], x[m, 1] - x[g, 1], x[m, 2] - x[g, 2]
        vj0, vj1, vj2 = v[g, 0], v[g, 1], v[g, 2]
        w0, w1, w2 = vi0 - vj0, vi1 - vj1, vi2 - vj2
        sj = math.sqrt(vj0 * vj0 + vj1 * vj1 + vj2 * vj2)
        if not guards(q, k0, math.sqrt(p0 * p0 + p1 * p1 + p2 * p2), cq, d_i, sj, a[g], T):
            continue  # out of the pair's reach (safety.coverage): it needs no guard
        if a[g] == ai:
            m0 = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2) - (max(si, sj) / ai + 0.5 * T) * math.sqrt(
                w0 * w0 + w1 * w1 + w2 * w2
            )
        else:
            m0 = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2) - reach_i - braked_distance(sj, a[g], T)
        if not (m0 > cq and d_nom <= deviation_room(m0, cq, 0.25)):
            return False
    for o in range(p_o.shape[1]):
        cq = b[m, o] + tol
        m0 = math.sqrt(p_o[m, o, 0] ** 2 + p_o[m, o, 1] ** 2 + (0.0 if vert[o] else p_o[m, o, 2] ** 2)) - reach_i
        if not (m0 > cq and d_nom <= deviation_room(m0, cq, 0.5)):
            return False
    return True


@njit(cache=True)
def filter_agent_in_place(m, result, state, sensed, obstacles, search):  # pragma: no cover - compiled
    """:func:`~swarmfield.safety.backup.filter_agent` for agent m of a flat (B N) swarm, its
    neighbours read where they are: the pair's offset, velocity, bound and distance are formed
    here, as the neighbourhood's gather forms them, for this agent alone instead of kept for every agent.

    result = (out, status); state = (u_nom, x_zero, x, v, a, c): rows of every agent's nominal
    command, a zero vector, position, velocity, bound and security distance; sensed = (index, k0,
    margin, N): the neighbours (0-based within the swarm, -1 none), how many nearest are always
    guarded, the margin, the swarm size; obstacles = (p_o, b, vert); search = (T, tol, iters, fallback).
    """
    out, status = result
    u_nom, x_zero, x, v, a, c = state
    index, k0, margin, N = sensed
    p_o, b, vert = obstacles
    T, tol = search[0], search[1]
    if passes_cheap_bounds(m, state, sensed, obstacles, search):
        for d in range(3):
            out[m, d] = u_nom[m, d]
        status[m] = 0
        return
    K = index.shape[1]
    base = (m // N) * N
    p = np.zeros((1, K, 3))
    vj = np.zeros((1, K, 3))
    aj = np.empty((1, K))
    cp = np.empty((1, K))
    present = np.zeros((1, K), dtype=np.bool_)
    reach = np.zeros((1, K))
    sm = math.sqrt(v[m, 0] * v[m, 0] + v[m, 1] * v[m, 1] + v[m, 2] * v[m, 2])
    d_i = reach_within(sm, a[m], T)
    for q in range(K):
        j = index[m, q]
        if j < 0:
            aj[0, q] = a[m]
            cp[0, q] = c[m] + margin
            continue
        g = base + j
        for d in range(3):
            p[0, q, d] = x[m, d] - x[g, d]
            vj[0, q, d] = v[g, d]
        aj[0, q] = a[g]
        cp[0, q] = max(c[m], c[g]) + margin
        # as passes_cheap_bounds tests it: the same operations on the same numbers
        p0, p1, p2 = x[m, 0] - x[g, 0], x[m, 1] - x[g, 1], x[m, 2] - x[g, 2]
        sj = math.sqrt(v[g, 0] * v[g, 0] + v[g, 1] * v[g, 1] + v[g, 2] * v[g, 2])
        present[0, q] = guards(q, k0, math.sqrt(p0 * p0 + p1 * p1 + p2 * p2), cp[0, q] + tol, d_i, sj, a[g], T)
    # np.int64: a literal 0 (or prange's unsigned index) would compile filter_agent a second time
    own = (u_nom[m : m + 1], x_zero, v[m : m + 1], a[m : m + 1])
    pairs = (p, vj, aj, cp, present, reach)
    filter_agent(
        np.int64(0), (out[m : m + 1], status[m : m + 1]), own, pairs, (p_o[m : m + 1], b[m : m + 1], vert), search
    )


@njit(cache=True, parallel=True)
def _filter_indexed_par(L, args):  # pragma: no cover - compiled
    out = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    # arrays unpacked outside the parallel loop, tuples made inside it (numba's parallel region
    # cannot take a tuple of arrays from outside it)
    (u_nom, x_zero, x, v, a, c), (index, k0, margin, N), (p_o, b, vert), search = args
    for i in prange(L):
        state, sensed = (u_nom, x_zero, x, v, a, c), (index, k0, margin, N)
        filter_agent_in_place(np.int64(i), (out, status), state, sensed, (p_o, b, vert), search)
    return out, status


@njit(cache=True)
def _filter_indexed_ser(L, args):  # pragma: no cover - compiled
    out = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    for i in range(L):
        filter_agent_in_place(i, (out, status), *args)
    return out, status


def backup_filter_indexed(
    desired: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    index: np.ndarray,
    c: np.ndarray,
    max_acceleration: np.ndarray,
    b: np.ndarray,
    obstacles: np.ndarray,
    period: float,
    margin: float = 0.0,
    tolerance: float = TOLERANCE,
    iterations: int = ITERATIONS,
    fallback: str = "least",
    guard_first: int | None = None,
):
    """:func:`~swarmfield.safety.backup.backup_filter` from the positions, velocities and neighbour indices themselves.

    The same filter, the same numbers (the tests hold the two equal), without the (B, N, K, 3)
    arrays of a :class:`~swarmfield.sensing.neighbourhood.Neighbourhood`: each agent forms its
    pairs as it filters. For exact sensing of point obstacles (the robust form and shaped obstacles
    take :func:`~swarmfield.safety.backup.backup_filter`).

    Parameters
    ----------
    desired, x, v : (B, N, 3); index : (B, N, K) the sensed neighbours (-1: none);
    c, max_acceleration, b : (B, N) security distance, bound and obstacle clearance;
    obstacles : (M, 3) points; the rest as :func:`~swarmfield.safety.backup.backup_filter` (``guard_first`` None: every slot).
    """
    B, N, K = index.shape
    L = B * N
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    M = len(obstacles)

    flat = per_agent_rows(B, N)

    kernel = _filter_indexed_par if L >= PARALLEL_FROM else _filter_indexed_ser
    state = kernel_args(
        (flat(desired, (3,)), np.zeros(3), flat(x, (3,)), flat(v, (3,)), flat(max_acceleration, ()), flat(c, ()))
    )
    guarded = np.int64(K if guard_first is None else guard_first)
    sensed = (np.ascontiguousarray(index.reshape(L, K), dtype=np.int64), guarded, float(margin), np.int64(N))
    offsets = flat(obstacle_offsets(x, obstacles) if M else np.zeros((B, N, 0, 3)), (M, 3))
    clearance = flat(np.asarray(b, dtype=np.float64)[..., None] + margin, (M,))
    obstacle_rows = kernel_args((offsets, clearance, np.zeros(M, dtype=np.bool_)))
    search = (float(period), float(tolerance), int(iterations), np.int64(FALLBACKS[fallback]))
    u, status = kernel(L, (state, sensed, obstacle_rows, search))
    return u.reshape(B, N, 3), status.reshape(B, N)

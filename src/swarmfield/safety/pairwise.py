"""The ``braking`` and ``exponential`` filter forms compiled, each agent's rows made in place.

:class:`~swarmfield.safety.filter.PairwiseForm` builds every agent's constraint rows from a
neighbourhood's (B, N, K, 3) arrays in numpy (:func:`~swarmfield.safety.filter.cbf_constraints`)
and then solves the small QPs compiled. Here one compiled function per agent does both: it forms
each pair's offset and relative velocity from the positions, velocities and neighbour indices,
writes the rows of :mod:`swarmfield.safety.filter`'s docstring (the same formulas), solves the QP
(:func:`~swarmfield.safety.smallqp.solve_row`, the same solver) and applies the ``stop`` fallback.
The tests hold it to the numpy form to 1e-12. For exact sensing of point obstacles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.runtime import kernel_args
from swarmfield.safety.backup import per_agent_rows
from swarmfield.safety.smallqp import solve_row
from swarmfield.sensing.neighbourhood import obstacle_offsets

__all__ = ["pairwise_filter_indexed", "PARALLEL_FROM"]

#: Below this many agents the filter runs on one thread.
PARALLEL_FROM = 256


@njit(cache=True, inline="always")
def barrier_row(exponential, pair, c, bound_sum, share, rate, rows, q):  # pragma: no cover - compiled
    """Row q of rows = (A, bb, h): A[q] a <= bb[q] and the barrier h[q] (filter.py's ``_rows``, one
    pair at offset and relative velocity pair = (p0, p1, p2, w0, w1, w2))."""
    p0, p1, p2, w0, w1, w2 = pair
    A, bb, h = rows
    pw = p0 * w0 + p1 * w1 + p2 * w2
    ww = w0 * w0 + w1 * w1 + w2 * w2
    pp = p0 * p0 + p1 * p1 + p2 * p2
    if exponential:
        hq = pp - c * c
        beta = 2.0 * ww + 2.0 * rate * (2.0 * pw) + rate * rate * hq
        A[q, 0], A[q, 1], A[q, 2] = -2.0 * p0, -2.0 * p1, -2.0 * p2
    else:
        d = math.sqrt(pp)
        ddot = pw / max(d, 1e-12)
        stop = math.sqrt(2.0 * bound_sum * max(d - c, 1e-9))
        hq = stop + ddot
        beta = d * (rate * hq + bound_sum * ddot / stop) + ww - ddot * ddot
        A[q, 0], A[q, 1], A[q, 2] = -p0, -p1, -p2
    bb[q] = share * beta
    h[q] = hq


@njit(cache=True)
def pairwise_filter_agent(m, result, state, sensed, obstacles, barrier):  # pragma: no cover - compiled
    """Agent m's QP of the ``braking`` or ``exponential`` form into out[m], status[m].

    result = (out, status); state = (u_nom, x, v, a, c): rows of every agent's nominal command,
    position, velocity, bound and security distance; sensed = (index, margin, N): neighbours
    (0-based within the swarm, -1 none), margin, swarm size; obstacles = (p_o, bo): offsets and
    clearances; barrier = (exponential, rate, share).
    """
    out, status = result
    u_nom, x, v, a, c = state
    index, margin, N = sensed
    p_o, bo = obstacles
    exponential, rate, share = barrier
    K = index.shape[1]
    M = p_o.shape[1]
    J = K + M
    A = np.zeros((J, 3))
    bb = np.full(J, np.inf)
    h = np.zeros(J)
    used = np.zeros(J, dtype=np.bool_)
    base = (m // N) * N
    ai = a[m]
    for q in range(K):
        j = index[m, q]
        if j < 0:
            continue
        g = base + j
        bound_sum = ai + a[g]
        pair_share = share if exponential else ai / bound_sum
        cq = max(c[m], c[g]) + margin
        pair = (
            x[m, 0] - x[g, 0],
            x[m, 1] - x[g, 1],
            x[m, 2] - x[g, 2],
            v[m, 0] - v[g, 0],
            v[m, 1] - v[g, 1],
            v[m, 2] - v[g, 2],
        )
        barrier_row(exponential, pair, cq, bound_sum, pair_share, rate, (A, bb, h), q)
        used[q] = math.isfinite(bound_sum)  # an unbounded pair can always stop in time: no row
        if not used[q]:
            bb[q] = np.inf
    for o in range(M):
        q = K + o
        pair = (p_o[m, o, 0], p_o[m, o, 1], p_o[m, o, 2], v[m, 0], v[m, 1], v[m, 2])
        barrier_row(
            exponential, pair, bo[m] + margin, ai, 1.0, rate, (A, bb, h), q
        )  # a static obstacle: the agent does it all
        used[q] = math.isfinite(ai)
        if not used[q]:
            bb[q] = np.inf
    sol = np.empty(3)
    st, _ = solve_row(A, bb, used, h, ai, (u_nom[m, 0], u_nom[m, 1], u_nom[m, 2]), out[m], sol)
    status[m] = st


@njit(cache=True, parallel=True)
def _all_par(L, args):  # pragma: no cover - compiled
    out = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    # arrays unpacked outside the parallel loop, tuples made inside it (numba's parallel region
    # cannot take a tuple of arrays from outside it)
    (u_nom, x, v, a, c), (index, margin, N), (p_o, bo), barrier = args
    for m in prange(L):
        state = (u_nom, x, v, a, c)
        pairwise_filter_agent(np.int64(m), (out, status), state, (index, margin, N), (p_o, bo), barrier)
    return out, status


@njit(cache=True)
def _all_ser(L, args):  # pragma: no cover - compiled
    out = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    for m in range(L):
        pairwise_filter_agent(np.int64(m), (out, status), *args)
    return out, status


def pairwise_filter_indexed(
    kind: str,
    desired: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    index: np.ndarray,
    c: np.ndarray,
    max_acceleration: np.ndarray,
    b: np.ndarray,
    obstacles: np.ndarray,
    rate: float,
    share: float,
    margin: float = 0.0,
):
    """The QP's solution and status for every agent (``kind`` ``"braking"`` or ``"exponential"``).

    Parameters as :func:`~swarmfield.safety.backup_indexed.backup_filter_indexed`; ``rate`` and ``share``
    as :class:`~swarmfield.safety.filter.CBFFilter`'s. Returns u (B, N, 3) and status (B, N):
    0 unchanged, 1 solved, 2 infeasible (the least urgent rows dropped until feasible).
    """
    B, N, K = index.shape
    L = B * N
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    M = len(obstacles)

    flat = per_agent_rows(B, N)

    kernel = _all_par if L >= PARALLEL_FROM else _all_ser
    state = kernel_args((flat(desired, (3,)), flat(x, (3,)), flat(v, (3,)), flat(max_acceleration, ()), flat(c, ())))
    sensed = (np.ascontiguousarray(index.reshape(L, K), dtype=np.int64), float(margin), np.int64(N))
    offsets = flat(obstacle_offsets(x, obstacles) if M else np.zeros((B, N, 0, 3)), (M, 3))
    obstacle_rows = kernel_args((offsets, flat(b, ())))
    u, status = kernel(L, (state, sensed, obstacle_rows, (kind == "exponential", float(rate), float(share))))
    return u.reshape(B, N, 3), status.reshape(B, N)

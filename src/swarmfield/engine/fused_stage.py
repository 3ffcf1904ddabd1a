"""The thesis's law for a large swarm, compiled: every agent's command given its nearest neighbour
(from the cell list's tracker), and one Runge-Kutta stage with the stage's combinations in the law's
pass (:mod:`swarmfield.engine.fused`'s ``FusedCellLoop``). The per-agent law and the store are
:mod:`swarmfield.engine.fused_kernels`'s, so both paths give the same numbers.
"""

from __future__ import annotations

import math

from numba import njit, prange

from swarmfield.engine.fused_kernels import _saturated, thesis_law_of_agent

__all__ = ["law_given_neighbours", "stage_and_combine", "first_stage"]


@njit(cache=True, inline="always")
def _in_range(x, i, jb, R2):  # pragma: no cover - compiled
    """Neighbour ``jb`` of agent i of swarm 0, or -1 if there is none or it is beyond the range (R2 its square)."""
    if jb >= 0:
        r0 = x[0, i, 0] - x[0, jb, 0]
        r1 = x[0, i, 1] - x[0, jb, 1]
        r2 = x[0, i, 2] - x[0, jb, 2]
        if r0 * r0 + r1 * r1 + r2 * r2 > R2:
            return -1
    return jb


@njit(cache=True, parallel=True)
def law_given_neighbours(state, vt, nbr, per_agent, scene, outputs):  # pragma: no cover - compiled
    """The law for every agent of one swarm (B = 1) whose nearest neighbours ``nbr`` (1, N) are known.

    ``state``, ``vt``, ``per_agent``, ``scene`` as :func:`~swarmfield.engine.fused_kernels.closed_loop`'s;
    ``outputs`` (a, active, oidx, desired, V, Vr, Vo, dVr, dVo), (1, N, ...) each, written. A
    neighbour beyond the sensing range (squared: R2) is dropped (set to -1 in ``nbr``). Parallel.
    """
    x, v = state
    c, b, bound = per_agent
    obst, law, R2, mode = scene
    rep, k_r, p, ob, k_o, s, k = law  # packed again in the loop: it cannot take a tuple of mixed types
    a, active, oidx, desired, V, Vr, Vo, dVr, dVo = outputs
    N = x.shape[1]
    tr = 1 if vt.shape[1] > 1 else 0
    printed = mode & 1
    for i in prange(N):
        jb = _in_range(x, i, nbr[0, i], R2)
        nbr[0, i] = jb
        jj = max(jb, 0)
        u0, u1, u2, ob_i, v_, vr, vo, dvr, dvo = thesis_law_of_agent(
            (x[0, i, 0], x[0, i, 1], x[0, i, 2], v[0, i, 0], v[0, i, 1], v[0, i, 2]),
            (x[0, jj, 0], x[0, jj, 1], x[0, jj, 2], v[0, jj, 0], v[0, jj, 1], v[0, jj, 2]),
            jb,
            (c[0, i], b[0, i]),
            (vt[0, i * tr, 0], vt[0, i * tr, 1], vt[0, i * tr, 2]),
            obst,
            (rep, k_r, p, ob, k_o, s, k),
            printed,
        )
        # written here, each array on its own: an inlined function's writes through a tuple of
        # arrays are lost in a parallel loop's body (numba 0.68)
        a0, a1, a2, hit = _saturated(u0, u1, u2, bound[0, i], mode)
        a[0, i, 0] = a0
        a[0, i, 1] = a1
        a[0, i, 2] = a2
        active[0, i] = hit
        oidx[0, i] = ob_i
        desired[0, i, 0] = u0
        desired[0, i, 1] = u1
        desired[0, i, 2] = u2
        V[0, i] = v_
        Vr[0, i] = vr
        Vo[0, i] = vo
        dVr[0, i] = dvr
        dVo[0, i] = dvo


@njit(cache=True, parallel=True)
def stage_and_combine(state, vt, nbr, per_agent, scene, step, weights):  # pragma: no cover - compiled
    """One Runge-Kutta stage of one swarm (B = 1) whose nearest neighbours ``nbr`` are known, and its
    combinations in the same pass: the law's command a_i at the stage state ``state`` (x, v), then
    acc += wb (v_i, a_i) and, unless wn is NaN, the next stage's state (nx, nv) = (x0, v0) + wn (v_i, a_i).

    ``vt``, ``per_agent``, ``scene`` as :func:`~swarmfield.engine.fused_kernels.closed_loop`'s;
    ``step`` (x0, v0, acc_x, acc_v, nx, nv) (1, N, 3) each, acc and (nx, nv) written; ``weights`` (wb, wn).
    The same numbers as the law (:func:`law_given_neighbours`), the stage's share of the step and
    the next stage state in three passes, without writing a_i or reading the stage state back.
    (nx, nv) must not be (x, v): every agent reads its neighbour's stage state.
    """
    x, v = state
    c, b, bound = per_agent
    obst, law, R2, mode = scene
    rep, k_r, p, ob, k_o, s, k = law  # packed again in the loop: it cannot take a tuple of mixed types
    x0, v0, acc_x, acc_v, nx, nv = step
    wb, wn = weights
    nxt = not math.isnan(wn)
    N = x.shape[1]
    tr = 1 if vt.shape[1] > 1 else 0
    printed = mode & 1
    for i in prange(N):
        jb = _in_range(x, i, nbr[0, i], R2)
        jj = max(jb, 0)
        u0, u1, u2, _, _, _, _, _, _ = thesis_law_of_agent(
            (x[0, i, 0], x[0, i, 1], x[0, i, 2], v[0, i, 0], v[0, i, 1], v[0, i, 2]),
            (x[0, jj, 0], x[0, jj, 1], x[0, jj, 2], v[0, jj, 0], v[0, jj, 1], v[0, jj, 2]),
            jb,
            (c[0, i], b[0, i]),
            (vt[0, i * tr, 0], vt[0, i * tr, 1], vt[0, i * tr, 2]),
            obst,
            (rep, k_r, p, ob, k_o, s, k),
            printed,
        )
        a0, a1, a2, _ = _saturated(u0, u1, u2, bound[0, i], mode)
        _stage_share_of_agent(i, (x0, v0, v), (a0, a1, a2), (wb, wn, nxt), acc_x, acc_v, nx, nv)


@njit(cache=True, inline="always")
def _stage_share_of_agent(i, start, a, share, acc_x, acc_v, nx, nv):  # pragma: no cover - compiled
    """Agent i's share of the step (acc += wb (v, a)) and, with ``nxt``, its next stage state
    (x0, v0) + wn (v, a) (rows of swarm 0): ``start`` (x0, v0, v) read, ``a`` (a0, a1, a2),
    ``share`` (wb, wn, nxt). The written arrays come one by one: inlined into a parallel loop's
    body, writes through a tuple of arrays are lost (numba 0.68); reads are not."""
    x0, v0, v = start
    wb, wn, nxt = share
    a0, a1, a2 = a
    for d in range(3):
        vd = v[0, i, d]
        ad = a0 if d == 0 else (a1 if d == 1 else a2)
        if wb != 0.0:
            acc_x[0, i, d] += wb * vd
            acc_v[0, i, d] += wb * ad
        if nxt:
            nx[0, i, d] = x0[0, i, d] + wn * vd
            nv[0, i, d] = v0[0, i, d] + wn * ad


@njit(cache=True, parallel=True)
def first_stage(a, step, weights):  # pragma: no cover - compiled
    """Stage 0 of one swarm (B = 1) from the command ``a`` (1, N, 3) already evaluated at (x0, v0):
    its share of the step and the next stage's state in one pass (``step`` and ``weights`` as
    :func:`stage_and_combine`'s; wn NaN: no next stage)."""
    x0, v0, acc_x, acc_v, nx, nv = step
    wb, wn = weights
    nxt = not math.isnan(wn)
    N = x0.shape[1]
    for i in prange(N):
        a_i = (a[0, i, 0], a[0, i, 1], a[0, i, 2])
        _stage_share_of_agent(i, (x0, v0, v0), a_i, (wb, wn, nxt), acc_x, acc_v, nx, nv)

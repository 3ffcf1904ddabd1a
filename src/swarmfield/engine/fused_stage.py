"""The thesis's law for a large swarm, compiled: every agent's command given its nearest neighbour
(from the cell list's tracker), and one Runge-Kutta stage with the stage's combinations in the law's
pass (:mod:`swarmfield.engine.fused`'s ``FusedCellLoop``). The per-agent law and the store are
:mod:`swarmfield.engine.fused_kernels`'s, so both paths give the same numbers.
"""

from __future__ import annotations

import math

from numba import njit, prange

from swarmfield.engine.fused_kernels import _agent, _saturated, _store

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
def law_given_neighbours(
    x,
    v,
    vt,
    nbr,
    c,
    b,
    bound,
    obst,
    rep,
    k_r,
    p,
    ob,
    k_o,
    s,
    k,
    R2,
    mode,
    a,
    active,
    oidx,
    desired,
    V,
    Vr,
    Vo,
    dVr,
    dVo,
):
    """The law for every agent of one swarm (B = 1) whose nearest neighbours ``nbr`` (1, N) are known.

    A neighbour beyond the sensing range (squared: R2) is dropped (set to -1 in ``nbr``). Parallel.
    """
    N = x.shape[1]
    tr = 1 if vt.shape[1] > 1 else 0
    for i in prange(N):
        jb = _in_range(x, i, nbr[0, i], R2)
        nbr[0, i] = jb
        jj = max(jb, 0)
        out = _agent(
            x[0, i, 0],
            x[0, i, 1],
            x[0, i, 2],
            v[0, i, 0],
            v[0, i, 1],
            v[0, i, 2],
            jb,
            x[0, jj, 0],
            x[0, jj, 1],
            x[0, jj, 2],
            v[0, jj, 0],
            v[0, jj, 1],
            v[0, jj, 2],
            c[0, i],
            b[0, i],
            vt[0, i * tr, 0],
            vt[0, i * tr, 1],
            vt[0, i * tr, 2],
            obst,
            rep,
            k_r,
            p,
            ob,
            k_o,
            s,
            k,
            mode & 1,
        )
        _store(0, i, out, bound, a, active, oidx, desired, V, Vr, Vo, dVr, dVo, mode)


@njit(cache=True, parallel=True)
def stage_and_combine(
    x, v, vt, nbr, c, b, bound, obst, rep, k_r, p, ob, k_o, s, k, R2, mode, x0, v0, acc_x, acc_v, wb, wn, nx, nv
):  # pragma: no cover - compiled
    """One Runge-Kutta stage of one swarm (B = 1) whose nearest neighbours ``nbr`` are known, and its
    combinations in the same pass: the law's command a_i at the stage state (x, v), then
    acc += wb (v_i, a_i) and, unless ``wn`` is NaN, the next stage's state (nx, nv) = (x0, v0) + wn (v_i, a_i).

    The same numbers as the law (:func:`law_given_neighbours`), the stage's share of the step and
    the next stage state in three passes, without writing a_i or reading the stage state back.
    (nx, nv) must not be (x, v): every agent reads its neighbour's stage state.
    """
    N = x.shape[1]
    tr = 1 if vt.shape[1] > 1 else 0
    nxt = not math.isnan(wn)
    for i in prange(N):
        jb = _in_range(x, i, nbr[0, i], R2)
        jj = max(jb, 0)
        u0, u1, u2, _, _, _, _, _, _ = _agent(
            x[0, i, 0], x[0, i, 1], x[0, i, 2], v[0, i, 0], v[0, i, 1], v[0, i, 2], jb,
            x[0, jj, 0], x[0, jj, 1], x[0, jj, 2], v[0, jj, 0], v[0, jj, 1], v[0, jj, 2],
            c[0, i], b[0, i], vt[0, i * tr, 0], vt[0, i * tr, 1], vt[0, i * tr, 2],
            obst, rep, k_r, p, ob, k_o, s, k, mode & 1,
        )  # fmt: skip
        a0, a1, a2, _ = _saturated(u0, u1, u2, bound[0, i], mode)
        _combine_row(i, x0, v0, v, a0, a1, a2, acc_x, acc_v, wb, wn, nxt, nx, nv)


@njit(cache=True, inline="always")
def _combine_row(i, x0, v0, v, a0, a1, a2, acc_x, acc_v, wb, wn, nxt, nx, nv):  # pragma: no cover - compiled
    """Agent i's share of the step (acc += wb (v, a)) and, with ``nxt``, its next stage state
    (x0, v0) + wn (v, a) (rows of swarm 0)."""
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
def first_stage(x0, v0, a, acc_x, acc_v, wb, wn, nx, nv):  # pragma: no cover - compiled
    """Stage 0 of one swarm (B = 1) from the command ``a`` already evaluated at (x0, v0): its share
    of the step and the next stage's state in one pass (``wn`` NaN: no next stage)."""
    N = x0.shape[1]
    nxt = not math.isnan(wn)
    for i in prange(N):
        _combine_row(i, x0, v0, v0, a[0, i, 0], a[0, i, 1], a[0, i, 2], acc_x, acc_v, wb, wn, nxt, nx, nv)

"""The compiled kernels of the thesis's law (Eq. 2.46) for :mod:`swarmfield.engine.fused`.

Tuples of scalars in, scalars out: one agent's law (:func:`thesis_law_of_agent`), the closed loop
over agents with brute force, a whole Runge-Kutta step, blocks of steps of small swarms. The law
given each agent's neighbour and a large swarm's Runge-Kutta stage with its combinations in the
law's pass are in :mod:`swarmfield.engine.fused_stage`.
The numpy reference they are held equal to is :class:`swarmfield.laws.thesis.ThesisLaw`.

The kernels take their arguments grouped in plain tuples: the state (x, v), the per-agent
parameters (c, b, bound), the scene (obstacles, the law's tuple, R^2, mode), the outputs. Inside a
parallel kernel (numba 0.68) an inlined function's writes through a tuple of arrays are lost and
the loop cannot take a tuple of tuples from outside: there the tuples are unpacked before the
loop, packed again inside it for what is only read, and every written array goes on its own
(``tests/engine/test_kernel_writes.py`` holds every output written).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.laws.kernels import family as _family
from swarmfield.laws.kernels import nearest_obstacle
from swarmfield.laws.thesis import SINGULAR_GAIN

__all__ = ["closed_loop", "rk_step", "run_steps"]


@njit(cache=True, inline="always")
def thesis_law_of_agent(own, other, jb, clear, vt, obst, law, printed):  # pragma: no cover - compiled
    """Eq. 2.46 for one agent with own state ``own`` (xi0, xi1, xi2, vi0, vi1, vi2) and sensed
    neighbour ``other`` (xj0, ..., vj2; none if jb < 0); ``clear`` (c_i, b_i), ``vt`` its target
    velocity (3 scalars), ``law`` the law's tuple (repulsive family, k_r, p, obstacle family, k_o, s, k).

    Takes tuples of scalars and returns scalars (u0, u1, u2, obstacle index, V, V_r,
    V_o, dV_r, dV_o); the kernels gather and write. ``printed``: dD/dt with 4 |q| for 4 q, the chain
    rule as the thesis prints it (Eq. 2.26, reading R1; ``controller.chain_rule: printed``). Handing it the state
    arrays instead made numba's code three to eight times slower.
    """
    xi0, xi1, xi2, vi0, vi1, vi2 = own
    xj0, xj1, xj2, vj0, vj1, vj2 = other
    ci, bi = clear
    vt0, vt1, vt2 = vt
    rep, k_r, p, ob, k_o, s, k = law
    vr = 0.0
    dvr = 0.0
    if jb >= 0:
        r0 = xi0 - xj0
        r1 = xi1 - xj1
        r2 = xi2 - xj2
        q = (r0 * r0 + r1 * r1 + r2 * r2) - ci**2
        D = q * q
        dD = 4.0 * (abs(q) if printed else q) * (r0 * (vi0 - vj0) + r1 * (vi1 - vj1) + r2 * (vi2 - vj2))
        vr, dvdD = _family(rep, D, p)
        dvr = dvdD * dD
    ob_i = nearest_obstacle(xi0, xi1, xi2, obst)
    vo = 0.0
    dvo = 0.0
    if ob_i >= 0:
        r0 = xi0 - obst[ob_i, 0]
        r1 = xi1 - obst[ob_i, 1]
        r2 = xi2 - obst[ob_i, 2]
        q = (r0 * r0 + r1 * r1 + r2 * r2) - bi**2
        D = q * q
        dD = 4.0 * (abs(q) if printed else q) * (r0 * vi0 + r1 * vi1 + r2 * vi2)
        vo, dvdD = _family(ob, D, s)
        dvo = dvdD * dD
    shape = 1.0 + k_r * vr + k_o * vo
    gain = (2.0 * k + k_r * dvr + k_o * dvo) / (2.0 * shape)
    if math.isnan(gain) or gain == math.inf:
        gain = SINGULAR_GAIN
    elif gain == -math.inf:
        gain = -SINGULAR_GAIN
    e0 = vi0 - vt0
    e1 = vi1 - vt1
    e2 = vi2 - vt2
    V = 0.5 * (e0 * e0 + e1 * e1 + e2 * e2) * shape
    return -gain * e0, -gain * e1, -gain * e2, ob_i, V, vr, vo, dvr, dvo


_SCALE_DOWN = 2.0**-600


@njit(cache=True, inline="always")
def _saturated(u0, u1, u2, lim, mode):  # pragma: no cover - compiled
    """Eq. 2.40 on one command (component-wise with ``mode & 2``): (a0, a1, a2, bound active)."""
    # |u|^2 overflows above ~1e154: a bounded agent's command that large is first scaled by 2^-600
    # (exact: a power of two), so that the bound keeps its direction. Selects, not branches: a
    # branch here stopped the compiler vectorising the loop (twice as slow, measured).
    big = max(abs(u0), abs(u1), abs(u2))
    k = _SCALE_DOWN if (big > 1e150) & (lim < math.inf) else 1.0
    w0, w1, w2 = u0 * k, u1 * k, u2 * k  # u itself, bit for bit, when k = 1
    # an infinite component (the singular gain times a huge error) counts as 1, the finite ones as 0
    inf = (big == math.inf) & (lim < math.inf)  # unbounded, it stays infinite: the run stops on it
    w0 = (math.copysign(1.0, u0) if math.isinf(u0) else 0.0) if inf else w0
    w1 = (math.copysign(1.0, u1) if math.isinf(u1) else 0.0) if inf else w1
    w2 = (math.copysign(1.0, u2) if math.isinf(u2) else 0.0) if inf else w2
    norm = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    sc = lim / norm if norm > lim * k else 1.0
    if mode & 2:  # component-wise: NaN stays NaN, as numpy's clip
        a0 = lim if u0 > lim else (-lim if u0 < -lim else u0)
        a1 = lim if u1 > lim else (-lim if u1 < -lim else u1)
        a2 = lim if u2 > lim else (-lim if u2 < -lim else u2)
        return a0, a1, a2, (abs(u0) > lim) | (abs(u1) > lim) | (abs(u2) > lim)
    return w0 * sc, w1 * sc, w2 * sc, norm > lim * k


@njit(cache=True, inline="always")
def _thesis_law_among_all_pairs(i, bb, state, vt, per_agent, scene):  # pragma: no cover - compiled
    """Agent i of swarm ``bb`` whose state ``state`` (x, v) (N, 3) is that swarm's: its nearest
    neighbour by brute force (ties to the lowest index; none beyond the sensing range), the law
    (:func:`thesis_law_of_agent`) and Eq. 2.40 (component-wise with ``mode & 2``: ``controller.saturation:
    component``, the text after Eq. 2.39, reading R4).

    ``vt``, ``per_agent``, ``scene`` as :func:`closed_loop`'s (every swarm's). Returns (the nearest
    regardless of the range, the neighbour sensed or -1, the law's nine outputs, (a0, a1, a2, bound
    active)); the callers write them. Reads only: the arrays it would write, in a tuple, would lose
    the writes in a parallel loop (numba 0.68)."""
    x, v = state
    c, b, bound = per_agent
    obst, law, R2, mode = scene
    xi0, xi1, xi2 = x[i, 0], x[i, 1], x[i, 2]
    best = math.inf
    jb = -1
    for j in range(x.shape[0]):
        if j == i:
            continue
        r0 = xi0 - x[j, 0]
        r1 = xi1 - x[j, 1]
        r2 = xi2 - x[j, 2]
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        if d2 < best:  # strict: the lowest index keeps a tie
            best = d2
            jb = j
    near = jb
    if best > R2:
        jb = -1
    jj = max(jb, 0)
    tr = 1 if vt.shape[1] > 1 else 0
    out = thesis_law_of_agent(
        (xi0, xi1, xi2, v[i, 0], v[i, 1], v[i, 2]),
        (x[jj, 0], x[jj, 1], x[jj, 2], v[jj, 0], v[jj, 1], v[jj, 2]),
        jb,
        (c[bb, i], b[bb, i]),
        (vt[bb, i * tr, 0], vt[bb, i * tr, 1], vt[bb, i * tr, 2]),
        obst,
        law,
        mode & 1,
    )
    return near, jb, out, _saturated(out[0], out[1], out[2], bound[bb, i], mode)


@njit(cache=True)
def closed_loop(state, vt, per_agent, scene, outputs):  # pragma: no cover - compiled
    """Brute-force neighbours (ties to the lowest index), then the law, for every agent.

    ``state`` (x, v) (B, N, 3); ``vt`` (B, 1, 3) one target velocity per swarm, or (B, N, 3) one per
    agent (per-group targets); ``per_agent`` (c, b, bound) (B, N); ``scene`` (obstacles (M, 3), the
    law's tuple of :func:`thesis_law_of_agent`, R2 = R^2 the squared sensing range, mode); ``outputs``
    (a, active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo), (B, N, ...) each, written.
    """
    x, v = state
    a, active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo = outputs
    for bb in range(x.shape[0]):
        swarm = (x[bb], v[bb])
        for i in range(x.shape[1]):
            _, jb, out, sat = _thesis_law_among_all_pairs(i, bb, swarm, vt, per_agent, scene)
            nbr[bb, i] = jb
            a[bb, i, 0], a[bb, i, 1], a[bb, i, 2], active[bb, i] = sat
            desired[bb, i, 0], desired[bb, i, 1], desired[bb, i, 2], oidx[bb, i] = out[0], out[1], out[2], out[3]
            V[bb, i], Vr[bb, i], Vo[bb, i], dVr[bb, i], dVo[bb, i] = out[4], out[5], out[6], out[7], out[8]


@njit(cache=True)
def rk_step(state, vt, per_agent, scene, tableau, a0):  # pragma: no cover - compiled
    """One explicit Runge-Kutta step of the closed loop, law re-evaluated at every stage.

    ``state``, ``vt``, ``per_agent``, ``scene`` as :func:`closed_loop`'s; ``tableau`` (A, bw, dt)
    the Butcher table and the step; ``a0`` the command at the state (the first stage)."""
    x, v = state
    A, bw, dt = tableau
    B, N, _ = x.shape
    S = bw.shape[0]
    kx = np.empty((S, B, N, 3))
    kv = np.empty((S, B, N, 3))
    kx[0] = v
    kv[0] = a0
    active = np.empty((B, N), dtype=np.bool_)
    nbr = np.empty((B, N), dtype=np.int64)
    oidx = np.empty((B, N), dtype=np.int64)
    desired = np.empty((B, N, 3))
    V = np.empty((B, N))
    Vr = np.empty((B, N))
    Vo = np.empty((B, N))
    dVr = np.empty((B, N))
    dVo = np.empty((B, N))
    xs = np.empty((B, N, 3))
    vs = np.empty((B, N, 3))
    for st in range(1, S):
        xs[:] = x
        vs[:] = v
        for j in range(st):
            w = dt * A[st, j]
            if w != 0.0:
                xs += w * kx[j]
                vs += w * kv[j]
        kx[st] = vs
        closed_loop((xs, vs), vt, per_agent, scene, (kv[st], active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo))
    x_out = x.copy()
    v_out = v.copy()
    for j in range(S):
        w = dt * bw[j]
        if w != 0.0:
            x_out += w * kx[j]
            v_out += w * kv[j]
    return x_out, v_out


@njit(cache=True, inline="always")
def stage_scratch(N):  # pragma: no cover - compiled
    """What the sensed batch loop's stage evaluations write and nobody keeps, for one swarm of N: active, nearest
    neighbour, true nearest, obstacle, desired command (N, 3), and one row for every per-agent
    scalar (V_i and its parts, written one after another)."""
    return (
        np.empty(N, dtype=np.bool_),
        np.empty(N, dtype=np.int64),
        np.empty(N, dtype=np.int64),
        np.empty(N, dtype=np.int64),
        np.empty((N, 3)),
        np.empty(N),
    )


@njit(cache=True, inline="always")
def rk_first(v, bb, a, kx, kv):  # pragma: no cover - compiled
    """The first stage's slopes of swarm ``bb``: kx[0] = v[bb], kv[0] = a (N, 3), the command at the sample."""
    for i in range(a.shape[0]):
        for d in range(3):
            kx[0, i, d] = v[bb, i, d]
            kv[0, i, d] = a[i, d]


@njit(cache=True, inline="always")
def rk_stage(state, bb, kx, kv, at, xs, vs):  # pragma: no cover - compiled
    """Stage g's state of swarm ``bb``: (xs, vs) (N, 3) = (x, v)[bb] + dt sum_j A[g, j] (kx, kv)[j],
    with ``state`` (x, v) and ``at`` (A, g, dt); and kx[g] = vs (the explicit Runge-Kutta step of
    :func:`rk_step`, term for term). The written arrays come one by one (a parallel loop's body
    may inline it)."""
    x, v = state
    A, g, dt = at
    for i in range(xs.shape[0]):
        for d in range(3):
            xv = x[bb, i, d]
            vv = v[bb, i, d]
            for j in range(g):
                w = dt * A[g, j]
                if w != 0.0:
                    xv = xv + w * kx[j, i, d]
                    vv = vv + w * kv[j, i, d]
            xs[i, d] = xv
            vs[i, d] = vv
            kx[g, i, d] = vv


@njit(cache=True, inline="always")
def rk_finish(x, v, bb, kx, kv, bw, dt):  # pragma: no cover - compiled
    """The step of swarm ``bb`` in place: (x, v)[bb] += dt sum_j bw[j] (kx, kv)[j]."""
    for i in range(x.shape[1]):
        for d in range(3):
            xv = x[bb, i, d]
            vv = v[bb, i, d]
            for j in range(bw.shape[0]):
                w = dt * bw[j]
                if w != 0.0:
                    xv = xv + w * kx[j, i, d]
                    vv = vv + w * kv[j, i, d]
            x[bb, i, d] = xv
            v[bb, i, d] = vv


@njit(cache=True, parallel=True)
def run_steps(state, vt, per_agent, scene, tableau, step_last, samples):  # pragma: no cover - compiled
    """S = len(xs_out) samples and steps of B independent swarms in one call, a thread per slice of swarms.

    ``state``, ``vt``, ``per_agent``, ``scene`` as :func:`closed_loop`'s, ``tableau`` (A, bw, dt)
    as :func:`rk_step`'s; ``samples`` (xs_out, vs_out, a_out, active_out, nbr_out, oidx_out,
    desired_out, V_out, Vr_out, Vo_out, dVr_out, dVo_out, near_out), (S, B, N, ...) each, written.
    Sample s is the state at the start of step s and its evaluation (the simulator's sample); the
    step from it is the explicit Runge-Kutta step of :func:`rk_step`, term for term, so the result
    is bit-identical to S calls of ``closed_loop`` and ``rk_step``. ``x``, ``v`` (B, N, 3) are
    advanced in place; without ``step_last`` the last sample is evaluated but not stepped from (the
    run's final sample). ``near_out``: each sample's nearest neighbours regardless of the range.

    The body of a swarm stays in the parallel loop, written array by array: as a function of its
    own it ran 1.4 times slower (compiled without the parallel pipeline), and inside the loop an
    inlined function's writes through a tuple of arrays are lost (numba 0.68).
    """
    # unpacked here and packed again in the loop's body: a parallel loop cannot take a tuple that
    # holds tuples or mixed types from outside it (numba 0.68's gufunc wrapper)
    x, v = state
    c, b, bound = per_agent
    obst, law, R2, mode = scene
    rep, k_r, p, ob, k_o, s, k = law
    A, bw, dt = tableau
    xs_out, vs_out, a_out, active_out, nbr_out, oidx_out, desired_out = samples[:7]
    V_out, Vr_out, Vo_out, dVr_out, dVo_out, near_out = samples[7:]
    B, N, _ = x.shape
    S = xs_out.shape[0]
    St = bw.shape[0]
    for bb in prange(B):
        kx = np.empty((St, N, 3))
        kv = np.empty((St, N, 3))
        xs = np.empty((N, 3))
        vs = np.empty((N, 3))
        swarm = (c, b, bound)
        swarm_scene = (obst, (rep, k_r, p, ob, k_o, s, k), R2, mode)
        for st in range(S):
            for i in range(N):
                for d in range(3):
                    xs_out[st, bb, i, d] = x[bb, i, d]
                    vs_out[st, bb, i, d] = v[bb, i, d]
            sample = (x[bb], v[bb])  # once per sample: a view made per agent costs its reference counts
            # the sample's rows, once per sample too (and kv[g] once per stage): indexing the whole arrays at
            # every store cost 5 %
            a_s, act_s, nbr_s, oidx_s = a_out[st, bb], active_out[st, bb], nbr_out[st, bb], oidx_out[st, bb]
            des_s, near_s = desired_out[st, bb], near_out[st, bb]
            V_s, Vr_s, Vo_s, dVr_s, dVo_s = (
                V_out[st, bb],
                Vr_out[st, bb],
                Vo_out[st, bb],
                dVr_out[st, bb],
                dVo_out[st, bb],
            )
            for i in range(N):
                near, jb, out, sat = _thesis_law_among_all_pairs(i, bb, sample, vt, swarm, swarm_scene)
                near_s[i] = near
                nbr_s[i] = jb
                a_s[i, 0] = sat[0]
                a_s[i, 1] = sat[1]
                a_s[i, 2] = sat[2]
                act_s[i] = sat[3]
                des_s[i, 0] = out[0]
                des_s[i, 1] = out[1]
                des_s[i, 2] = out[2]
                oidx_s[i] = out[3]
                V_s[i] = out[4]
                Vr_s[i] = out[5]
                Vo_s[i] = out[6]
                dVr_s[i] = out[7]
                dVo_s[i] = out[8]
            if st == S - 1 and not step_last:
                break
            rk_first(v, bb, a_out[st, bb], kx, kv)
            for g in range(1, St):
                rk_stage((x, v), bb, kx, kv, (A, g, dt), xs, vs)
                stage = (xs, vs)
                kvg = kv[g]
                for i in range(N):  # a stage's evaluation: only the command is kept
                    sat = _thesis_law_among_all_pairs(i, bb, stage, vt, swarm, swarm_scene)[3]
                    kvg[i, 0] = sat[0]
                    kvg[i, 1] = sat[1]
                    kvg[i, 2] = sat[2]
            rk_finish(x, v, bb, kx, kv, bw, dt)

"""The compiled batch loop of the sensed loop: any compiled law, with or without the filter.

:func:`run_sensed_steps` runs S samples and steps of B independent small swarms in one call, a
thread per slice of swarms and no Python per step, as :func:`~swarmfield.engine.fused_kernels.run_steps`
does for the thesis's law alone. Each evaluation is the sensed loop's
(:class:`~swarmfield.engine.sensed.SensingLoop`, its compiled paths) for one swarm:

1. the k nearest from all pairs (:func:`_k_nearest_of_all_pairs`: stable, ties to the lowest index, a
   neighbour at exactly the sensing range sensed), as :func:`~swarmfield.sensing.neighbourhood.k_nearest`;
2. the law: the thesis's (:func:`~swarmfield.engine.fused_kernels.thesis_law_of_agent`, given the nearest
   sensed neighbour) or a neighbourhood law (:func:`~swarmfield.laws.kernels.agent_law`);
3. behind a filter, the right-hand rule where a jam is in force (:mod:`swarmfield.safety.jams`),
   then the filter's own per-agent problem (the ``backup`` form's
   :func:`~swarmfield.safety.backup_indexed.filter_agent_in_place`, the pairwise forms'
   :func:`~swarmfield.safety.pairwise.pairwise_filter_agent`) and the ``stop`` fallback;
4. saturation (Eq. 2.40, or component-wise), then the jam timers.

Behind the filter the command is held over the step (zero-order hold, as the simulator does);
without one the loop is closed at every Runge-Kutta stage. The same functions and the same order
of operations as the step-by-step loop, so the results are the same bit for bit
(``tests/engine/test_batch_loop.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.engine.fused_kernels import rk_finish, rk_first, rk_stage, stage_scratch, thesis_law_of_agent
from swarmfield.laws.kernels import agent_law, saturated
from swarmfield.safety.backup_indexed import filter_agent_in_place
from swarmfield.safety.pairwise import pairwise_filter_agent
from swarmfield.sensing.k_nearest import offer

__all__ = ["run_sensed_steps", "THESIS", "FILTER_NONE", "FILTER_BACKUP", "FILTER_PAIRWISE"]

#: The law code of the thesis's law (the neighbourhood laws keep theirs, :mod:`swarmfield.laws.kernels`).
THESIS = 0
#: The filter codes: none, the ``backup`` form, the ``braking`` and ``exponential`` forms.
FILTER_NONE, FILTER_BACKUP, FILTER_PAIRWISE = 0, 1, 2


@njit(cache=True, inline="always")
def _k_nearest_of_all_pairs(x, i, N, K, R2, rank, bj, bd):  # pragma: no cover - compiled
    """Agent i's K nearest in ``x`` (1, N, 3) into row i of ``bj`` (N, K), nearest first, by the
    cell list's own insertion (:func:`~swarmfield.sensing.k_nearest.offer`, ties to the lowest rank);
    returns the nearest regardless of range.

    As :func:`~swarmfield.sensing.neighbourhood.k_nearest`'s stable sort: a distance that is not
    finite counts as infinite (the agent itself too), and slots beyond the range R2 (squared) are -1.
    """
    for q in range(K):
        bd[i, q] = math.inf
        bj[i, q] = -1
    for j in range(N):
        r0 = x[0, i, 0] - x[0, j, 0]
        r1 = x[0, i, 1] - x[0, j, 1]
        r2 = x[0, i, 2] - x[0, j, 2]
        d = r0 * r0 + r1 * r1 + r2 * r2
        offer(math.inf if j == i or not math.isfinite(d) else d, j, rank, bd, bj, i, K)
    nearest = bj[i, 0]
    for q in range(K):
        if not bd[i, q] <= R2:
            bj[i, q] = -1
    return nearest


@njit(cache=True, inline="always")
def _creep(p0, p1, p2, speed):  # pragma: no cover - compiled
    """:func:`~swarmfield.safety.jams.creep_velocity` of one offset."""
    r = max(math.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-300)
    n0, n1, n2 = p0 / r, p1 / r, p2 / r
    d0, d1, d2 = n1 + 0.3 * n0, -n0 + 0.3 * n1, 0.0 + 0.3 * n2
    nd = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-300)
    return speed * d0 / nd, speed * d1 / nd, speed * d2 / nd


@njit(cache=True)
def _sensed_evaluation(bb, stage, scene, sensing, law, scratch, rows, diag):  # pragma: no cover - compiled
    """Steps 1, 2 and 4 of the module doc for swarm ``bb`` at ``stage`` (xs, vs) (1, N, 3): the
    applied command into ``rows[0]`` (N, 3); with ``diag`` the sample's other outputs.

    ``scene``, ``sensing``, ``law`` as :func:`run_sensed_steps`'s; ``scratch`` (idx (1, N, K), dk
    (N, K), rank, near (N,)) written; ``rows`` (a, active, nbr, near, oidx, desired, V, Vr, Vo, dVr,
    dVo), rows of swarm ``bb``, written."""
    xs, vs = stage
    vt, c, b, bound, obst, slot, spacing = scene
    K, kl, _, R2 = sensing
    code, prm, tp, component = law
    idx, dk, rank, near = scratch
    a_out, act_out, nbr_out, near_out, oidx_out, des_out, V_out, Vr_out, Vo_out, dVr_out, dVo_out = rows
    thesis = (int(tp[0]), tp[1], int(tp[2]), int(tp[3]), tp[4], int(tp[5]), tp[6])
    printed = int(tp[7])
    N = xs.shape[1]
    tr = 1 if vt.shape[1] > 1 else 0
    bj = idx[0]
    for i in range(N):
        if N < 2:
            for q in range(K):
                bj[i, q] = -1
            near[i] = -1
        else:
            near[i] = _k_nearest_of_all_pairs(xs, i, N, K, R2, rank, bj, dk)
    for i in range(N):
        v0, v1, v2 = vt[bb, i * tr, 0], vt[bb, i * tr, 1], vt[bb, i * tr, 2]
        if code == THESIS:
            jb = idx[0, i, 0]
            jj = max(jb, 0)
            u0, u1, u2, ob_i, V, vr, vo, dvr, dvo = thesis_law_of_agent(
                (xs[0, i, 0], xs[0, i, 1], xs[0, i, 2], vs[0, i, 0], vs[0, i, 1], vs[0, i, 2]),
                (xs[0, jj, 0], xs[0, jj, 1], xs[0, jj, 2], vs[0, jj, 0], vs[0, jj, 1], vs[0, jj, 2]),
                jb, (c[bb, i], b[bb, i]), (v0, v1, v2), obst, thesis, printed,
            )  # fmt: skip
            if diag:
                V_out[i], Vr_out[i], Vo_out[i], dVr_out[i], dVo_out[i] = V, vr, vo, dvr, dvo
        else:
            own = (v0, v1, v2, c[bb, i], b[bb, i], spacing[bb])
            u0, u1, u2, ob_i = agent_law(prm, xs, vs, (idx, kl), (0, i, bb), own, obst, slot)
        if diag:
            des_out[i, 0], des_out[i, 1], des_out[i, 2] = u0, u1, u2
            oidx_out[i] = ob_i
            nbr_out[i] = idx[0, i, 0]
            near_out[i] = near[i]
        a0, a1, a2, hit = saturated(u0, u1, u2, bound[bb, i], component)
        a_out[i, 0], a_out[i, 1], a_out[i, 2] = a0, a1, a2
        if diag:
            act_out[i] = hit


@njit(cache=True)
def _sensed_swarm_steps(bb, state, scene, settings, outputs, shared):  # pragma: no cover - compiled
    """:func:`run_sensed_steps` for swarm ``bb``, its samples and steps: ``settings`` (sensing, law,
    safety, clock) and ``outputs`` (samples, flags) as that function's; the filter's rows shared
    by the swarms, ``shared`` (xf, vf, cf, af, bf, unom, fidx, p_o, bo, fout, status, vert, x_zero),
    each swarm writing its own.

    A function of its own, called from the parallel loop, rather than that loop's body: the
    parallel lowering of a body this size cost most of a minute to compile, and the writes of an
    inlined function through a tuple of arrays are lost in a parallel loop's body (numba 0.68)."""
    x, v = state
    vt, c, b, bound, obst, slot, spacing = scene
    sensing, law, safety, clock = settings
    K, kl, ks, R2 = sensing
    code, prm, tp, component = law
    filt, fprm, jam, jprm, timer, until, jammed = safety
    n0, dt, A, bw, step_last = clock
    samples, flags = outputs
    xs_out, vs_out, a_out, act_out, nbr_out, near_out, oidx_out, des_out = samples[:8]
    V_out, Vr_out, Vo_out, dVr_out, dVo_out = samples[8:]
    filt_out, inf_out, jam_out = flags
    xf, vf, cf, af, bf, unom, fidx, p_o, bo, fout, status, vert, x_zero = shared
    N = x.shape[1]
    S = xs_out.shape[0]
    St = bw.shape[0]
    thesis = code == THESIS
    filtered = filt != FILTER_NONE
    M = obst.shape[0]
    margin = fprm[0]
    diag_on = S > 0  # known at run time only: literal True and False would compile the evaluation twice
    diag_off = not diag_on
    base = bb * N
    kx = np.empty((St, N, 3))
    kv = np.empty((St, N, 3))
    xs = np.empty((1, N, 3))
    vs = np.empty((1, N, 3))
    idx = np.empty((1, N, K), dtype=np.int64)
    dk = np.empty((N, K))
    rank = np.arange(N)  # ties to the lowest index
    near = np.empty(N, dtype=np.int64)
    scratch = (idx, dk, rank, near)
    act, nb, nr, oi, de, s1 = stage_scratch(N)
    for st in range(S):
        for i in range(N):
            for d in range(3):
                xs[0, i, d] = x[bb, i, d]
                vs[0, i, d] = v[bb, i, d]
                xs_out[st, bb, i, d] = x[bb, i, d]
                vs_out[st, bb, i, d] = v[bb, i, d]
        ts = st if thesis else 0  # the thesis law's outputs; the other laws' are (1, 1, 1) and not written
        tb = bb if thesis else np.int64(0)
        rows = (
            a_out[st, bb], act_out[st, bb], nbr_out[st, bb], near_out[st, bb], oidx_out[st, bb], des_out[st, bb],
            V_out[ts, tb], Vr_out[ts, tb], Vo_out[ts, tb], dVr_out[ts, tb], dVo_out[ts, tb],
        )  # fmt: skip
        _sensed_evaluation(bb, (xs, vs), scene, sensing, law, scratch, rows, diag_on)
        if filtered:
            t = float(n0 + st) * dt
            for i in range(N):
                m = base + i
                u0, u1, u2 = des_out[st, bb, i, 0], des_out[st, bb, i, 1], des_out[st, bb, i, 2]
                ruled = False
                jb = idx[0, i, 0]
                if jam and t < until[bb, i] and jb >= 0:  # the right-hand rule (safety.jams)
                    ruled = True
                    g = base + jb
                    c0, c1, c2 = _creep(xf[m, 0] - xf[g, 0], xf[m, 1] - xf[g, 1], xf[m, 2] - xf[g, 2], jprm[3])
                    u0 = jprm[4] * (c0 - vf[m, 0])
                    u1 = jprm[4] * (c1 - vf[m, 1])
                    u2 = jprm[4] * (c2 - vf[m, 2])
                filt_out[st, bb, i] = ruled
                unom[m, 0], unom[m, 1], unom[m, 2] = u0, u1, u2
                for q in range(ks):
                    fidx[m, q] = idx[0, i, q]
                for o in range(M):
                    for d in range(3):
                        p_o[m, o, d] = xf[m, d] - obst[o, d]
                    bo[m, o] = b[bb, i] + margin if filt == FILTER_BACKUP else b[bb, i]
            for i in range(N):
                m = np.int64(base + i)
                status[m] = 0  # the backup form writes only where it acts
                if filt == FILTER_BACKUP:
                    sensed = (fidx, np.int64(fprm[9]), margin, np.int64(N))
                    search = (fprm[1], fprm[2], int(fprm[3]), int(fprm[4]))
                    filter_rows = (unom, x_zero, xf, vf, af, cf)
                    filter_agent_in_place(m, (fout, status), filter_rows, sensed, (p_o, bo, vert), search)
                else:
                    barrier = (fprm[7] != 0.0, fprm[5], fprm[6])
                    filter_rows = (unom, xf, vf, af, cf)
                    pairwise_filter_agent(
                        m, (fout, status), filter_rows, (fidx, margin, np.int64(N)), (p_o, bf), barrier
                    )
                    if fprm[8] != 0.0 and status[m] == 2:  # the stop fallback (filter._stop_where_infeasible)
                        w0, w1, w2 = vf[m, 0], vf[m, 1], vf[m, 2]
                        speed = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
                        gain = af[m] / max(speed, 1e-300)
                        if speed > 0:
                            fout[m, 0], fout[m, 1], fout[m, 2] = -w0 * gain, -w1 * gain, -w2 * gain
                        else:
                            fout[m, 0], fout[m, 1], fout[m, 2] = 0.0, 0.0, 0.0
                held = status[m] != 0
                inf_out[st, bb, i] = status[m] == 2
                filt_out[st, bb, i] = filt_out[st, bb, i] | held
                a0, a1, a2, hit = saturated(fout[m, 0], fout[m, 1], fout[m, 2], af[m], component)
                a_out[st, bb, i, 0], a_out[st, bb, i, 1], a_out[st, bb, i, 2] = a0, a1, a2
                act_out[st, bb, i] = hit
                # the jam timers (JamMonitor.observe), from the filter's own hold
                row = i if vt.shape[1] > 1 else 0
                small = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2) <= jprm[1] * af[m]
                e0 = vf[m, 0] - vt[bb, row, 0]
                e1 = vf[m, 1] - vt[bb, row, 1]
                e2 = vf[m, 2] - vt[bb, row, 2]
                far = e0 * e0 + e1 * e1 + e2 * e2 > jprm[5]
                timer[bb, i] = timer[bb, i] + jprm[6] if held and small and far else 0.0
                jammed[bb, i] = timer[bb, i] >= jprm[0] - 1e-9
                if jammed[bb, i]:
                    until[bb, i] = t + jprm[2]
                jam_out[st, bb, i] = jammed[bb, i]
        if st == S - 1 and not step_last:
            break
        rk_first(v, bb, a_out[st, bb], kx, kv)
        for g in range(1, St):
            rk_stage(state, bb, kx, kv, (A, g, dt), xs[0], vs[0])
            if filtered:  # held over the step
                for i in range(N):
                    for d in range(3):
                        kv[g, i, d] = a_out[st, bb, i, d]
            else:  # the loop closed at the stage
                stage_rows = (kv[g], act, nb, nr, oi, de, s1, s1, s1, s1, s1)
                _sensed_evaluation(bb, (xs, vs), scene, sensing, law, scratch, stage_rows, diag_off)
        rk_finish(x, v, bb, kx, kv, bw, dt)


@njit(cache=True, parallel=True)
def run_sensed_steps(state, scene, sensing, law, safety, clock, samples, flags):  # pragma: no cover - compiled
    """S = len(xs_out) samples and steps of B swarms of the sensed loop, a thread per slice of swarms.

    Parameters
    ----------
    state : (x, v), (B, N, 3) each: the state at the first sample, advanced in place.
    scene : (vt, c, b, bound, obst, slot, spacing): vt (B, 1, 3) or (B, N, 3) v*; c, b, bound (B, N);
        obst (M, 3) point obstacles; slot, spacing (B, N, 3), (B,) the formation's (NaN: none).
    sensing : (K, kl, ks, R2): neighbours sensed (at most N - 1), the law's and the filter's share
        of them, and the squared sensing range.
    law : (code, prm, tp, component): :data:`THESIS` or a law code of :mod:`swarmfield.laws.kernels`,
        and its parameters; tp the thesis law's (repulsive family, k_r, p, obstacle family, k_o, s,
        k, printed); component-wise saturation instead of Eq. 2.40.
    safety : (filt, fprm, jam, jprm, timer, until, jammed): the filter code (:data:`FILTER_NONE`
        ...) and its parameters (margin, period, tolerance, iterations, drop, rate, share,
        exponential, stop, the backup form's always-guarded k); the right-hand rule is on, and the
        jam detector's (after, command, hold, speed, gain, eps, period); timer, until, jammed (B, N)
        its state, kept in place.
    clock : (n0, dt, A, bw, step_last): the first sample's step number and the step; the Butcher
        table; step from the last sample too.
    samples : (xs_out, vs_out, a_out, act_out, nbr_out, near_out, oidx_out, des_out, V_out, Vr_out,
        Vo_out, dVr_out, dVo_out), written.
    flags : (filt_out, inf_out, jam_out), written.

    Notes
    -----
    The outputs are (S, B, N, ...) as the simulator's samples; V_out ... dVo_out only for the thesis
    law and the flags only behind a filter (else (1, 1, 1) and not written).
    """
    # unpacked here and packed again in the loop's body: a parallel loop cannot take a tuple that
    # holds tuples or mixed types from outside it (numba 0.68's gufunc wrapper)
    x, v = state
    vt, c, b, bound, obst, slot, spacing = scene
    K, kl, ks, R2 = sensing
    code, prm, tp, component = law
    filt, fprm, jam, jprm, timer, until, jammed = safety
    n0, dt, A, bw, step_last = clock
    xs_out, vs_out, a_out, act_out, nbr_out, near_out, oidx_out, des_out = samples[:8]
    V_out, Vr_out, Vo_out, dVr_out, dVo_out = samples[8:]
    filt_out, inf_out, jam_out = flags
    B, N, _ = x.shape
    L = B * N
    M = obst.shape[0]
    xf = x.reshape((L, 3))
    vf = v.reshape((L, 3))
    cf = c.reshape(L)
    af = bound.reshape(L)
    # the filter's per-agent rows, shared by the threads (each writes its own swarm's)
    unom = np.empty((L, 3))
    fidx = np.empty((L, ks), dtype=np.int64)
    p_o = np.empty((L, M, 3))
    bo = np.empty((L, M))
    bf = b.reshape(L)
    fout = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    vert = np.zeros(M, dtype=np.bool_)
    x_zero = np.zeros(3)
    for sw in prange(B):
        # np.int64: prange's index is unsigned, and mixed with signed ones it makes floats
        _sensed_swarm_steps(
            np.int64(sw),
            (x, v),
            (vt, c, b, bound, obst, slot, spacing),
            (
                (K, kl, ks, R2),
                (code, prm, tp, component),
                (filt, fprm, jam, jprm, timer, until, jammed),
                (n0, dt, A, bw, step_last),
            ),
            (
                (
                    xs_out,
                    vs_out,
                    a_out,
                    act_out,
                    nbr_out,
                    near_out,
                    oidx_out,
                    des_out,
                    V_out,
                    Vr_out,
                    Vo_out,
                    dVr_out,
                    dVo_out,
                ),
                (filt_out, inf_out, jam_out),
            ),
            (xf, vf, cf, af, bf, unom, fidx, p_o, bo, fout, status, vert, x_zero),
        )

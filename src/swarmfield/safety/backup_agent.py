"""One agent's ``backup`` filter, compiled: the per-agent problem of :mod:`swarmfield.safety.backup`
(its module doc states the barrier, the blend and how it is computed safely). Both of that module's
forms, from a neighbourhood's arrays and from the neighbour indices in place, and the batch loop of
:mod:`swarmfield.engine.batch_kernels` run this function for each agent that needs it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarmfield.safety.braking import (
    backup_gain,
    braked_distance,
    curve,
    dot,
    held,
    held_period_keeps,
    keeps,
    keeps_robust,
    sample_times,
    seg_dist,
)

__all__ = ["filter_agent", "deviation_room"]


@njit(cache=True, inline="always")
def deviation_room(m, c, share):  # pragma: no cover - compiled
    """The largest deviation D with -m D + share (m^2 - c^2) >= 0 (0 if m <= c)."""
    return share * (m * m - c * c) / m if m > c else 0.0


@njit(cache=True)
def filter_agent(i, result, own, pairs, obstacles, search):  # pragma: no cover - compiled
    """Filter agent i's command into out[i], status[i] (the form of :mod:`swarmfield.safety.backup`).

    result = (out, status); own = (u_nom, x_zero, v, a): the rows of every agent's nominal command,
    a zero vector, velocity and bound; pairs = (p, vj, aj, cpair, present, reach): per agent and
    sensed neighbour q the offset, the neighbour's velocity and bound, the pair's distance, whether
    it is guarded and reach[i, q], how far the neighbour's true braking trajectory can be from the
    sensed one (0: exact; :mod:`swarmfield.safety.robust`); obstacles = (p_o, b, vert): offsets,
    clearances, which are vertical axes; search = (T, tol, iters, drop_lost).
    """
    out, status = result
    u_nom, x_zero, v, a = own
    p, vj, aj, cpair, present, reach = pairs
    p_o, b, vert = obstacles
    T, tol, iters, drop_lost = search
    K = present.shape[1]
    M = p_o.shape[1]
    J = K + M
    vi = v[i]
    ai = a[i]
    si = math.sqrt(dot(vi, vi))
    ub = np.empty(3)
    scale = backup_gain(si, ai, T)
    for d in range(3):
        ub[d] = -vi[d] * scale if si > 0.0 else 0.0
    un = u_nom[i]
    nn = math.sqrt(dot(un, un))
    sc = ai / nn if nn > ai else 1.0
    du = math.sqrt((un[0] * sc - ub[0]) ** 2 + (un[1] * sc - ub[1]) ** 2 + (un[2] * sc - ub[2]) ** 2)
    kappa = T * si / ai + 2.0 * T * T
    d_nom = kappa * du  # how far the nominal command can take the agent off its braking trajectory
    reach_i = braked_distance(si, ai, T)
    # 1. Cheap lower bounds on each pair's closest approach; most pairs stop here.
    needs = np.zeros(J, dtype=np.bool_)
    room = np.full(J, np.inf)
    c_of = np.empty(J)
    sh = np.empty(J)
    R = np.zeros(J)  # obstacles: a known map, own state exact
    for q in range(K):
        R[q] = reach[i, q]
    for q in range(J):
        if q < K:
            if not present[i, q]:
                continue
            c = cpair[i, q] + tol  # tol beyond c: a pair at rest on the boundary stays clear of rounding
            share = 0.25  # the neighbour keeps the other half of the slack
            w0, w1, w2 = vi[0] - vj[i, q, 0], vi[1] - vj[i, q, 1], vi[2] - vj[i, q, 2]  # no array a pair
            sj = math.sqrt(dot(vj[i, q], vj[i, q]))
            if aj[i, q] == ai:
                # same bound: the braking displacement is (max speed / a + T/2)-Lipschitz in v
                m0 = math.sqrt(dot(p[i, q], p[i, q])) - (max(si, sj) / ai + 0.5 * T) * math.sqrt(
                    w0 * w0 + w1 * w1 + w2 * w2
                )
            else:
                m0 = math.sqrt(dot(p[i, q], p[i, q])) - reach_i - braked_distance(sj, aj[i, q], T)
        else:
            o = q - K
            c = b[i, o] + tol  # the clearance, plus the radius of a sphere or cylinder
            share = 0.5  # a static obstacle takes nothing: all of it
            po = p_o[i, o]
            m0 = math.sqrt(po[0] ** 2 + po[1] ** 2 + (0.0 if vert[o] else po[2] ** 2)) - reach_i
        m0 -= R[q]  # the true closest approach is at least the sensed one less R
        c_of[q] = c
        sh[q] = share
        r0 = deviation_room(m0, c, share)
        room[q] = r0
        needs[q] = not (m0 > c and d_nom <= r0)
    if not needs.any():
        out[i] = un
        status[i] = 0
        return
    # 2. The pairs left: sample both braking trajectories, on a grid with the held period's end on it.
    t_end = (si + ai * T) / ai + 2.0 * T
    curv = ai
    for q in range(K):
        if needs[q]:
            sj = math.sqrt(dot(vj[i, q], vj[i, q]))
            t_end = max(t_end, sj / aj[i, q] + T)
            curv = max(curv, aj[i, q])
    # spacing for interpolation errors under tol; the held period's end on the grid
    h0 = t_end / min(max(int(math.ceil(t_end * math.sqrt((ai + curv) / (8.0 * tol)))), 2), 4096)
    taus, k1, h = sample_times(T, t_end, h0, 4096)
    n = len(taus) - 1
    # the largest deceleration of a braking trajectory from speed s is min(a, s/T) (the last period's)
    bend_i = min(ai, si / T)
    Bi = np.empty((n + 1, 3))
    curve(x_zero, vi, ai, T, taus, Bi)  # own position at the origin
    Bj = np.empty((n + 1, 3))
    Qs = np.empty((J, n + 1, 3))
    eqs = np.empty(J)
    m_lbs = np.empty(J)
    q0s = np.zeros((J, 3))
    ws = np.zeros((J, 3))
    betas = np.zeros((J, 3))
    worst = np.inf
    zero = np.zeros(3)
    for q in range(J):
        if not needs[q]:
            continue
        if q < K:
            vq = vj[i, q]
            aq = aj[i, q]
            sq = math.sqrt(dot(vq, vq))
            curve(-p[i, q], vq, aq, T, taus, Bj)
            bend_j = min(aq, sq / T)
            scale_j = backup_gain(sq, aq, T)
            for d in range(3):
                q0s[q, d] = p[i, q, d]
                ws[q, d] = vi[d] - vq[d]
                betas[q, d] = ub[d] + (vq[d] * scale_j if sq > 0.0 else 0.0)
        else:
            curve(-p_o[i, q - K], zero, 1.0, T, taus, Bj)
            bend_j = 0.0
            for d in range(3):
                q0s[q, d] = p_o[i, q - K, d]
                ws[q, d] = vi[d]
                betas[q, d] = ub[d]
        for m in range(n + 1):
            for d in range(3):
                Qs[q, m, d] = Bi[m, d] - Bj[m, d]
            if q >= K and vert[q - K]:
                Qs[q, m, 2] = 0.0  # a vertical cylinder: the horizontal distance to its axis
        if q >= K and vert[q - K]:
            q0s[q, 2] = 0.0
            ws[q, 2] = 0.0
            betas[q, 2] = 0.0
        eqs[q] = (bend_i + bend_j) * h * h / 8.0
        best = np.inf
        for m in range(n):
            best = min(best, seg_dist(Qs[q, m], Qs[q, m + 1]))
        m_lb = best - eqs[q]
        m_lbs[q] = m_lb
        # certainly lost only if even the most favourable truth within R is inside c
        worst = min(worst, m_lb + R[q] - c_of[q])
        room[q] = max(room[q], deviation_room(m_lb - R[q], c_of[q], sh[q]))
        if drop_lost and m_lb + R[q] - c_of[q] < -2.0 * tol:
            needs[q] = False  # lost to braking already: left to the nominal law
    lost = worst < -2.0 * tol
    if lost and not drop_lost:
        out[i] = ub  # already inside the set it should keep out of: brake
        status[i] = 2
        return
    # 3. The blend u = u_b + lam (u_nom - u_b): lam_safe is certain from the norm bound alone.
    lam_safe = 1.0
    for q in range(J):
        if needs[q]:
            lam_safe = min(lam_safe, room[q] / d_nom if d_nom > 0.0 else 1.0)
    X = np.empty((n + 1, 3))
    D = np.empty((n + 1, 3))
    u = np.empty(3)
    du = np.empty(3)
    lo, lam = lam_safe, 1.0
    hi = 1.0
    best_lam = lam_safe
    for it in range(iters + 1):
        if lam <= lo and it > 0:
            break
        for d in range(3):
            u[d] = ub[d] + lam * (un[d] * sc - ub[d])
            du[d] = u[d] - ub[d]
        held(x_zero, vi, u, ai, T, taus, X)
        for m in range(n + 1):
            for d in range(3):
                D[m, d] = X[m, d] - Bi[m, d]
        # delta's curvature: X's (u held, then braking from v + u T) and B_i's
        s1 = math.sqrt((vi[0] + u[0] * T) ** 2 + (vi[1] + u[1] * T) ** 2 + (vi[2] + u[2] * T) ** 2)
        ed = (max(math.sqrt(dot(u, u)), min(ai, s1 / T)) + bend_i) * h * h / 8.0
        ok = True
        for q in range(J):
            if not needs[q]:
                continue
            skip = 0
            if k1 > 0 and held_period_keeps(q0s[q], ws[q], betas[q], du, T, sh[q], c_of[q], m_lbs[q], R[q]):
                skip = k1
            if R[q] > 0.0:
                good = keeps_robust(Qs[q], D, c_of[q], sh[q], eqs[q], ed, R[q], skip)
            else:
                good = keeps(Qs[q], D, c_of[q] * c_of[q], sh[q], eqs[q], ed, skip)
            if not good:
                ok = False
                break
        if ok:
            best_lam = lam
            if it == 0:
                break
            lo = lam
        else:
            hi = lam
        lam = 0.5 * (lo + hi)
    if best_lam >= 1.0:
        out[i] = un
        status[i] = 2 if lost else 0
    else:
        for d in range(3):
            out[i, d] = ub[d] + best_lam * (un[d] * sc - ub[d])
        status[i] = 2 if lost else 1

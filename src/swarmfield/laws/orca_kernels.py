"""ORCA compiled (numba): the 2-D half-plane program and the 3-D half-space program, per agent.

This is van den Berg, Guy, Lin and Manocha's Optimal Reciprocal Collision Avoidance ("Reciprocal
n-body collision avoidance", ISRR 2009) as the RVO2 library (repository snape/RVO2, src/Agent.cc,
src/Agent.cpp before a rename; ``Agent::computeNewVelocity`` and ``linearProgram1/2/3``) and the
RVO2-3D library (repository snape/RVO2-3D, src/Agent.cc; ``linearProgram1-4``) define it, written from the same
arithmetic in the same order (so that in single precision the answers are RVO2's own, to the bit):

- one constraint per neighbour: the boundary of the truncated velocity obstacle (cut-off disc of
  radius (r_i + r_j)/tau_h around p_ij/tau_h, and its two legs; in 3-D the cone) nearest the relative
  velocity, shifted by half the way out (each agent takes half), or while the two overlap, the
  cut-off disc of one time step;
- the velocity nearest the preferred one within those half-planes (half-spaces) and the speed disc
  (ball): an incremental program that solves a one-dimensional program on a constraint's boundary
  when the current answer violates it (2-D: ``_lp1_2``/``_lp2_2``; 3-D: ``_lp1_3``/``_lp2_3``/``_lp3_3``);
- where that is infeasible (dense crowds), the fallback: the velocity that least violates the
  agents' constraints (2-D ``_lp3_2``, 3-D ``_lp4_3``: a program in one dimension more, over the
  bisectors of the constraints met so far).

Point obstacles are not RVO2's polygons: each is a static disc (2-D) or ball (3-D) of combined
radius ``b_i`` (the agent's obstacle clearance), given the same construction with the obstacle's
velocity 0, horizon ``time_horizon_obstacles`` and the whole way out (the agent alone avoids it).
Their constraints come first and stay hard in the fallback, as RVO2's obstacle lines do.

Generic in precision: every array (state, parameters, work) is float32 or float64 and numba
compiles one kernel for each; every constant comes from the parameter array, so float32 arrays run
the arithmetic in float32 throughout as RVO2's ``float`` does (the tests hold that to pyrvo and
rvo23d), and float64 arrays run it in double (the law's engine).

Entry kernels: :func:`orca_2d` and :func:`orca_3d`, each ``(state, index, obst, prm, work, out)``:

- ``state`` (B, N, 11): position (3), velocity (3), preferred velocity (3), radius r_i, and the
  combined obstacle radius;
- ``index`` (B, N, K) int64: the neighbours, nearest first, -1 unused (the cell list's k nearest,
  :mod:`swarmfield.sensing.neighbourhood`); those at or beyond ``neighbour_distance`` are skipped;
- ``obst`` (M, 3): point obstacles; ``prm``: :data:`PARAMS` (same dtype as ``state``);
- ``work`` (T, 2 (K + M), 4 or 6): each thread's constraints and its fallback's projected ones;
- ``out`` (B, N, 4): the new velocities, and 1 where the program was infeasible and the fallback
  chose the velocity (else 0).
"""

from __future__ import annotations

import math

from numba import njit, prange

__all__ = ["orca_2d", "orca_3d", "PARAMS", "STATE_COLUMNS"]

#: Entries of the parameter array ``prm``: RVO2's parameters, then the constants (in its precision).
PARAMS = (
    "time_horizon",
    "time_horizon_obstacles",
    "time_step",
    "max_speed",
    "neighbour_distance",
    "half",
    "one",
    "eps",
)
TH, THO, DT, VMAX, ND, HALF, ONE, EPS = range(8)
#: Columns of ``state``.
STATE_COLUMNS = 11


# ---------------------------------------------------------------- 2-D: lines (point, direction) in work[t, l, 0:4]


@njit(cache=True, error_model="numpy")
def _lp1_2(W, t, base, no, radius, opt, dopt, eps):  # pragma: no cover - compiled
    """The one-dimensional program on line ``no`` (RVO2's linearProgram1): (ok, x, y)."""
    px, py, dx, dy = W[t, base + no, 0], W[t, base + no, 1], W[t, base + no, 2], W[t, base + no, 3]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return False, px, py  # the speed disc leaves nothing of the line
    sq = math.sqrt(disc)
    tl = -dot - sq
    tr = -dot + sq
    for i in range(no):
        qx, qy, ex, ey = W[t, base + i, 0], W[t, base + i, 1], W[t, base + i, 2], W[t, base + i, 3]
        den = dx * ey - dy * ex
        num = ex * (py - qy) - ey * (px - qx)
        if abs(den) <= eps:  # (nearly) parallel
            if num < 0.0:
                return False, px, py
            continue
        s = num / den
        if den >= 0.0:
            tr = s if s < tr else tr  # std::min's order (its answer for NaN)
        else:
            tl = s if tl < s else tl  # std::max's
        if tl > tr:
            return False, px, py
    if dopt:
        if opt[0] * dx + opt[1] * dy > 0.0:
            return True, px + tr * dx, py + tr * dy
        return True, px + tl * dx, py + tl * dy
    s = dx * (opt[0] - px) + dy * (opt[1] - py)
    if s < tl:
        return True, px + tl * dx, py + tl * dy
    if s > tr:
        return True, px + tr * dx, py + tr * dy
    return True, px + s * dx, py + s * dy


@njit(cache=True, error_model="numpy")
def _lp2_2(W, t, base, n, radius, opt, dopt, c):  # pragma: no cover - compiled
    """The program over lines base..base+n-1 and the speed disc (RVO2's linearProgram2):
    (index of the line it fails on, or n; x, y). ``c``: (half, one, eps)."""
    ox, oy = opt
    if dopt:
        rx, ry = ox * radius, oy * radius
    elif ox * ox + oy * oy > radius * radius:
        inv = c[1] / math.sqrt(ox * ox + oy * oy)
        rx, ry = ox * inv * radius, oy * inv * radius
    else:
        rx, ry = ox, oy
    for i in range(n):
        px, py, dx, dy = W[t, base + i, 0], W[t, base + i, 1], W[t, base + i, 2], W[t, base + i, 3]
        if dx * (py - ry) - dy * (px - rx) > 0.0:  # the answer breaks line i
            ok, nx, ny = _lp1_2(W, t, base, i, radius, opt, dopt, c[2])
            if not ok:
                return i, rx, ry
            rx, ry = nx, ny
    return n, rx, ry


@njit(cache=True, error_model="numpy")
def _lp3_2(W, t, n, nobst, begin, radius, res, c):  # pragma: no cover - compiled
    """The fallback (RVO2's linearProgram3): the velocity that least violates the agents' lines
    from ``begin`` on, the obstacles' ``nobst`` lines kept hard. Projected lines go to work[t, n:]."""
    rx, ry = res
    L = W.shape[1] // 2
    distance = 0.0
    for i in range(begin, n):
        px, py, dx, dy = W[t, i, 0], W[t, i, 1], W[t, i, 2], W[t, i, 3]
        if dx * (py - ry) - dy * (px - rx) > distance:
            for k in range(nobst):
                for q in range(4):
                    W[t, L + k, q] = W[t, k, q]
            m = nobst
            for j in range(nobst, i):
                qx, qy, ex, ey = W[t, j, 0], W[t, j, 1], W[t, j, 2], W[t, j, 3]
                det = dx * ey - dy * ex
                if abs(det) <= c[2]:  # parallel
                    if dx * ex + dy * ey > 0.0:
                        continue  # same direction: line j adds nothing
                    lx, ly = c[0] * (px + qx), c[0] * (py + qy)
                else:
                    s = (ex * (py - qy) - ey * (px - qx)) / det
                    lx, ly = px + s * dx, py + s * dy
                gx, gy = ex - dx, ey - dy
                inv = c[1] / math.sqrt(gx * gx + gy * gy)
                W[t, L + m, 0] = lx
                W[t, L + m, 1] = ly
                W[t, L + m, 2] = gx * inv
                W[t, L + m, 3] = gy * inv
                m += 1
            fail, nx, ny = _lp2_2(W, t, L, m, radius, (-dy, dx), True, c)
            if fail >= m:  # else rounding failed it: the answer already lies in its region, kept
                rx, ry = nx, ny
            distance = dx * (py - ry) - dy * (px - rx)
    return rx, ry


@njit(cache=True, error_model="numpy")
def _line_2(rp, rv, cr, inv_h, inv_dt, one):  # pragma: no cover - compiled
    """The ORCA line of relative position ``rp`` (other - own) and velocity ``rv`` (own - other):
    (direction x, y, u x, y); the line's point is v_i + u/2 (an agent), v_i + u (an obstacle)."""
    rpx, rpy = rp
    rvx, rvy = rv
    dist_sq = rpx * rpx + rpy * rpy
    crs = cr * cr
    if dist_sq > crs:
        wx, wy = rvx - inv_h * rpx, rvy - inv_h * rpy
        wls = wx * wx + wy * wy
        dot = wx * rpx + wy * rpy
        if dot < 0.0 and dot * dot > crs * wls:  # nearest the cut-off disc
            wl = math.sqrt(wls)
            inv = one / wl
            ux, uy = wx * inv, wy * inv
            s = cr * inv_h - wl
            return uy, -ux, s * ux, s * uy
        leg = math.sqrt(dist_sq - crs)
        inv = one / dist_sq
        if rpx * wy - rpy * wx > 0.0:  # nearest the left leg
            dx, dy = (rpx * leg - rpy * cr) * inv, (rpx * cr + rpy * leg) * inv
        else:  # the right leg
            dx, dy = -(rpx * leg + rpy * cr) * inv, -(-rpx * cr + rpy * leg) * inv
        d = rvx * dx + rvy * dy
        return dx, dy, d * dx - rvx, d * dy - rvy
    # overlapping: the cut-off disc of one time step
    wx, wy = rvx - inv_dt * rpx, rvy - inv_dt * rpy
    wl = math.sqrt(wx * wx + wy * wy)
    inv = one / wl
    ux, uy = wx * inv, wy * inv
    s = cr * inv_dt - wl
    return uy, -ux, s * ux, s * uy


@njit(cache=True, error_model="numpy")
def _agent_2(state, index, obst, prm, work, t, b, i):  # pragma: no cover - compiled
    """Agent i of swarm b: its lines (obstacles first) into work[t], then the programs; (vx, vy)."""
    half, one, eps = prm[HALF], prm[ONE], prm[EPS]
    c = (half, one, eps)
    inv_h, inv_ho, inv_dt = one / prm[TH], one / prm[THO], one / prm[DT]
    vmax = prm[VMAX]
    nd_sq = prm[ND] * prm[ND]
    px, py = state[b, i, 0], state[b, i, 1]
    vx, vy = state[b, i, 3], state[b, i, 4]
    ri, ro = state[b, i, 9], state[b, i, 10]
    n = 0
    reach = prm[THO] * vmax + ro
    for o in range(obst.shape[0]):
        rpx, rpy = obst[o, 0] - px, obst[o, 1] - py
        if rpx * rpx + rpy * rpy < reach * reach:
            dx, dy, ux, uy = _line_2((rpx, rpy), (vx, vy), ro, inv_ho, inv_dt, one)
            work[t, n, 0] = vx + ux
            work[t, n, 1] = vy + uy
            work[t, n, 2] = dx
            work[t, n, 3] = dy
            n += 1
    nobst = n
    for k in range(index.shape[2]):
        j = index[b, i, k]
        if j < 0:
            continue
        ex, ey = px - state[b, j, 0], py - state[b, j, 1]
        if ex * ex + ey * ey >= nd_sq:  # beyond neighbour_distance (RVO2 takes distSq < range^2)
            continue
        rp = (state[b, j, 0] - px, state[b, j, 1] - py)
        rv = (vx - state[b, j, 3], vy - state[b, j, 4])
        dx, dy, ux, uy = _line_2(rp, rv, ri + state[b, j, 9], inv_h, inv_dt, one)
        work[t, n, 0] = vx + half * ux
        work[t, n, 1] = vy + half * uy
        work[t, n, 2] = dx
        work[t, n, 3] = dy
        n += 1
    fail, rx, ry = _lp2_2(work, t, 0, n, vmax, (state[b, i, 6], state[b, i, 7]), False, c)
    if fail < n:
        rx, ry = _lp3_2(work, t, n, nobst, fail, vmax, (rx, ry), c)
    return rx, ry, fail < n


@njit(cache=True, parallel=True, error_model="numpy")
def orca_2d(state, index, obst, prm, work, out):  # pragma: no cover - compiled
    """New velocities (z = 0) and fallback flags (B, N, 4) into ``out`` by the 2-D program (module doc)."""
    B, N = state.shape[0], state.shape[1]
    T = work.shape[0]
    total = B * N
    for t in prange(T):
        for m in range(t * total // T, (t + 1) * total // T):
            b = m // N
            i = m % N
            rx, ry, fell = _agent_2(state, index, obst, prm, work, t, b, i)
            out[b, i, 0] = rx
            out[b, i, 1] = ry
            out[b, i, 2] = 0.0
            out[b, i, 3] = 1.0 if fell else 0.0


# ---------------------------------------------------------------- 3-D: planes (point, normal) in work[t, l, 0:6]


@njit(cache=True, inline="always", error_model="numpy")
def _dot(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(cache=True, inline="always", error_model="numpy")
def _cross(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, error_model="numpy")
def _lp1_3(W, t, planes, line, radius, opt, dopt, eps):  # pragma: no cover - compiled
    """The program on ``line`` (point, direction) within planes ``planes`` = (base, no), rows
    base..base+no-1 (RVO2-3D's linearProgram1): (ok, x, y, z)."""
    base, no = planes
    p0, p1, p2, d0, d1, d2 = line
    dot = _dot(p0, p1, p2, d0, d1, d2)
    disc = dot * dot + radius * radius - _dot(p0, p1, p2, p0, p1, p2)
    if disc < 0.0:
        return False, p0, p1, p2  # the speed ball leaves nothing of the line
    sq = math.sqrt(disc)
    tl = -dot - sq
    tr = -dot + sq
    for i in range(no):
        k = base + i
        q0, q1, q2, n0, n1, n2 = W[t, k, 0], W[t, k, 1], W[t, k, 2], W[t, k, 3], W[t, k, 4], W[t, k, 5]
        num = _dot(q0 - p0, q1 - p1, q2 - p2, n0, n1, n2)
        den = _dot(d0, d1, d2, n0, n1, n2)
        if den * den <= eps:  # (nearly) parallel to plane i
            if num > 0.0:
                return False, p0, p1, p2
            continue
        s = num / den
        if den >= 0.0:
            tl = s if tl < s else tl  # std::max's order
        else:
            tr = s if s < tr else tr  # std::min's
        if tl > tr:
            return False, p0, p1, p2
    if dopt:
        if _dot(opt[0], opt[1], opt[2], d0, d1, d2) > 0.0:
            return True, p0 + tr * d0, p1 + tr * d1, p2 + tr * d2
        return True, p0 + tl * d0, p1 + tl * d1, p2 + tl * d2
    s = _dot(d0, d1, d2, opt[0] - p0, opt[1] - p1, opt[2] - p2)
    if s < tl:
        return True, p0 + tl * d0, p1 + tl * d1, p2 + tl * d2
    if s > tr:
        return True, p0 + tr * d0, p1 + tr * d1, p2 + tr * d2
    return True, p0 + s * d0, p1 + s * d1, p2 + s * d2


@njit(cache=True, error_model="numpy")
def _lp2_3(W, t, base, no, radius, opt, dopt, c):  # pragma: no cover - compiled
    """The program on plane ``no`` within the planes before it (RVO2-3D's linearProgram2):
    (ok, x, y, z)."""
    eps = c[2]
    k = base + no
    p0, p1, p2, n0, n1, n2 = W[t, k, 0], W[t, k, 1], W[t, k, 2], W[t, k, 3], W[t, k, 4], W[t, k, 5]
    o0, o1, o2 = opt
    plane_dist = _dot(p0, p1, p2, n0, n1, n2)
    pds = plane_dist * plane_dist
    rs = radius * radius
    if pds > rs:
        return False, o0, o1, o2  # the speed ball leaves nothing of the plane
    prs = rs - pds
    c0, c1, c2 = plane_dist * n0, plane_dist * n1, plane_dist * n2
    if dopt:
        on = _dot(o0, o1, o2, n0, n1, n2)
        q0, q1, q2 = o0 - on * n0, o1 - on * n1, o2 - on * n2
        qls = _dot(q0, q1, q2, q0, q1, q2)
        if qls <= eps:
            r0, r1, r2 = c0, c1, c2
        else:
            f = math.sqrt(prs / qls)
            r0, r1, r2 = c0 + f * q0, c1 + f * q1, c2 + f * q2
    else:
        on = _dot(p0 - o0, p1 - o1, p2 - o2, n0, n1, n2)
        r0, r1, r2 = o0 + on * n0, o1 + on * n1, o2 + on * n2
        if _dot(r0, r1, r2, r0, r1, r2) > rs:  # outside the plane's disc: onto its rim
            q0, q1, q2 = r0 - c0, r1 - c1, r2 - c2
            f = math.sqrt(prs / _dot(q0, q1, q2, q0, q1, q2))
            r0, r1, r2 = c0 + f * q0, c1 + f * q1, c2 + f * q2
    for i in range(no):
        m = base + i
        s0, s1, s2, m0, m1, m2 = W[t, m, 0], W[t, m, 1], W[t, m, 2], W[t, m, 3], W[t, m, 4], W[t, m, 5]
        if _dot(m0, m1, m2, s0 - r0, s1 - r1, s2 - r2) > 0.0:  # the answer breaks plane i
            x0, x1, x2 = _cross(m0, m1, m2, n0, n1, n2)
            xs = _dot(x0, x1, x2, x0, x1, x2)
            if xs <= eps:
                return False, r0, r1, r2  # parallel: plane i leaves nothing of plane no
            inv = c[1] / math.sqrt(xs)
            d0, d1, d2 = x0 * inv, x1 * inv, x2 * inv
            l0, l1, l2 = _cross(d0, d1, d2, n0, n1, n2)
            f = _dot(s0 - p0, s1 - p1, s2 - p2, m0, m1, m2) / _dot(l0, l1, l2, m0, m1, m2)
            line = (p0 + f * l0, p1 + f * l1, p2 + f * l2, d0, d1, d2)
            ok, r0, r1, r2 = _lp1_3(W, t, (base, i), line, radius, opt, dopt, eps)
            if not ok:
                return False, r0, r1, r2
    return True, r0, r1, r2


@njit(cache=True, error_model="numpy")
def _lp3_3(W, t, base, n, radius, opt, dopt, c):  # pragma: no cover - compiled
    """The program over planes base..base+n-1 and the speed ball (RVO2-3D's linearProgram3):
    (index of the plane it fails on, or n; x, y, z)."""
    o0, o1, o2 = opt
    if dopt:
        r0, r1, r2 = o0 * radius, o1 * radius, o2 * radius
    elif _dot(o0, o1, o2, o0, o1, o2) > radius * radius:
        inv = c[1] / math.sqrt(_dot(o0, o1, o2, o0, o1, o2))
        r0, r1, r2 = o0 * inv * radius, o1 * inv * radius, o2 * inv * radius
    else:
        r0, r1, r2 = o0, o1, o2
    for i in range(n):
        k = base + i
        if _dot(W[t, k, 3], W[t, k, 4], W[t, k, 5], W[t, k, 0] - r0, W[t, k, 1] - r1, W[t, k, 2] - r2) > 0.0:
            ok, x0, x1, x2 = _lp2_3(W, t, base, i, radius, opt, dopt, c)
            if not ok:
                return i, r0, r1, r2
            r0, r1, r2 = x0, x1, x2
    return n, r0, r1, r2


@njit(cache=True, error_model="numpy")
def _lp4_3(W, t, n, nobst, begin, radius, res, c):  # pragma: no cover - compiled
    """The fallback (RVO2-3D's linearProgram4): the velocity that least violates the agents'
    planes from ``begin`` on, the obstacles' ``nobst`` planes kept hard (RVO2-3D has none)."""
    r0, r1, r2 = res
    L = W.shape[1] // 2
    distance = 0.0
    for i in range(begin, n):
        p0, p1, p2, n0, n1, n2 = W[t, i, 0], W[t, i, 1], W[t, i, 2], W[t, i, 3], W[t, i, 4], W[t, i, 5]
        if _dot(n0, n1, n2, p0 - r0, p1 - r1, p2 - r2) > distance:
            for k in range(nobst):
                for q in range(6):
                    W[t, L + k, q] = W[t, k, q]
            m = nobst
            for j in range(nobst, i):
                s0, s1, s2, m0, m1, m2 = W[t, j, 0], W[t, j, 1], W[t, j, 2], W[t, j, 3], W[t, j, 4], W[t, j, 5]
                x0, x1, x2 = _cross(m0, m1, m2, n0, n1, n2)
                if _dot(x0, x1, x2, x0, x1, x2) <= c[2]:  # parallel
                    if _dot(n0, n1, n2, m0, m1, m2) > 0.0:
                        continue  # same direction: plane j adds nothing
                    q0, q1, q2 = c[0] * (p0 + s0), c[0] * (p1 + s1), c[0] * (p2 + s2)
                else:
                    l0, l1, l2 = _cross(x0, x1, x2, n0, n1, n2)
                    f = _dot(s0 - p0, s1 - p1, s2 - p2, m0, m1, m2) / _dot(l0, l1, l2, m0, m1, m2)
                    q0, q1, q2 = p0 + f * l0, p1 + f * l1, p2 + f * l2
                g0, g1, g2 = m0 - n0, m1 - n1, m2 - n2
                inv = c[1] / math.sqrt(_dot(g0, g1, g2, g0, g1, g2))
                W[t, L + m, 0] = q0
                W[t, L + m, 1] = q1
                W[t, L + m, 2] = q2
                W[t, L + m, 3] = g0 * inv
                W[t, L + m, 4] = g1 * inv
                W[t, L + m, 5] = g2 * inv
                m += 1
            fail, x0, x1, x2 = _lp3_3(W, t, L, m, radius, (n0, n1, n2), True, c)
            if fail >= m:  # else rounding failed it: the answer already lies in its region, kept
                r0, r1, r2 = x0, x1, x2
            distance = _dot(n0, n1, n2, p0 - r0, p1 - r1, p2 - r2)
    return r0, r1, r2


@njit(cache=True, error_model="numpy")
def _across_axis(a0, a1, a2, length, one):  # pragma: no cover - compiled
    """The plane where the relative velocity lies on the cone's axis (a head-on pair in line): RVO2-3D
    divides 0 by 0 there (NaN); every direction round the axis is as near, and this takes the one
    across ``a`` (the relative position) and the coordinate axis least along it, which the other
    agent of the pair (-a) takes reversed, so the two still share the avoidance. (normal, u)."""
    zero = one - one
    b0, b1, b2 = abs(a0), abs(a1), abs(a2)
    if b0 <= b1 and b0 <= b2:
        e0, e1, e2 = one, zero, zero
    elif b1 <= b2:
        e0, e1, e2 = zero, one, zero
    else:
        e0, e1, e2 = zero, zero, one
    n0, n1, n2 = _cross(a0, a1, a2, e0, e1, e2)
    inv = one / math.sqrt(_dot(n0, n1, n2, n0, n1, n2))
    n0, n1, n2 = n0 * inv, n1 * inv, n2 * inv
    return n0, n1, n2, length * n0, length * n1, length * n2


@njit(cache=True, error_model="numpy")
def _plane_3(rp, rv, cr, inv_h, inv_dt, one):  # pragma: no cover - compiled
    """The ORCA plane of relative position ``rp`` (other - own) and velocity ``rv`` (own - other):
    (normal, u); the plane's point is v_i + u/2 (an agent), v_i + u (an obstacle)."""
    a0, a1, a2 = rp
    v0, v1, v2 = rv
    dist_sq = _dot(a0, a1, a2, a0, a1, a2)
    crs = cr * cr
    if dist_sq > crs:
        w0, w1, w2 = v0 - inv_h * a0, v1 - inv_h * a1, v2 - inv_h * a2
        wls = _dot(w0, w1, w2, w0, w1, w2)
        dot = _dot(w0, w1, w2, a0, a1, a2)
        if dot < 0.0 and dot * dot > crs * wls:  # nearest the cut-off ball
            wl = math.sqrt(wls)
            inv = one / wl
            u0, u1, u2 = w0 * inv, w1 * inv, w2 * inv
            s = cr * inv_h - wl
            return u0, u1, u2, s * u0, s * u1, s * u2
        # nearest the cone
        b = _dot(a0, a1, a2, v0, v1, v2)
        x0, x1, x2 = _cross(a0, a1, a2, v0, v1, v2)
        cc = _dot(v0, v1, v2, v0, v1, v2) - _dot(x0, x1, x2, x0, x1, x2) / (dist_sq - crs)
        tt = (b + math.sqrt(b * b - dist_sq * cc)) / dist_sq
        w0, w1, w2 = v0 - tt * a0, v1 - tt * a1, v2 - tt * a2
        wl = math.sqrt(_dot(w0, w1, w2, w0, w1, w2))
        if not wl > 0.0:
            return _across_axis(a0, a1, a2, cr * tt, one)
        inv = one / wl
        u0, u1, u2 = w0 * inv, w1 * inv, w2 * inv
        s = cr * tt - wl
        return u0, u1, u2, s * u0, s * u1, s * u2
    # overlapping: the cut-off ball of one time step
    w0, w1, w2 = v0 - inv_dt * a0, v1 - inv_dt * a1, v2 - inv_dt * a2
    wl = math.sqrt(_dot(w0, w1, w2, w0, w1, w2))
    inv = one / wl
    u0, u1, u2 = w0 * inv, w1 * inv, w2 * inv
    s = cr * inv_dt - wl
    return u0, u1, u2, s * u0, s * u1, s * u2


@njit(cache=True, error_model="numpy")
def _put_plane(work, t, n, v, pl, share):  # pragma: no cover - compiled
    work[t, n, 0] = v[0] + share * pl[3]
    work[t, n, 1] = v[1] + share * pl[4]
    work[t, n, 2] = v[2] + share * pl[5]
    work[t, n, 3] = pl[0]
    work[t, n, 4] = pl[1]
    work[t, n, 5] = pl[2]


@njit(cache=True, error_model="numpy")
def _agent_3(state, index, obst, prm, work, t, b, i):  # pragma: no cover - compiled
    """Agent i of swarm b: its planes (obstacles first) into work[t], then the programs; (vx, vy, vz)."""
    half, one, eps = prm[HALF], prm[ONE], prm[EPS]
    c = (half, one, eps)
    inv_h, inv_ho, inv_dt = one / prm[TH], one / prm[THO], one / prm[DT]
    vmax = prm[VMAX]
    nd_sq = prm[ND] * prm[ND]
    p0, p1, p2 = state[b, i, 0], state[b, i, 1], state[b, i, 2]
    v = (state[b, i, 3], state[b, i, 4], state[b, i, 5])
    ri, ro = state[b, i, 9], state[b, i, 10]
    n = 0
    reach = prm[THO] * vmax + ro
    for o in range(obst.shape[0]):
        rp = (obst[o, 0] - p0, obst[o, 1] - p1, obst[o, 2] - p2)
        if _dot(rp[0], rp[1], rp[2], rp[0], rp[1], rp[2]) < reach * reach:
            _put_plane(work, t, n, v, _plane_3(rp, v, ro, inv_ho, inv_dt, one), one)
            n += 1
    nobst = n
    for k in range(index.shape[2]):
        j = index[b, i, k]
        if j < 0:
            continue
        e0, e1, e2 = p0 - state[b, j, 0], p1 - state[b, j, 1], p2 - state[b, j, 2]
        if _dot(e0, e1, e2, e0, e1, e2) >= nd_sq:  # beyond neighbour_distance
            continue
        rp = (state[b, j, 0] - p0, state[b, j, 1] - p1, state[b, j, 2] - p2)
        rv = (v[0] - state[b, j, 3], v[1] - state[b, j, 4], v[2] - state[b, j, 5])
        _put_plane(work, t, n, v, _plane_3(rp, rv, ri + state[b, j, 9], inv_h, inv_dt, one), half)
        n += 1
    pref = (state[b, i, 6], state[b, i, 7], state[b, i, 8])
    fail, r0, r1, r2 = _lp3_3(work, t, 0, n, vmax, pref, False, c)
    if fail < n:
        r0, r1, r2 = _lp4_3(work, t, n, nobst, fail, vmax, (r0, r1, r2), c)
    return r0, r1, r2, fail < n


@njit(cache=True, parallel=True, error_model="numpy")
def orca_3d(state, index, obst, prm, work, out):  # pragma: no cover - compiled
    """New velocities and fallback flags (B, N, 4) into ``out`` by the 3-D program (module doc)."""
    B, N = state.shape[0], state.shape[1]
    T = work.shape[0]
    total = B * N
    for t in prange(T):
        for m in range(t * total // T, (t + 1) * total // T):
            b = m // N
            i = m % N
            r0, r1, r2, fell = _agent_3(state, index, obst, prm, work, t, b, i)
            out[b, i, 0] = r0
            out[b, i, 1] = r1
            out[b, i, 2] = r2
            out[b, i, 3] = 1.0 if fell else 0.0

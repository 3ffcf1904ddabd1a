"""Exact solution of many tiny QPs: project a 3-vector onto half-spaces and a ball.

For each agent,

    minimise    |u - u_d|^2
    subject to  a_k . u <= b_k   (k = 1..K, the rows in use)
                |u| <= r         (r = inf: no ball)

a strictly convex problem in three unknowns. Its minimiser is the
projection of u_d onto the face of the feasible set on which it lies, and
every face is fixed by at most three active planes, or the sphere and at
most two planes. :func:`solve_batch` computes that projection for every
such subset (closed forms: a plane, a line, a point, a circle, two points)
and keeps the feasible candidate nearest to u_d. This is exact, not
iterative: the true minimiser is one of the candidates and every feasible
candidate is at least as far from u_d, so the nearest feasible candidate is
the minimiser. If no candidate is feasible the problem is infeasible.

Why not OSQP or Clarabel: a decentralized filter solves one problem per
agent per evaluation, up to millions per step; a call into a general solver
costs tens of microseconds each, while this compiled enumeration costs
about a microsecond for a problem whose nominal command is already
feasible (the common case) and stays exact. ``tests/test_safety.py`` checks
it against ``scipy.optimize`` on random problems.

Cost: with K planes, 1 + K + C(K,2) + C(K,3) plane candidates and as many
with the sphere; K is the number of sensed neighbours plus obstacles.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from swarmfield.runtime import kernel_array

__all__ = ["solve_batch", "solve_row", "FEASIBLE_TOL"]

#: A candidate is feasible if a.u - b <= FEASIBLE_TOL * (1 + |b| + |a| |u|) and |u| <= r (1 + FEASIBLE_TOL).
FEASIBLE_TOL = 1e-12


@njit(cache=True, inline="always")
def _feasible(A, bb, used, K, r, u0, u1, u2):  # pragma: no cover - compiled
    n2 = u0 * u0 + u1 * u1 + u2 * u2
    if n2 > r * r * (1.0 + FEASIBLE_TOL) ** 2:
        return False
    un = math.sqrt(n2)
    for k in range(K):
        if not used[k]:
            continue
        a0, a1, a2 = A[k, 0], A[k, 1], A[k, 2]
        lhs = a0 * u0 + a1 * u1 + a2 * u2
        an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if lhs - bb[k] > FEASIBLE_TOL * (1.0 + abs(bb[k]) + an * un):
            return False
    return True


@njit(cache=True)
def _minimiser(A, bb, used, K, r, d, out):  # pragma: no cover - compiled
    """One problem, ``d`` the point (d0, d1, d2); writes the solution to ``out`` and returns True,
    or returns False (infeasible)."""
    d0, d1, d2 = d
    if _feasible(A, bb, used, K, r, d0, d1, d2):
        out[0], out[1], out[2] = d0, d1, d2
        return True
    best = math.inf
    found = False
    ball = math.isfinite(r)

    # ---- the sphere alone
    if ball:
        dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dn > r:
            s = r / dn
            u0, u1, u2 = d0 * s, d1 * s, d2 * s
            if _feasible(A, bb, used, K, r, u0, u1, u2):
                f = (u0 - d0) ** 2 + (u1 - d1) ** 2 + (u2 - d2) ** 2
                if f < best:
                    best, found = f, True
                    out[0], out[1], out[2] = u0, u1, u2

    for i in range(K):
        if not used[i]:
            continue
        ai0, ai1, ai2 = A[i, 0], A[i, 1], A[i, 2]
        gii = ai0 * ai0 + ai1 * ai1 + ai2 * ai2
        if gii == 0.0:
            continue
        # ---- plane i: the projection onto it
        t = (ai0 * d0 + ai1 * d1 + ai2 * d2 - bb[i]) / gii
        p0, p1, p2 = d0 - t * ai0, d1 - t * ai1, d2 - t * ai2
        if _feasible(A, bb, used, K, r, p0, p1, p2):
            f = (p0 - d0) ** 2 + (p1 - d1) ** 2 + (p2 - d2) ** 2
            if f < best:
                best, found = f, True
                out[0], out[1], out[2] = p0, p1, p2
        # ---- plane i and the sphere: the circle's point nearest u_d
        if ball:
            s = bb[i] / gii
            c0, c1, c2 = s * ai0, s * ai1, s * ai2
            rr = r * r - (c0 * c0 + c1 * c1 + c2 * c2)
            e0, e1, e2 = p0 - c0, p1 - c1, p2 - c2
            en = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if rr >= 0.0 and en > 0.0:
                s = math.sqrt(rr) / en
                u0, u1, u2 = c0 + s * e0, c1 + s * e1, c2 + s * e2
                if _feasible(A, bb, used, K, r, u0, u1, u2):
                    f = (u0 - d0) ** 2 + (u1 - d1) ** 2 + (u2 - d2) ** 2
                    if f < best:
                        best, found = f, True
                        out[0], out[1], out[2] = u0, u1, u2
        for j in range(i + 1, K):
            if not used[j]:
                continue
            aj0, aj1, aj2 = A[j, 0], A[j, 1], A[j, 2]
            gjj = aj0 * aj0 + aj1 * aj1 + aj2 * aj2
            gij = ai0 * aj0 + ai1 * aj1 + ai2 * aj2
            det = gii * gjj - gij * gij
            if gjj == 0.0 or det <= 1e-14 * gii * gjj:
                continue  # parallel planes: a face with one of them is enough
            # ---- planes i, j: projection onto their line, u = u_d - l_i a_i - l_j a_j
            ri = ai0 * d0 + ai1 * d1 + ai2 * d2 - bb[i]
            rj = aj0 * d0 + aj1 * d1 + aj2 * d2 - bb[j]
            li = (gjj * ri - gij * rj) / det
            lj = (gii * rj - gij * ri) / det
            q0 = d0 - li * ai0 - lj * aj0
            q1 = d1 - li * ai1 - lj * aj1
            q2 = d2 - li * ai2 - lj * aj2
            if _feasible(A, bb, used, K, r, q0, q1, q2):
                f = (q0 - d0) ** 2 + (q1 - d1) ** 2 + (q2 - d2) ** 2
                if f < best:
                    best, found = f, True
                    out[0], out[1], out[2] = q0, q1, q2
            # line direction and its point nearest the origin (for the sphere)
            n0 = ai1 * aj2 - ai2 * aj1
            n1 = ai2 * aj0 - ai0 * aj2
            n2 = ai0 * aj1 - ai1 * aj0
            nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            if ball and nn > 0.0:
                mi = (gjj * bb[i] - gij * bb[j]) / det
                mj = (gii * bb[j] - gij * bb[i]) / det
                c0 = mi * ai0 + mj * aj0
                c1 = mi * ai1 + mj * aj1
                c2 = mi * ai2 + mj * aj2
                rr = r * r - (c0 * c0 + c1 * c1 + c2 * c2)
                if rr >= 0.0:
                    h = math.sqrt(rr) / nn
                    for sign in (1.0, -1.0):
                        u0, u1, u2 = c0 + sign * h * n0, c1 + sign * h * n1, c2 + sign * h * n2
                        if _feasible(A, bb, used, K, r, u0, u1, u2):
                            f = (u0 - d0) ** 2 + (u1 - d1) ** 2 + (u2 - d2) ** 2
                            if f < best:
                                best, found = f, True
                                out[0], out[1], out[2] = u0, u1, u2
            for m in range(j + 1, K):
                if not used[m]:
                    continue
                # ---- planes i, j, m: their common point (Cramer's rule)
                am0, am1, am2 = A[m, 0], A[m, 1], A[m, 2]
                det3 = n0 * am0 + n1 * am1 + n2 * am2  # (a_i x a_j) . a_m
                amn = math.sqrt(am0 * am0 + am1 * am1 + am2 * am2)
                if amn == 0.0 or abs(det3) <= 1e-10 * nn * amn:
                    continue
                # u = (b_i (a_j x a_m) + b_j (a_m x a_i) + b_m (a_i x a_j)) / det3
                jm0 = aj1 * am2 - aj2 * am1
                jm1 = aj2 * am0 - aj0 * am2
                jm2 = aj0 * am1 - aj1 * am0
                mi0 = am1 * ai2 - am2 * ai1
                mi1 = am2 * ai0 - am0 * ai2
                mi2 = am0 * ai1 - am1 * ai0
                u0 = (bb[i] * jm0 + bb[j] * mi0 + bb[m] * n0) / det3
                u1 = (bb[i] * jm1 + bb[j] * mi1 + bb[m] * n1) / det3
                u2 = (bb[i] * jm2 + bb[j] * mi2 + bb[m] * n2) / det3
                if _feasible(A, bb, used, K, r, u0, u1, u2):
                    f = (u0 - d0) ** 2 + (u1 - d1) ** 2 + (u2 - d2) ** 2
                    if f < best:
                        best, found = f, True
                        out[0], out[1], out[2] = u0, u1, u2
    return found


@njit(cache=True, inline="always")
def solve_row(A, bb, used, urgency, r, d, out, sol):  # pragma: no cover - compiled
    """One agent's problem (rows (K, 3), (K,)), ``d`` the point (d0, d1, d2): the solution into
    ``out`` (3,); returns (status, dropped) as :func:`solve_batch` defines them. ``sol`` is (3,) scratch."""
    d0, d1, d2 = d
    K = bb.shape[0]
    # Status 0 when the nominal command, saturated (Eq. 2.40), meets every
    # constraint: it is then the minimiser, and the filter leaves it alone.
    dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    s = r / dn if dn > r else 1.0
    if _feasible(A, bb, used, K, r, d0 * s, d1 * s, d2 * s):
        out[0], out[1], out[2] = d0, d1, d2
        return 0, 0
    if _minimiser(A, bb, used, K, r, d, sol):
        out[0], out[1], out[2] = sol[0], sol[1], sol[2]
        return 1, 0
    # Fallback: drop the least urgent row (largest urgency) until the rest
    # and the ball can be met; with every row dropped the ball alone can.
    keep = used.copy()
    dropped = 0
    while True:
        worst = -1
        for k in range(K):
            if keep[k] and (worst < 0 or urgency[k] > urgency[worst]):
                worst = k
        if worst < 0:
            s = r / dn if dn > r else 1.0
            out[0], out[1], out[2] = d0 * s, d1 * s, d2 * s
            return 2, dropped
        keep[worst] = False
        dropped += 1
        if _minimiser(A, bb, keep, K, r, d, sol):
            out[0], out[1], out[2] = sol[0], sol[1], sol[2]
            return 2, dropped


@njit(cache=True, parallel=True)
def _solve_all(problems, out, status, dropped):  # pragma: no cover - compiled
    """``problems`` (A, bb, used, urgency, r, ud): :func:`solve_batch` into out, status, dropped.

    The written arrays come one by one: in the parallel loop, writes to arrays unpacked from a
    tuple were lost (numba 0.68, measured)."""
    A, bb, used, urgency, r, ud = problems
    L, K = bb.shape
    for n in prange(L):
        sol = np.empty(3)
        st, dr = solve_row(A[n], bb[n], used[n], urgency[n], r[n], (ud[n, 0], ud[n, 1], ud[n, 2]), out[n], sol)
        status[n] = st
        dropped[n] = dr


def solve_batch(
    A: np.ndarray,
    b: np.ndarray,
    used: np.ndarray,
    bound: np.ndarray,
    u_desired: np.ndarray,
    urgency: np.ndarray | None = None,
):
    """Solve L independent problems (see the module docstring).

    Parameters
    ----------
    A : (L, K, 3) constraint normals; b : (L, K) offsets (units of a.u).
    used : (L, K) bool, the rows in force for each problem.
    bound : (L,) ball radius r (inf: none).
    u_desired : (L, 3) the point to project.
    urgency : (L, K), optional; when a problem is infeasible its rows are
        dropped one at a time, largest urgency value first (the least
        urgent), until the rest can be met. Default: drop in row order from the last.

    Returns
    -------
    u : (L, 3) the solution.
    status : (L,) int8: 0 u_d scaled into the ball (Eq. 2.40) is feasible,
        and u_d is returned unchanged (the caller's saturation does the rest);
        1 solved (the minimiser); 2 infeasible: the minimiser once
        ``dropped`` rows were left out.
    dropped : (L,) int, rows left out (0 unless status is 2).
    """
    L = len(u_desired)
    out = np.empty((L, 3))
    status = np.empty(L, dtype=np.int8)
    dropped = np.zeros(L, dtype=np.int64)
    if urgency is None:
        urgency = np.broadcast_to(np.arange(np.shape(b)[1], dtype=np.float64), np.shape(b))
    if L:
        threads = numba.get_num_threads()
        if L < 256:  # a parallel region over a few problems costs more than it saves
            numba.set_num_threads(1)
        try:
            problems = (
                kernel_array(A, np.float64),
                kernel_array(b, np.float64),
                kernel_array(used, np.bool_),
                kernel_array(urgency, np.float64),
                kernel_array(bound, np.float64),
                kernel_array(u_desired, np.float64),
            )
            _solve_all(problems, out, status, dropped)
        finally:
            numba.set_num_threads(threads)
    return out, status, dropped

"""The ``backup`` form of the safety filter: a barrier on braking trajectories.

The pairwise barriers of :mod:`swarmfield.safety.filter` (``braking``,
``exponential``) ask each agent of a pair to take a share of one constraint.
In a jam an agent squeezed between neighbours closing from opposite sides
cannot take both shares, the problem is infeasible and the pair fails; we
measured that on the crossing lattices (``docs/comparison.md``). This form
keeps a set that is invariant by construction, in the spirit of the
backup-set barriers of Gurriet et al. (ICCPS 2018): the backup controller is
*brake*, and the safe set is the set of states from which every agent
braking at once keeps every pair apart for all time. How the pair condition
is split between the two agents (below) is our construction, proved here,
not taken from a paper.

Braking
    The backup command of agent i, held over one control period T (the
    sample period, else dt), is  u_b = -a_i v/|v|  while |v| >= a_i T and
    u_b = -v/T  in the last period, with a_i = u_max/m_i. From state
    (x, v) it traces the straight braking trajectory B_i(tau), tau >= 0,
    which stops after at most |v|/a_i + T.

Barrier
    For a pair, m_ij = min over tau >= 0 of |B_i(tau) - B_j(tau)|, and
    h_ij = m_ij - c_ij. For a static obstacle o, m_io = min |B_i(tau) - x_o|
    and h_io = m_io - b_i. If every h >= 0 and every agent brakes, no pair
    ever comes closer than its security distance.

Keeping h >= 0 without knowing what the neighbour does
    Let q(tau) = B_i(tau) - B_j(tau), and let delta_i(tau) be how far agent
    i ends up from B_i(tau) if it holds u for one period and then brakes
    (delta_i = 0 for u = u_b). Whatever the two agents do,

        |q + delta_i - delta_j|^2 >= |q|^2 + 2 q.delta_i - 2 q.delta_j,

    so the pair stays apart, during the period and on the new braking
    trajectories, if each agent alone keeps

        q(tau).delta_i(tau) >= -(|q(tau)|^2 - c^2) / 4    for all tau >= 0

    (for an obstacle, which does nothing, the agent takes it all: / 2). This
    needs no agreement between agents, holds whatever the neighbour does
    within its own condition (which is what fails in the pairwise forms),
    and allows any move that opens a gap, so that agents at rest on the
    boundary can still leave it. u = u_b always meets it while every
    h >= 0: the problem is never infeasible inside the safe set.

The command
    u = u_b + lam (u_nom - u_b), with u_nom scaled into the bound, and lam
    in [0, 1] as large as found: lam = 1 if the nominal command passes; else
    a value certain from a norm bound (|delta_i| <= kappa |u - u_b|, kappa =
    T|v|/a + 2T^2: the braking displacement is (|v|/a + T/2)-Lipschitz in the
    initial velocity), raised by bisection on the exact condition. A blend
    with the backup, as in backup-set filters, rather than the least-squares
    projection of the pairwise forms. If some h < 0 already (a start that is
    unsafe, a neighbour that was not sensed), the agent is counted
    *infeasible* and brakes.

Computing it safely
    The condition is checked on n + 1 samples of tau, on a grid with tau = T on it, with q and
    delta_i linearly interpolated between them and the interpolation errors subtracted: at the
    fraction t of a segment of length d at most (M d^2 / 8) 4 t (1 - t), M the curve's largest
    acceleration (min(a, |v|/T) for a braking trajectory: 0 at rest), so the bound vanishes at
    the samples and stays a quadratic in t on each segment. Over the held period [0, T] the
    motion is known in closed form and a move that opens the gap is certified there directly
    (:func:`~swarmfield.safety.braking.held_period_keeps`): without it, agents at rest on the
    boundary could not leave it, the error terms exceeding a slack of zero. n is chosen for
    errors under ``tolerance``; the filter also keeps ``tolerance`` beyond c so that pairs at
    rest on the boundary stay clear of rounding. Pairs whose cheap lower bound on m already
    leaves room for the nominal command (neighbours far away, or flying parallel) are not
    sampled at all.

Sensing errors
    With ``reach`` (R per neighbour, :mod:`swarmfield.safety.robust`) each pair is checked
    against the worst true offset within R of the sensed one
    (:func:`~swarmfield.safety.braking.keeps_robust`); R = 0 is the plain check.

Assumptions, stated: every agent runs the filter with the same T; the
command is held over each period (``controller.sample_period``; without one
the loop evaluates inside the Runge-Kutta step and the argument holds to
O(dt^2)); every agent senses every neighbour within its pair's reach (it
guards its k nearest and all of those, :mod:`swarmfield.safety.coverage`; where its sensing
cannot give them all it brakes); the bounds are finite. ``docs/laws.md`` states the guarantee.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.runtime import kernel_args, kernel_array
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
from swarmfield.safety.coverage import guard_mask
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = [
    "backup_filter", "filter_agent", "deviation_room", "per_agent_rows", "least_violating", "TOLERANCE", "ITERATIONS",
    "FALLBACKS",
]  # fmt: skip

#: The default tolerance (m) and bisection iterations of the backup form's search.
TOLERANCE, ITERATIONS = 2e-3, 8

#: What an agent that finds a pair already lost does, by name, as the kernels take it:
#: ``stop`` brakes, ``drop`` leaves the lost pairs to the nominal law, ``least`` takes the blend
#: of braking and the nominal command, or of braking and a way out, that leaves its worst pair farthest apart.
STOP, DROP, LEAST = 0, 1, 2
FALLBACKS = {"stop": STOP, "drop": DROP, "least": LEAST}

#: The blends u_b + lam (u_nom - u_b) that ``least`` weighs, braking first, and what another must
#: gain on braking, m (a micrometre: more than rounding, less than one period's deviation).
LEAST_BLENDS = (0.0, 0.25, 0.5, 0.75, 1.0)
LEAST_GAIN = 1e-6
#: ... and the blends of braking and the bound pointed away from the lost neighbours.
ESCAPE_BLENDS = (0.5, 1.0)


@njit(cache=True)
def deviation(own, u, search, X, D):  # pragma: no cover - compiled
    """The agent's path with ``u`` held one period, then braking, into X (n + 1, 3), and its
    departure from the braking trajectory into D; returns the departure's interpolation error.

    own = (x_zero, v, a, B_i); search = (T, taus, bend_i, h): the period, samples, the braking
    trajectory's largest deceleration and the largest spacing.
    """
    x_zero, vi, ai, Bi = own
    T, taus, bend_i, h = search
    held(x_zero, vi, u, ai, T, taus, X)
    for m in range(X.shape[0]):
        for d in range(3):
            D[m, d] = X[m, d] - Bi[m, d]
    # delta's curvature: X's (u held, then braking from v + u T) and B_i's
    s1 = math.sqrt((vi[0] + u[0] * T) ** 2 + (vi[1] + u[1] * T) ** 2 + (vi[2] + u[2] * T) ** 2)
    return (max(math.sqrt(dot(u, u)), min(ai, s1 / T)) + bend_i) * h * h / 8.0


@njit(cache=True)
def keeps_pair(q, sampled, D, du, ed, held_period):  # pragma: no cover - compiled
    """Whether the departure D (of the command u = u_b + du) keeps sampled pair q's condition.

    sampled = (Q, c, share, eq, m_lb, R, q0, w, beta): the pairs' sampled offsets, distances,
    shares, interpolation errors, closest approaches, reach and held-period terms; held_period =
    (T, k1): the period and its samples, skipped where the closed form certifies the period.
    """
    Qs, c_of, sh, eqs, m_lbs, R, q0s, ws, betas = sampled
    T, k1 = held_period
    skip = 0
    if k1 > 0 and held_period_keeps(q0s[q], ws[q], betas[q], du, T, (sh[q], c_of[q], m_lbs[q], R[q])):
        skip = k1
    if R[q] > 0.0:
        return keeps_robust(Qs[q], D, c_of[q], sh[q], eqs[q], ed, R[q], skip)
    return keeps(Qs[q], D, c_of[q] * c_of[q], sh[q], eqs[q], ed, skip)


@njit(cache=True)
def least_violating(own_plan, pairs, search, out):  # pragma: no cover - compiled
    """The command, into ``out`` (3,), of an agent that found a pair lost: of the candidates that
    keep the barrier condition on every pair not lost, the one whose path (held one period, then
    braking) leaves the worst lost pair farthest from its distance from the period's end on, the
    neighbours braking. Braking (which keeps them all) unless another gains more than
    :data:`LEAST_GAIN` on it.

    The candidates: the blends :data:`LEAST_BLENDS` of braking and the nominal command, and the
    blends :data:`ESCAPE_BLENDS` of braking and the bound pointed away from the lost neighbours
    (the sum of their directions), which is what parts agents whose nominal commands agree (a
    swarm aligning to one velocity moves as one).

    own_plan = (x_zero, v, a, u_b, u_nom, sc, B_i, kappa): the agent's state, backup and nominal
    command (scaled by sc into the bound), braking trajectory and the Lipschitz constant of its
    deviation; pairs = (Q, needs, room, c, share, eq, m_lb, R, q0, w, beta, K, vert): the sampled
    pairs' offsets B_i - B_j, which were sampled, every pair's room for deviation (the pairs not
    sampled keep their cheap bound only within it), their distances, shares, interpolation errors,
    closest approaches, reach and held-period terms, the neighbour count and which obstacles are
    vertical axes; search = (T, tol, taus, k1, bend_i, h).

    Nothing is certain for a lost pair; braking can drive a symmetric swarm into one point and
    keeps agents at rest inside each other for good. The pairs the filter still guards stay
    guarded: each candidate is checked on them as the blend search checks its blends.
    """
    x_zero, vi, ai, ub, un, sc, Bi, kappa = own_plan
    Qs, needs, room, c_of, sh, eqs, m_lbs, R, q0s, ws, betas, K, vert = pairs
    T, tol, taus, k1, bend_i, h = search
    n = len(taus) - 1
    # the closest approach from the held period's end on: what the command can change (a pair at
    # its closest now, at rest or parting, would rank every candidate alike)
    first = n
    for m in range(n + 1):
        if taus[m] >= T * (1.0 - 1e-12):
            first = m
            break
    away = np.zeros(3)
    for q in range(Qs.shape[0]):
        if needs[q] and m_lbs[q] + R[q] - c_of[q] < -2.0 * tol:
            r = math.sqrt(dot(q0s[q], q0s[q]))
            if r > 0.0:
                for d in range(3):
                    away[d] += q0s[q, d] / r
    ra = math.sqrt(dot(away, away))
    n_blend = len(LEAST_BLENDS)
    X = np.empty((n + 1, 3))
    D = np.empty((n + 1, 3))
    u = np.empty(3)
    du = np.empty(3)
    a0 = np.empty(3)
    a1 = np.empty(3)
    best = -np.inf
    for d in range(3):
        out[d] = ub[d]
    for k in range(n_blend + len(ESCAPE_BLENDS)):
        if k < n_blend:
            lam = LEAST_BLENDS[k]
            for d in range(3):
                u[d] = ub[d] + lam * (un[d] * sc - ub[d])
        else:
            if ra < 1e-9:
                break  # surrounded evenly (or nothing lost has a direction): no way out to weigh
            lam = ESCAPE_BLENDS[k - n_blend]
            for d in range(3):
                u[d] = ub[d] + lam * (ai * away[d] / ra - ub[d])
        for d in range(3):
            du[d] = u[d] - ub[d]
        dev = kappa * math.sqrt(dot(du, du))
        valid = True
        for q in range(Qs.shape[0]):
            if not needs[q] and dev > room[q]:
                valid = False  # a pair not sampled: its cheap bound holds only within its room
                break
        if not valid:
            continue
        ed = deviation((x_zero, vi, ai, Bi), u, (T, taus, bend_i, h), X, D)
        score = np.inf
        for q in range(Qs.shape[0]):
            if not needs[q]:
                continue
            if m_lbs[q] + R[q] - c_of[q] >= -2.0 * tol:  # not lost: the candidate must keep it
                if dev == 0.0:
                    continue  # braking keeps every pair not lost
                if not keeps_pair(q, (Qs, c_of, sh, eqs, m_lbs, R, q0s, ws, betas), D, du, ed, (T, k1)):
                    valid = False
                    break
                continue
            flat = q >= K and vert[q - K]
            m_q = np.inf
            for m in range(first, max(n, first + 1)):
                for d in range(3):
                    a0[d] = Qs[q, m, d] + D[m, d]
                    a1[d] = Qs[q, min(m + 1, n), d] + D[min(m + 1, n), d]
                if flat:
                    a0[2] = a1[2] = 0.0
                m_q = min(m_q, seg_dist(a0, a1))
            score = min(score, m_q - R[q] - c_of[q])
        if valid and score > best + (LEAST_GAIN if dev > 0.0 else 0.0):
            best = score
            for d in range(3):
                out[d] = u[d]


def per_agent_rows(B: int, N: int):
    """``flat(arr, tail)``: ``arr`` broadcast to (B, N) + tail and laid out as (B N) + tail float64
    rows, one per agent, as the filter kernels take their arguments."""

    def flat(arr, tail):
        return kernel_array(arr, np.float64, (B, N) + tail).reshape((B * N,) + tail)

    return flat


@njit(cache=True, inline="always")
def deviation_room(m, c, share):  # pragma: no cover - compiled
    """The largest deviation D with -m D + share (m^2 - c^2) >= 0 (0 if m <= c)."""
    return share * (m * m - c * c) / m if m > c else 0.0


@njit(cache=True)
def filter_agent(i, result, own, pairs, obstacles, search):  # pragma: no cover - compiled
    """Filter agent i's command into out[i], status[i].

    result = (out, status); own = (u_nom, x_zero, v, a): the rows of every agent's nominal command,
    a zero vector, velocity and bound; pairs = (p, vj, aj, cpair, present, reach): per agent and
    sensed neighbour q the offset, the neighbour's velocity and bound, the pair's distance, whether
    it is guarded and reach[i, q], how far the neighbour's true braking trajectory can be from the
    sensed one (0: exact; :mod:`swarmfield.safety.robust`); obstacles = (p_o, b, vert): offsets,
    clearances, which are vertical axes; search = (T, tol, iters, fallback): the fallback's code
    (:data:`FALLBACKS`).
    """
    out, status = result
    u_nom, x_zero, v, a = own
    p, vj, aj, cpair, present, reach = pairs
    p_o, b, vert = obstacles
    T, tol, iters, fallback = search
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
    own_plan = (x_zero, vi, ai, ub, un, sc, Bi, kappa)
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
        if fallback == DROP and m_lb + R[q] - c_of[q] < -2.0 * tol:
            needs[q] = False  # lost to braking already: left to the nominal law
    lost = worst < -2.0 * tol
    if lost and fallback != DROP:
        # already inside the set it should keep out of: brake, or the least violation
        if fallback == LEAST:
            lost_pairs = (Qs, needs, room, c_of, sh, eqs, m_lbs, R, q0s, ws, betas, K, vert)
            least_violating(own_plan, lost_pairs, (T, tol, taus, k1, bend_i, h), out[i])
        else:
            out[i] = ub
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
        ed = deviation((x_zero, vi, ai, Bi), u, (T, taus, bend_i, h), X, D)
        ok = True
        sampled = (Qs, c_of, sh, eqs, m_lbs, R, q0s, ws, betas)
        for q in range(J):
            if needs[q] and not keeps_pair(q, sampled, D, du, ed, (T, k1)):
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


@njit(cache=True, parallel=True)
def _filter_gathered_par(L, args):  # pragma: no cover - compiled
    out = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    # the arrays unpacked before the parallel loop and the tuples made in it: numba's parallel
    # region cannot take a tuple of arrays from outside it
    (u_nom, x_zero, v, a), (p, vj, aj, cpair, present, reach), (p_o, b, vert), search = args
    for i in prange(L):
        own, pairs = (u_nom, x_zero, v, a), (p, vj, aj, cpair, present, reach)
        filter_agent(np.int64(i), (out, status), own, pairs, (p_o, b, vert), search)
    return out, status


@njit(cache=True)
def _filter_gathered_ser(L, args):  # pragma: no cover - compiled
    out = np.empty((L, 3))
    status = np.zeros(L, dtype=np.int8)
    for i in range(L):
        filter_agent(i, (out, status), *args)
    return out, status


#: Below this many agents the filter runs on one thread (a parallel region costs more than it saves).
PARALLEL_FROM = 256


def backup_filter(
    desired: np.ndarray,
    nb: Neighbourhood,
    period: float,
    margin: float = 0.0,
    tolerance: float = TOLERANCE,
    iterations: int = ITERATIONS,
    fallback: str = "least",
    reach: np.ndarray | None = None,
    guard_first: int | None = None,
    errors: tuple[np.ndarray, np.ndarray] | None = None,
):
    """Filter ``desired`` (B, N, 3), m/s^2, with the braking-trajectory barrier.

    Parameters
    ----------
    period : T, s, the period the command is held over.
    margin : added to every security distance and clearance, m.
    tolerance : how far below the true closest approach the computed one may be, m.
    iterations : bisection steps on the blend between braking and the nominal command.
    fallback : what an agent that finds a pair already lost (h < 0) does: ``"drop"`` leaves
        those pairs to the nominal law and keeps guarding the others; ``"stop"`` brakes;
        ``"least"`` takes the blend that leaves its worst pair farthest apart (:func:`least_violating`).
    reach : (B, N, K), m, or None (0): how far each neighbour's true braking trajectory can be
        from the sensed one (:func:`swarmfield.safety.robust.reach_radius`).
    guard_first : None: every sensed neighbour is guarded; else the ``guard_first`` nearest and
        every neighbour within its pair's reach (:mod:`swarmfield.safety.coverage`), the others left.
    errors : (r_p, r_v) (B, N, K), how far a sensed position and speed can be from the truth
        (:func:`swarmfield.safety.robust.error_radii`), widening the reach test; None: exact.

    Returns
    -------
    acceleration : (B, N, 3); status : (B, N) int8, 0 unchanged, 1 changed, 2 infeasible (braking).
    """
    B, N = desired.shape[:2]
    K = nb.present.shape[2]
    M = nb.p_o.shape[2]
    L = B * N
    # A sphere is its centre with the clearance plus its radius (exact); a cylinder its vertical
    # axis with the same (exact when unbounded, conservative when not).
    if nb.obstacle_radius is not None:
        p_o, vert = nb.p_oc, np.ascontiguousarray(nb.obstacle_vertical, dtype=np.bool_)
        clearance = (nb.b + margin)[..., None] + nb.obstacle_radius
    else:
        p_o, vert = nb.p_o, np.zeros(M, dtype=np.bool_)
        clearance = np.broadcast_to((nb.b + margin)[..., None], (B, N, M))

    flat = per_agent_rows(B, N)

    kernel = _filter_gathered_par if L >= PARALLEL_FROM else _filter_gathered_ser
    v_own, a_own, p, v_j, a_j = (
        flat(nb.v, (3,)),
        flat(nb.max_acceleration, ()),
        flat(nb.p, (K, 3)),
        flat(nb.v_j, (K, 3)),
        flat(nb.max_acceleration_j, (K,)),
    )
    c_pair = flat(nb.c_pair + margin, (K,))
    present = np.ascontiguousarray(np.broadcast_to(nb.present, (B, N, K)).reshape(L, K))
    if guard_first is not None:
        r_p, r_v = (None, None) if errors is None else (flat(errors[0], (K,)), flat(errors[1], (K,)))
        present = guard_mask(
            p, v_own, v_j, a_own, a_j, c_pair + float(tolerance), present, guard_first, period, r_p, r_v
        )
    own = kernel_args((flat(desired, (3,)), np.zeros(3), v_own, a_own))
    pairs = kernel_args((p, v_j, a_j, c_pair, present, flat(np.zeros((B, N, K)) if reach is None else reach, (K,))))
    obstacles = kernel_args((flat(p_o, (M, 3)), flat(clearance, (M,)), vert))
    search = (float(period), float(tolerance), int(iterations), np.int64(FALLBACKS[fallback]))
    u, status = kernel(L, (own, pairs, obstacles, search))
    return u.reshape(B, N, 3), status.reshape(B, N)

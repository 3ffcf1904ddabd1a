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

from swarmfield.errors import ScenarioError
from swarmfield.runtime import kernel_args, kernel_array
from swarmfield.safety.backup_agent import deviation_room, filter_agent
from swarmfield.safety.braking import (
    backup_gain,
    braked_distance,
)
from swarmfield.safety.coverage import guard_mask, guards, reach_within
from swarmfield.safety.robust import error_radii, reach_radius
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = [
    "BackupForm",
    "backup_filter",
    "backup_filter_indexed",
    "filter_agent_in_place",
    "passes_cheap_bounds",
    "per_agent_rows",
    "TOLERANCE",
    "ITERATIONS",
]

#: The default tolerance (m) and bisection iterations of the backup form's search.
TOLERANCE, ITERATIONS = 2e-3, 8


def per_agent_rows(B: int, N: int):
    """``flat(arr, tail)``: ``arr`` broadcast to (B, N) + tail and laid out as (B N) + tail float64
    rows, one per agent, as the filter kernels take their arguments."""

    def flat(arr, tail):
        return kernel_array(arr, np.float64, (B, N) + tail).reshape((B * N,) + tail)

    return flat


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
    fallback: str = "stop",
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
        those pairs to the nominal law and keeps guarding the others; ``"stop"`` brakes.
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
    search = (float(period), float(tolerance), int(iterations), fallback == "drop")
    u, status = kernel(L, (own, pairs, obstacles, search))
    return u.reshape(B, N, 3), status.reshape(B, N)


@njit(cache=True, inline="always")
def passes_cheap_bounds(m, state, sensed, obstacles, search):  # pragma: no cover - compiled
    """Whether every pair and obstacle of agent m passes step 1 of
    :func:`~swarmfield.safety.backup_agent.filter_agent` (its cheap bound leaves room for the
    nominal command), computed as that function computes it, in scalars. The arguments as
    :func:`filter_agent_in_place`'s.

    Most agents of a large swarm stop there, and ``filter_agent``'s arrays (a dozen small ones an agent
    and one more a pair, and views of the shared arrays, each an atomic reference count) then cost
    more than the bounds. The tests hold the form that takes this way (:func:`backup_filter_indexed`)
    to the one that does not (:func:`backup_filter`), bit for bit.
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
    """:func:`~swarmfield.safety.backup_agent.filter_agent` for agent m of a flat (B N) swarm, its
    neighbours read where they are: the pair's offset, velocity, bound and distance are formed
    here, as the neighbourhood's gather forms them, for this agent alone instead of kept for every agent.

    result = (out, status); state = (u_nom, x_zero, x, v, a, c): rows of every agent's nominal
    command, a zero vector, position, velocity, bound and security distance; sensed = (index, k0,
    margin, N): the neighbours (0-based within the swarm, -1 none), how many nearest are always
    guarded, the margin, the swarm size; obstacles = (p_o, b, vert); search = (T, tol, iters, drop_lost).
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
    # as _filter_gathered_par: arrays unpacked outside the parallel loop, tuples made inside it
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
    fallback: str = "stop",
    guard_first: int | None = None,
):
    """:func:`backup_filter` from the positions, velocities and neighbour indices themselves.

    The same filter, the same numbers (the tests hold the two equal), without the (B, N, K, 3)
    arrays of a :class:`~swarmfield.sensing.neighbourhood.Neighbourhood`: each agent forms its
    pairs as it filters. For exact sensing of point obstacles (the robust form and shaped obstacles
    take :func:`backup_filter`).

    Parameters
    ----------
    desired, x, v : (B, N, 3); index : (B, N, K) the sensed neighbours (-1: none);
    c, max_acceleration, b : (B, N) security distance, bound and obstacle clearance;
    obstacles : (M, 3) points; the rest as :func:`backup_filter` (``guard_first`` None: every slot).
    """
    from swarmfield.sensing.neighbourhood import obstacle_offsets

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
    search = (float(period), float(tolerance), int(iterations), fallback == "drop")
    u, status = kernel(L, (state, sensed, obstacle_rows, search))
    return u.reshape(B, N, 3), status.reshape(B, N)


class BackupForm:
    """The ``backup`` form as a registered filter form (see :class:`~swarmfield.safety.filter.PairwiseForm`)."""

    def check(self, scn) -> None:
        """The form brakes at the bound: every agent needs one."""
        if scn.swarm.max_acceleration is None:
            raise ScenarioError("swarm.max_acceleration", "the backup safety filter brakes at the bound: give one")

    def __call__(self, desired: np.ndarray, nb: Neighbourhood, gains):
        reach = errors = None
        if gains.robust is not None:
            reach = reach_radius(nb, gains.robust, gains.period)
            errors = error_radii(nb, gains.robust)
        u, status = backup_filter(
            desired, nb, gains.period, gains.margin, fallback=gains.fallback, reach=reach,
            guard_first=gains.neighbours, errors=errors,
        )  # fmt: skip
        return u, status != 0, status == 2

    def indexed(self, desired, x, v, index, c, max_acceleration, b, obstacles, gains):
        """The form from the agents' arrays and neighbour indices (:func:`backup_filter_indexed`);
        exact sensing only (``gains.robust`` None)."""
        u, status = backup_filter_indexed(
            desired, x, v, index, c, max_acceleration, b, obstacles, gains.period, gains.margin,
            fallback=gains.fallback, guard_first=gains.neighbours,
        )  # fmt: skip
        return u, status != 0, status == 2

"""Metrics: pure functions of a :class:`~swarmfield.result.SimulationResult`.

None of these is computed inside the controller or the simulator; each
reads the recorded samples (one per step, t_n = n dt) and nothing else.
Distances are evaluated at the samples, so a closest approach between two
samples is missed by at most O(|relative acceleration| dt^2).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .result import SimulationResult

from numba import njit, prange

__all__ = [
    "convergence_time",
    "pairwise_distances",
    "min_distance",
    "security_violation",
    "min_obstacle_distance",
    "obstacle_violation",
    "control_effort",
    "saturated_fraction",
    "infeasible_count",
    "limited_count",
    "failsafe_count",
    "fault_response",
    "OnlineFaultResponse",
    "command_response",
    "lyapunov_nonincreasing",
    "summary",
    "Summary",
]


def convergence_time(result: SimulationResult, eps: float | None = None) -> float | None:
    """Convergence time t_c (Eqs. 2.41-2.42), s.

    The least sample time t_n such that max_i |v_i - v*|^2 <= eps at every
    sample from t_n to the end of the run, v* being the *final* target of
    the scenario. ``None`` if the run never switched to the final target or
    is not converged at its last sample. ``eps`` defaults to the scenario's
    ``convergence_tolerance``.
    """
    eps = result.convergence_tolerance if eps is None else eps
    last = len(result.targets) - 1
    if result.target_index[-1] != last:
        return None
    from .commands import target_velocities

    e = result.velocities - target_velocities(result)
    ee = np.einsum("snk,snk->sn", e, e)
    # a vanished agent (NaN, swarmfield.faults) has no velocity to converge
    err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=1) if ee.shape[1] else np.zeros(len(ee))
    ok = (err <= eps) & (result.target_index == last)
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    first = 0 if len(bad) == 0 else bad[-1] + 1
    return float(result.t[first])


def pairwise_distances(result: SimulationResult) -> np.ndarray:
    """(S, N, N) distances between agents at every sample, m; inf on the diagonal."""
    x = result.positions
    diff = x[:, :, None, :] - x[:, None, :, :]
    d = np.sqrt(np.einsum("sijk,sijk->sij", diff, diff))
    n = x.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


@njit(cache=True)
def _closest_compiled(x, c):  # pragma: no cover - compiled
    S, N, _ = x.shape
    dmin = np.empty(S)
    ii = np.empty(S, dtype=np.int64)
    jj = np.empty(S, dtype=np.int64)
    bad = np.zeros((N, N), dtype=np.bool_)
    for s in range(S):
        best = np.inf
        bi = 0
        bj = 1
        for i in range(N):
            for j in range(i + 1, N):
                r0 = x[s, i, 0] - x[s, j, 0]
                r1 = x[s, i, 1] - x[s, j, 1]
                r2 = x[s, i, 2] - x[s, j, 2]
                d = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
                if d < best:
                    best = d
                    bi = i
                    bj = j
                if d < max(c[i], c[j]):
                    bad[i, j] = True
                    bad[j, i] = True
        dmin[s] = best
        ii[s] = bi
        jj[s] = bj
    return dmin, ii, jj, bad


def closest_pairs(result: SimulationResult):
    """Per-sample closest pair, and which pairs ever broke their security distance.

    Returns
    -------
    dmin : (S,) least pairwise distance at each sample, m.
    i, j : (S,) the pair at each sample (i < j; ties to the first in row order).
    bad : (N, N) bool, symmetric: pair ever closer than max(c_i, c_j).
    """
    x = np.ascontiguousarray(result.positions)
    c = np.ascontiguousarray(result.security_distance, dtype=np.float64)
    return _closest_compiled(x, c)


@dataclass(frozen=True)
class MinDistance:
    """Closest approach of two agents: ``distance`` (m) at ``time`` (s) between ``pair``."""

    distance: float | None
    time: float | None
    pair: tuple[int, int] | None


def min_distance(result: SimulationResult) -> MinDistance:
    """Minimum pairwise distance over the run, with its time and pair (i < j).

    For a single agent all three are ``None``.
    """
    if result.n_agents < 2:
        return MinDistance(None, None, None)
    dmin, i, j, _ = closest_pairs(result)
    s = int(np.argmin(dmin))
    if not np.isfinite(dmin[s]):  # never two agents present at once (vanished ones are NaN)
        return MinDistance(None, None, None)
    return MinDistance(float(dmin[s]), float(result.t[s]), (int(min(i[s], j[s])), int(max(i[s], j[s]))))


@dataclass(frozen=True)
class Violation:
    """Whether a constraint was ever broken, first when, and by which pairs or agents."""

    violated: bool
    first_time: float | None
    pairs: list[tuple[int, int]]


def security_violation(result: SimulationResult) -> Violation:
    """Any pair ever closer than its security distance (Eq. 2.3, thesis-notes item 6).

    With per-agent c_i, the pair (i, j) is in violation when its distance is
    below max(c_i, c_j): one of the two agents' constraints is broken.
    """
    if result.n_agents < 2:
        return Violation(False, None, [])
    _, _, _, bad = closest_pairs(result)
    if not bad.any():
        return Violation(False, None, [])
    i, j = np.nonzero(np.triu(bad, 1))
    pairs = [(int(a), int(b)) for a, b in zip(i, j)]
    # First time: the earliest sample at which any offending pair is inside.
    x = result.positions
    c = result.security_distance
    first = None
    for a, b in pairs:
        r = x[:, a] - x[:, b]
        inside = np.flatnonzero(np.sqrt(np.einsum("sk,sk->s", r, r)) < max(c[a], c[b]))
        if len(inside) and (first is None or inside[0] < first):
            first = int(inside[0])
    return Violation(True, float(result.t[first]), pairs)


def _obstacle_distances(result: SimulationResult) -> np.ndarray:
    """(S, N, M) distance of every agent to every obstacle's surface (:mod:`swarmfield.obstacles`)."""
    scn = result.scenario
    if scn is not None and scn.shaped_obstacles:
        from .obstacles import ObstacleGeometry

        return ObstacleGeometry.of(scn.obstacles).distances(result.positions)
    diff = result.positions[:, :, None, :] - result.obstacles[None, None, :, :]
    return np.sqrt(np.einsum("snmk,snmk->snm", diff, diff))


def min_obstacle_distance(result: SimulationResult) -> float | None:
    """Least distance from any agent to any obstacle over the run, m (None without obstacles)."""
    if len(result.obstacles) == 0:
        return None
    d = _obstacle_distances(result)
    d = d[np.isfinite(d)]  # vanished agents are NaN
    return float(d.min()) if d.size else None


def obstacle_violation(result: SimulationResult) -> Violation:
    """Any agent ever closer than its clearance b_i to an obstacle (Eq. 2.43).

    ``pairs`` lists (agent, obstacle).
    """
    if len(result.obstacles) == 0:
        return Violation(False, None, [])
    d = _obstacle_distances(result)
    bad = d < result.obstacle_clearance[None, :, None]
    if not bad.any():
        return Violation(False, None, [])
    first = int(np.argmax(bad.any(axis=(1, 2))))
    i, o = np.nonzero(bad.any(axis=0))
    return Violation(True, float(result.t[first]), sorted(zip(map(int, i), map(int, o))))


def control_effort(result: SimulationResult) -> np.ndarray:
    """Integral of |u_i|/m_i dt per agent (trapezoidal rule over the samples), m/s. Shape (N,)."""
    a = np.sqrt(np.einsum("snk,snk->sn", result.acceleration, result.acceleration))
    if len(result.t) < 2:
        return np.zeros(result.n_agents)
    return 0.5 * result.dt * (a[1:] + a[:-1]).sum(axis=0)


def saturated_fraction(result: SimulationResult) -> np.ndarray:
    """Fraction of steps during which each agent's bound was active (sampled at t_n, n < T). (N,)"""
    sat = result.saturated[:-1] if len(result.t) > 1 else result.saturated
    return sat.mean(axis=0)


def infeasible_count(result: SimulationResult) -> np.ndarray:
    """Per agent, the samples t_n (n < T) at which the safety filter was infeasible. (N,) int.

    Sampled at t_n like :func:`saturated_fraction`; zero without a filter.
    """
    return _flag_count(result.infeasible, result)


def _flag_count(flags: np.ndarray | None, result: SimulationResult) -> np.ndarray:
    """Per agent, the samples t_n with n < T (the last sample starts no step) at which a flag was set."""
    if flags is None:
        return np.zeros(result.n_agents, dtype=np.int64)
    kept = flags[:-1] if len(result.t) > 1 else flags
    return kept.sum(axis=0).astype(np.int64)


def limited_count(result: SimulationResult) -> np.ndarray:
    """Per agent, the samples t_n (n < T) at which a vehicle limit changed the command. (N,) int.

    Zero for point masses (:mod:`swarmfield.vehicles`).
    """
    return _flag_count(result.limited, result)


def command_response(result: SimulationResult) -> list[dict]:
    """Per command (``commands``, or each ``targets`` entry), what followed it: see :mod:`swarmfield.commands`."""
    from .commands import command_response as response

    return response(result)


def fault_response(result: SimulationResult) -> list[dict]:
    """What followed each scheduled fault (:mod:`swarmfield.faults`); [] without faults.

    Per fault: ``kind``, ``agents``, ``onset`` (s, the first sample t_n >= at);
    ``violating_pairs``: pairs with a faulty agent of this fault that came closer than their
    security distance at or after the onset; ``reconvergence_time``: seconds from the onset until
    every agent with no fault in the scenario is within the convergence tolerance of the final
    target for the rest of the run (None if that never happens, 0 if it already was).
    """
    faults = getattr(result.scenario, "faults", None) or []
    if not faults:
        return []
    from .faults import FaultSchedule

    sched = FaultSchedule.of(faults, result.n_agents, result.dt)
    healthy = ~np.isfinite(np.minimum.reduce([sched.vanish, sched.freeze, sched.stuck, sched.bias]))
    from .commands import target_velocities

    e = (result.velocities - target_velocities(result))[:, healthy]
    err = np.einsum("snk,snk->sn", e, e).max(axis=1) if healthy.any() else np.zeros(len(result.t))
    ok = (err <= result.convergence_tolerance) & (result.target_index == len(result.targets) - 1)
    x, c = result.positions, result.security_distance
    out = []
    for f in faults:
        onset = float(np.ceil(f.at / result.dt - 1e-9) * result.dt) + 0.0
        after = result.t >= onset - 1e-12
        pairs = set()
        for a in f.agents:
            r = x[after][:, [a], :] - x[after]
            d = np.sqrt(np.einsum("snk,snk->sn", r, r))
            close = (d < np.maximum(c[a], c)[None, :]).any(axis=0)
            close[a] = False
            pairs.update(tuple(sorted((int(a), int(b)))) for b in np.flatnonzero(close))
        tail = ok[after]
        if not tail.size or not tail[-1]:
            t_re = None
        else:
            bad = np.flatnonzero(~tail)
            t_re = 0.0 if not len(bad) else float(result.t[after][bad[-1] + 1] - onset)
        out.append({"kind": f.kind, "agents": list(f.agents), "onset": onset, "violating_pairs": sorted(pairs),
                    "reconvergence_time": t_re})  # fmt: skip
    return out


class OnlineFaultResponse:
    """:func:`fault_response` accumulated step by step (runs that keep only part of the record).

    The same numbers, except ``violating_pairs``: the nearest-neighbour pairs with a faulty agent
    found closer than their security distance (a subset of the offline list). Arrays passed to
    :meth:`update` are in the simulator's internal order; ``ids`` maps internal index -> agent.
    """

    def __init__(self, faults, n_agents: int, B: int, dt: float, eps: float, last_target: int):
        from .faults import FaultSchedule

        sched = FaultSchedule.of(faults, n_agents, dt)
        self.faults, self.N, self.dt, self.eps, self.last = faults, n_agents, dt, eps, last_target
        self.healthy = ~np.isfinite(np.minimum.reduce([sched.vanish, sched.freeze, sched.stuck, sched.bias]))
        self.onset = [int(np.ceil(f.at / dt - 1e-9)) for f in faults]  # the first sample t_n >= at
        self.members = [np.zeros(n_agents, dtype=bool) for _ in faults]
        for m, f in zip(self.members, faults):
            m[list(f.agents)] = True
        self.pairs = [[np.zeros(0, dtype=np.int64) for _ in faults] for _ in range(B)]
        self.last_bad = np.full(B, -1)  # last sample at which the healthy agents were not re-converged
        self.samples = 0

    def update(self, n: int, v, vt, tidx, j, inside, ids=None) -> None:
        """Fold in sample n: velocities (B, N, 3), v* now, target index (B,), true nearest j and
        ``inside`` (B, N) as :class:`OnlineMetrics` has them (None with fewer than two agents)."""
        healthy = self.healthy if ids is None else self.healthy[ids]
        e = v - vt
        ee = np.where(healthy[None], np.einsum("bnk,bnk->bn", e, e), 0.0)
        err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=1, initial=0.0)
        bad = (err > self.eps) | (np.asarray(tidx) != self.last)
        self.last_bad = np.where(bad, n, self.last_bad)
        if inside is not None:
            for b in np.flatnonzero(inside.any(axis=1)):
                p = np.flatnonzero(inside[b])
                q = j[b, p]
                if ids is not None:
                    p, q = ids[p], ids[q]
                for f, (member, start) in enumerate(zip(self.members, self.onset)):
                    if n < start:
                        continue
                    hit = member[p] | member[q]
                    if hit.any():
                        keys = np.minimum(p[hit], q[hit]).astype(np.int64) * self.N + np.maximum(p[hit], q[hit])
                        self.pairs[b][f] = np.union1d(self.pairs[b][f], keys)
        self.samples = n + 1

    def summary(self, b: int) -> list[dict]:
        """Per fault, as :func:`fault_response` gives it."""
        out = []
        for f, fault in enumerate(self.faults):
            start = self.onset[f]
            last_bad = int(self.last_bad[b])
            if start >= self.samples or last_bad == self.samples - 1:
                t_re = None
            else:
                t_re = 0.0 if last_bad < start else (last_bad + 1 - start) * self.dt
            pairs = [(int(k // self.N), int(k % self.N)) for k in self.pairs[b][f]]
            out.append({"kind": fault.kind, "agents": list(fault.agents), "onset": start * self.dt + 0.0,
                        "violating_pairs": sorted(pairs), "reconvergence_time": t_re})  # fmt: skip
        return out


def failsafe_count(result: SimulationResult) -> np.ndarray:
    """Per agent, the samples t_n (n < T) at which its sensing failsafe was in command. (N,) int.

    Zero with perfect sensing (:mod:`swarmfield.perception`).
    """
    return _flag_count(result.failsafe, result)


def lyapunov_applies(scenario) -> bool:
    """Whether V_i (Eq. 2.44) exists and Eq. 2.47 applies: the thesis's law on its own plant
    (point masses in still air, with perfect sensing; a vehicle model, the wind or sensing
    errors change the system it was derived for)."""
    return (scenario.controller.law == "thesis" and scenario.point_masses_in_still_air and scenario.sensing is None
            and not scenario.faults and not scenario.has_waypoints and not scenario.shaped_obstacles)


def lyapunov_nonincreasing(result: SimulationResult, rtol: float = 1e-9) -> bool | None:
    """Whether every V_i(t) is non-increasing where the law is in force (None for a law without V_i).

    Checked over each step [t_n, t_n+1] in which agent i is unsaturated and
    unfiltered (no safety filter change) at both ends and its neighbour, its nearest obstacle and the target are the
    same at both ends (the thesis's V_i is only defined piecewise between
    switches, thesis-notes item 7). An increase counts only beyond the
    allowed error: ``rtol * V_i(t_n)`` for integration, plus the rounding of
    V_i itself at each end. That has two parts: V_a's, ``32 eps S |e| (|v| +
    |v*|)`` with S = V_i / V_a and e = v - v*, and the potential's, ``64 eps
    V_i d^2 / |d^2 - c^2|`` for the neighbour at distance d (likewise for the
    obstacle): D = (d^2 - c^2)^2 loses digits to cancellation near the
    sphere, and a family of logarithmic slope up to 4 passes that on. Both
    matter only where V_a is tiny and S huge, e.g. a gradient potential
    holding an agent at the security sphere.
    """
    if not lyapunov_applies(result.scenario):
        return None
    dV, mask = lyapunov_steps(result)
    noise = _lyapunov_rounding(result)
    allowed = rtol * np.abs(result.V[:-1]) + noise[:-1] + noise[1:] + 1e-300
    return bool(np.all(~mask | (dV <= allowed)))


def _lyapunov_rounding(result: SimulationResult) -> np.ndarray:
    """(S, N) rounding error of the recorded V_i (see :func:`lyapunov_nonincreasing`)."""
    tv = result.target_velocity
    return lyapunov_rounding(result.V, result.velocities, tv if tv.ndim == 3 else tv[:, None, :], result.positions,
                             result.neighbour, result.security_distance, result.obstacle, result.obstacles,
                             result.obstacle_clearance)  # fmt: skip


def lyapunov_rounding(V, velocities, v_target, positions, neighbour, c, obstacle, obstacles, b) -> np.ndarray:
    """Rounding error of V_i, for arrays with any leading axis (L, N): samples or swarms.

    ``V`` (L, N); ``velocities``, ``positions`` (L, N, 3); ``v_target``
    (L, 1, 3) or (L, N, 3); ``neighbour``, ``obstacle`` (L, N) indices (-1: none); ``c``,
    ``b`` (N,) clearances; ``obstacles`` (M, 3). See
    :func:`lyapunov_nonincreasing` for the model.
    """
    args = (np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(velocities, dtype=np.float64),
            np.ascontiguousarray(np.broadcast_to(v_target, np.shape(velocities)), dtype=np.float64),
            np.ascontiguousarray(positions, dtype=np.float64), np.ascontiguousarray(neighbour, dtype=np.int64),
            np.ascontiguousarray(c, dtype=np.float64), np.ascontiguousarray(obstacle, dtype=np.int64),
            np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 3),
            np.ascontiguousarray(b, dtype=np.float64))  # fmt: skip
    return _rounding_compiled(*args)


@njit(cache=True, parallel=True)
def _rounding_compiled(V, v, vt, x, nbr, c, oidx, obstacles, b):  # pragma: no cover - compiled
    L, N = V.shape
    eps = 2.220446049250313e-16
    out = np.empty((L, N))
    for m in prange(L * N):
        s = m // N
        i = m % N
        e0 = v[s, i, 0] - vt[s, i, 0]
        e1 = v[s, i, 1] - vt[s, i, 1]
        e2 = v[s, i, 2] - vt[s, i, 2]
        en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        Va = 0.5 * en * en
        shape = V[s, i] / Va if Va > 0 else 1.0
        mag = np.sqrt(v[s, i, 0] ** 2 + v[s, i, 1] ** 2 + v[s, i, 2] ** 2) + np.sqrt(
            vt[s, i, 0] ** 2 + vt[s, i, 1] ** 2 + vt[s, i, 2] ** 2)  # fmt: skip
        noise = 32 * eps * abs(shape) * en * mag
        j = nbr[s, i]
        if j >= 0:
            r0 = x[s, i, 0] - x[s, j, 0]
            r1 = x[s, i, 1] - x[s, j, 1]
            r2 = x[s, i, 2] - x[s, j, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            den = abs(d2 - c[i] ** 2)
            cond = d2 / den if den > 0 else 1e300
            noise += 64 * eps * abs(V[s, i]) * min(cond, 1e300)
        o = oidx[s, i]
        if o >= 0 and obstacles.shape[0] > 0:
            r0 = x[s, i, 0] - obstacles[o, 0]
            r1 = x[s, i, 1] - obstacles[o, 1]
            r2 = x[s, i, 2] - obstacles[o, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            den = abs(d2 - b[i] ** 2)
            cond = d2 / den if den > 0 else 1e300
            noise += 64 * eps * abs(V[s, i]) * min(cond, 1e300)
        out[s, i] = noise
    return out


def lyapunov_steps(result: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """Per-step change of V_i and the mask of steps where Eq. 2.15 should hold. Both (S-1, N)."""
    V = result.V
    tid = result.target_index[:, None]
    same = (
        (~result.saturated[:-1])
        & (~result.saturated[1:])
        & (result.neighbour[:-1] == result.neighbour[1:])
        & (result.obstacle[:-1] == result.obstacle[1:])
        & (tid[:-1] == tid[1:])
    )
    if result.filtered is not None:
        same &= ~result.filtered[:-1] & ~result.filtered[1:]
    return V[1:] - V[:-1], same


@dataclass(frozen=True)
class Summary:
    """The metrics the CLI prints; field names are the JSON keys."""

    convergence_time: float | None
    min_distance: float | None
    min_distance_time: float | None
    min_distance_pair: list[int] | None
    security_violation: bool
    first_violation_time: float | None
    violating_pairs: list[list[int]]
    min_obstacle_distance: float | None
    obstacle_violation: bool
    control_effort: list[float]
    saturated_fraction: list[float]
    infeasible_count: list[int]
    limited_count: list[int]
    failsafe_count: list[int]
    fault_response: list[dict] | None
    command_response: list[dict] | None
    lyapunov_nonincreasing: bool | None
    n_agents: int
    duration: float
    dt: float

    def to_dict(self) -> dict:
        return asdict(self)


def summary(result: SimulationResult) -> Summary:
    """All the headline metrics of one run.

    From the recorded arrays when every agent was recorded at every step;
    otherwise (``recording`` in the scenario) the run's on-the-fly
    :class:`OnlineMetrics`, which saw every step.
    """
    if not result.complete:
        if result.online is None:
            raise ValueError("this result recorded only part of the run and carries no on-the-fly metrics")
        return result.online
    md = min_distance(result)
    sv = security_violation(result)
    return Summary(
        convergence_time=convergence_time(result),
        min_distance=md.distance,
        min_distance_time=md.time,
        min_distance_pair=list(md.pair) if md.pair else None,
        security_violation=sv.violated,
        first_violation_time=sv.first_time,
        violating_pairs=[list(p) for p in sv.pairs],
        min_obstacle_distance=min_obstacle_distance(result),
        obstacle_violation=obstacle_violation(result).violated,
        control_effort=control_effort(result).tolist(),
        saturated_fraction=saturated_fraction(result).tolist(),
        infeasible_count=infeasible_count(result).tolist(),
        limited_count=limited_count(result).tolist(),
        failsafe_count=failsafe_count(result).tolist(),
        fault_response=fault_response(result),
        command_response=command_response(result),
        lyapunov_nonincreasing=lyapunov_nonincreasing(result),
        n_agents=result.n_agents,
        duration=float(result.t[-1]),
        dt=result.dt,
    )


class OnlineMetrics:
    """The metrics of :func:`summary`, accumulated step by step for B swarms (every step, every agent).

    For runs that do not record every agent at every step (``recording``):
    the simulator calls :meth:`update` at every sample t_n with the whole
    state, and the result carries the finished :class:`Summary`. The
    quantities are those of the functions above, computed from each
    agent's nearest neighbour: the least pairwise distance at a sample is
    the least nearest-neighbour distance, and some pair is closer than
    max(c_i, c_j) exactly when some agent's nearest neighbour is closer
    than its own c_k. ``violating_pairs`` therefore lists the
    nearest-neighbour pairs found in violation (a subset of the offline
    list when an agent has two neighbours inside its c_i). The per-command
    and per-fault responses come from ``commands``
    (:class:`~swarmfield.commands.OnlineCommandResponse`) and ``faults``
    (:class:`OnlineFaultResponse`), fed from the same quantities.

    Arrays passed to :meth:`update` are in the simulator's internal agent
    order; ``ids`` maps internal index -> agent index (None: identity), and
    :meth:`permute` follows a reordering.
    """

    def __init__(self, B, N, c, b, obstacles, targets, eps, dt, rtol=1e-9, lyapunov=True, geometry=None,
                 commands=None, faults=None):  # fmt: skip
        self.geometry = geometry
        self.commands = commands  # an OnlineCommandResponse, or None
        self.faults = faults  # an OnlineFaultResponse, or None
        self.B, self.N = B, N
        self.c = np.broadcast_to(np.asarray(c, dtype=np.float64), (B, N)).copy()
        self.b = np.broadcast_to(np.asarray(b, dtype=np.float64), (B, N)).copy()
        self.obstacles = obstacles
        self.targets = targets
        self.eps, self.dt, self.rtol = eps, dt, rtol
        self.best_d = np.full(B, np.inf)
        self.best_t = np.full(B, np.nan)
        self.best_pair = np.full((B, 2), -1)
        self.first_violation = np.full(B, np.nan)
        self.pairs: list[np.ndarray] = [np.zeros(0, dtype=np.int64) for _ in range(B)]
        self.min_obs = np.full(B, np.inf)
        self.obs_violation = np.zeros(B, bool)
        self.effort = np.zeros((B, N))
        self.saturated = np.zeros((B, N))
        self.infeasible = np.zeros((B, N), dtype=np.int64)
        self.limited = np.zeros((B, N), dtype=np.int64)
        self.prev_limited = None
        self.failsafe = np.zeros((B, N), dtype=np.int64)
        self.prev_failsafe = None
        self.lyapunov = lyapunov
        self.last_bad = np.full(B, -1)
        self.lyap_ok = np.ones(B, bool)
        self.samples = 0
        self.prev = None
        self.t_last = 0.0

    def permute(self, perm: np.ndarray) -> None:
        """The simulator reordered its agents: new internal k is old internal perm[k]."""
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))
        if self.commands is not None:
            self.commands.permute(perm)
        for name in ("c", "b", "effort", "saturated", "infeasible", "limited", "failsafe"):
            setattr(self, name, getattr(self, name)[:, perm])
        for name in ("prev_limited", "prev_failsafe"):
            if getattr(self, name) is not None:
                setattr(self, name, getattr(self, name)[:, perm])
        if self.prev is not None:
            V, sat, nbr, obs, tidx, noise, anorm, inf, exc = self.prev
            nbr = np.where(nbr >= 0, inv[np.maximum(nbr, 0)], -1)[:, perm]
            self.prev = (V[:, perm], sat[:, perm], nbr, obs[:, perm], tidx, noise[:, perm], anorm[:, perm],
                         inf[:, perm], exc[:, perm])  # fmt: skip

    def update(self, n, t, x, v, a, saturated, nbr, nearest, obstacle, V, tidx, ids=None, filtered=None,
               infeasible=None, limited=None, failsafe=None, v_target=None) -> None:  # fmt: skip
        """Fold in sample n at time t. ``nbr``: sensed neighbour; ``nearest``: true nearest (for distances).

        ``filtered``, ``infeasible``: (B, N) flags of a safety filter, or None without one;
        ``limited``: (B, N) flags of the vehicle model, or None for point masses.
        """
        if self.prev_limited is not None:
            self.limited += self.prev_limited
        self.prev_limited = None if limited is None else limited.copy()
        if self.prev_failsafe is not None:
            self.failsafe += self.prev_failsafe
        self.prev_failsafe = None if failsafe is None else failsafe.copy()
        # steps the filter changed are out of the Lyapunov check, like saturated ones
        excluded = saturated if filtered is None else saturated | filtered
        infeasible = np.zeros_like(saturated) if infeasible is None else infeasible
        B, N = self.B, self.N
        last = len(self.targets) - 1
        vt = self.targets[tidx] if self.targets.ndim == 3 else self.targets[tidx][:, None, :]
        if v_target is not None:  # v* now (a waypoint's depends on the positions)
            vt = v_target
        # convergence against the final target (only counted once it is the active one)
        e = v - vt
        ee = np.einsum("bnk,bnk->bn", e, e)
        err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=1) if N else np.zeros(B)
        bad = (err > self.eps) | (tidx != last)
        self.last_bad = np.where(bad, n, self.last_bad)
        # distances
        d = j = inside = None
        if N >= 2:
            has = nearest >= 0
            j = np.where(has, nearest, 0)
            r = x - x[np.arange(B)[:, None], j]
            d = np.where(has, np.sqrt(np.einsum("bnk,bnk->bn", r, r)), np.inf)
            k = np.argmin(d, axis=1)
            dk = d[np.arange(B), k]
            better = dk < self.best_d
            for bb in np.flatnonzero(better):
                i, jj = int(k[bb]), int(j[bb, k[bb]])
                if ids is not None:
                    i, jj = int(ids[i]), int(ids[jj])
                self.best_d[bb], self.best_t[bb], self.best_pair[bb] = dk[bb], t, sorted((i, jj))
            inside = d < self.c
            for bb in np.flatnonzero(inside.any(axis=1)):
                if np.isnan(self.first_violation[bb]):
                    self.first_violation[bb] = t
                p = np.flatnonzero(inside[bb])
                q = j[bb, p]
                if ids is not None:
                    p, q = ids[p], ids[q]
                # pairs as keys lo * N + hi, kept unique (vectorised: a jam can hold millions)
                keys = np.minimum(p, q).astype(np.int64) * N + np.maximum(p, q)
                self.pairs[bb] = np.union1d(self.pairs[bb], keys)
        if len(self.obstacles) and self.geometry is not None:
            d_o = self.geometry.distances(x).min(axis=2)
        elif len(self.obstacles):
            r = x - self.obstacles[np.maximum(obstacle, 0)]
            d_o = np.sqrt(np.einsum("bnk,bnk->bn", r, r))
        if len(self.obstacles):
            d_o = np.where(np.isnan(d_o), np.inf, d_o)  # vanished agents
            self.min_obs = np.minimum(self.min_obs, d_o.min(axis=1))
            self.obs_violation |= (d_o < self.b).any(axis=1)
        # effort (trapezoid), saturation (steps n < T), Lyapunov check
        anorm = np.sqrt(np.einsum("bnk,bnk->bn", a, a))
        noise = lyapunov_rounding(V, v, vt, x, nbr, self.c[0], obstacle, self.obstacles, self.b[0])
        if self.prev is not None:
            V0, sat0, nbr0, obs0, tidx0, noise0, anorm0, inf0, exc0 = self.prev
            self.effort += 0.5 * self.dt * (anorm0 + anorm)
            self.saturated += sat0
            self.infeasible += inf0
            mask = ~exc0 & ~excluded & (nbr0 == nbr) & (obs0 == obstacle) & (tidx0 == tidx)[:, None]
            allowed = self.rtol * np.abs(V0) + noise0 + noise + 1e-300
            self.lyap_ok &= np.all(~mask | (V - V0 <= allowed), axis=1)
        self.prev = (V.copy(), saturated.copy(), nbr.copy(), obstacle.copy(), tidx.copy(), noise, anorm,
                     infeasible.copy(), excluded.copy())  # fmt: skip
        if self.faults is not None:
            self.faults.update(n, v, vt, tidx, j, inside, ids)
        if self.commands is not None:
            if d is None:
                d, j = np.full((B, N), np.inf), np.zeros((B, N), dtype=np.int64)
            self.commands.update(n, x, v, anorm, tidx, err, d, j, inside, ids)
        self.samples += 1
        self.t_last = t

    def summary(self, bb: int, ids=None) -> Summary:
        """The finished :class:`Summary` of swarm ``bb`` (agent order restored through ``ids``)."""
        def order(arr):
            if ids is None:
                return arr
            out = np.empty_like(arr)
            out[ids] = arr
            return out

        S = self.samples
        last_bad = self.last_bad[bb]
        t_c = None if last_bad == S - 1 else float((last_bad + 1) * self.dt)
        steps = max(S - 1, 1)
        viol = not np.isnan(self.first_violation[bb])
        return Summary(
            convergence_time=t_c,
            min_distance=None if not np.isfinite(self.best_d[bb]) else float(self.best_d[bb]),
            min_distance_time=None if not np.isfinite(self.best_d[bb]) else float(self.best_t[bb]),
            min_distance_pair=None if not np.isfinite(self.best_d[bb]) else [int(p) for p in self.best_pair[bb]],
            security_violation=viol,
            first_violation_time=float(self.first_violation[bb]) if viol else None,
            violating_pairs=[[int(k // self.N), int(k % self.N)] for k in self.pairs[bb]],
            min_obstacle_distance=float(self.min_obs[bb]) if len(self.obstacles) and np.isfinite(self.min_obs[bb]) else None,
            obstacle_violation=bool(self.obs_violation[bb]),
            control_effort=order(self.effort[bb]).tolist(),
            saturated_fraction=(order(self.saturated[bb]) / steps).tolist(),
            infeasible_count=[int(c) for c in order(self.infeasible[bb])],
            limited_count=[int(c) for c in order(self.limited[bb])],
            failsafe_count=[int(c) for c in order(self.failsafe[bb])],
            fault_response=[] if self.faults is None else self.faults.summary(bb),
            command_response=None if self.commands is None else self.commands.summary(bb),
            lyapunov_nonincreasing=bool(self.lyap_ok[bb]) if self.lyapunov else None,
            n_agents=self.N,
            duration=float(self.t_last),
            dt=self.dt,
        )

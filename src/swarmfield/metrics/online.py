"""The metrics of :func:`~swarmfield.metrics.summary.summary`, accumulated step by step."""

from __future__ import annotations

import numpy as np

from swarmfield.metrics.lyapunov import lyapunov_rounding
from swarmfield.metrics.sample import Sample
from swarmfield.metrics.summary import Summary

__all__ = [
    "OnlineMetrics",
]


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
    (:class:`~swarmfield.metrics.commands.OnlineCommandResponse`) and ``faults``
    (:class:`~swarmfield.metrics.faults.OnlineFaultResponse`), observers of the same samples.

    Arrays passed to :meth:`update` are in the simulator's internal agent
    order; ``ids`` maps internal index -> agent index (None: identity), and
    :meth:`permute` follows a reordering.
    """

    def __init__(
        self,
        B,
        N,
        c,
        b,
        obstacles,
        targets,
        eps,
        dt,
        rtol=1e-9,
        lyapunov=True,
        geometry=None,
        commands=None,
        faults=None,
    ):
        # ``commands`` and ``faults`` are observers of their own (the engine updates them); this
        # object only reads their summaries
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
        for name in ("c", "b", "effort", "saturated", "infeasible", "limited", "failsafe"):
            setattr(self, name, getattr(self, name)[:, perm])
        for name in ("prev_limited", "prev_failsafe"):
            if getattr(self, name) is not None:
                setattr(self, name, getattr(self, name)[:, perm])
        if self.prev is not None:
            V, sat, nbr, obs, tidx, noise, anorm, inf, exc = self.prev
            nbr = np.where(nbr >= 0, inv[np.maximum(nbr, 0)], -1)[:, perm]
            self.prev = (
                V[:, perm],
                sat[:, perm],
                nbr,
                obs[:, perm],
                tidx,
                noise[:, perm],
                anorm[:, perm],
                inf[:, perm],
                exc[:, perm],
            )

    def update(self, sample: Sample) -> None:
        """Fold in a :class:`~swarmfield.metrics.sample.Sample` (the sensed neighbour for the Lyapunov
        check, the true nearest for distances)."""
        n, t, x, v = sample.n, sample.t, sample.x, sample.v
        saturated, nbr, obstacle, V, tidx, ids = (
            sample.saturated,
            sample.neighbour,
            sample.obstacle,
            sample.law.V,
            sample.target_index,
            sample.ids,
        )
        filtered, infeasible, limited, failsafe = sample.filtered, sample.infeasible, sample.limited, sample.failsafe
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
        vt = sample.v_target  # v* now (a waypoint's depends on the positions)
        # convergence against the final target (only counted once it is the active one)
        e = v - vt
        ee = np.einsum("bnk,bnk->bn", e, e)
        err = np.max(np.where(np.isnan(ee), 0.0, ee), axis=1) if N else np.zeros(B)
        bad = (err > self.eps) | (tidx != last)
        self.last_bad = np.where(bad, n, self.last_bad)
        # distances
        if N >= 2:
            j = np.maximum(sample.nearest, 0)
            d = sample.nearest_distance
            k = np.argmin(d, axis=1)
            dk = d[np.arange(B), k]
            better = dk < self.best_d
            for bb in np.flatnonzero(better):
                i, jj = int(k[bb]), int(j[bb, k[bb]])
                if ids is not None:
                    i, jj = int(ids[i]), int(ids[jj])
                self.best_d[bb], self.best_t[bb], self.best_pair[bb] = dk[bb], t, sorted((i, jj))
            for bb in np.flatnonzero(sample.inside.any(axis=1)):
                if np.isnan(self.first_violation[bb]):
                    self.first_violation[bb] = t
                # pairs as keys lo * N + hi, kept unique (vectorised: a jam can hold millions)
                self.pairs[bb] = np.union1d(self.pairs[bb], sample.agent_pairs(bb, N))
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
        anorm = sample.anorm
        noise = lyapunov_rounding(V, v, vt, x, nbr, self.c[0], obstacle, self.obstacles, self.b[0])
        if self.prev is not None:
            V0, sat0, nbr0, obs0, tidx0, noise0, anorm0, inf0, exc0 = self.prev
            self.effort += 0.5 * self.dt * (anorm0 + anorm)
            self.saturated += sat0
            self.infeasible += inf0
            mask = ~exc0 & ~excluded & (nbr0 == nbr) & (obs0 == obstacle) & (tidx0 == tidx)[:, None]
            allowed = self.rtol * np.abs(V0) + noise0 + noise + 1e-300
            self.lyap_ok &= np.all(~mask | (V - V0 <= allowed), axis=1)
        self.prev = (
            V.copy(),
            saturated.copy(),
            nbr.copy(),
            obstacle.copy(),
            tidx.copy(),
            noise,
            anorm,
            infeasible.copy(),
            excluded.copy(),
        )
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
            min_obstacle_distance=float(self.min_obs[bb])
            if len(self.obstacles) and np.isfinite(self.min_obs[bb])
            else None,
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

"""Convergence, effort and per-agent counts of a record (Eqs. 2.41-2.42 for t_c)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarmfield.scenario.targets import target_velocities

if TYPE_CHECKING:
    from swarmfield.results.result import SimulationResult

__all__ = [
    "convergence_time",
    "control_effort",
    "saturated_fraction",
    "infeasible_count",
    "limited_count",
    "failsafe_count",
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


def failsafe_count(result: SimulationResult) -> np.ndarray:
    """Per agent, the samples t_n (n < T) at which its sensing failsafe was in command. (N,) int.

    Zero with perfect sensing (:mod:`swarmfield.perception`).
    """
    return _flag_count(result.failsafe, result)

"""The headline metrics of one run (:class:`Summary`), from a whole record or from the run's
on-the-fly accumulators."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from swarmfield.metrics.commands import command_response
from swarmfield.metrics.distances import (
    min_distance,
    min_obstacle_distance,
    obstacle_violation,
    security_violation,
)
from swarmfield.metrics.faults import fault_response
from swarmfield.metrics.lyapunov import lyapunov_nonincreasing
from swarmfield.metrics.motion import (
    control_effort,
    convergence_time,
    failsafe_count,
    infeasible_count,
    limited_count,
    saturated_fraction,
)

if TYPE_CHECKING:
    from swarmfield.results.result import SimulationResult

__all__ = [
    "Summary",
    "summary",
]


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

"""The headline metrics of one run: every registered metric (:data:`swarmfield.registry.METRICS`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from swarmfield.metrics.base import Metric, MetricContext, Summary, evaluate_record
from swarmfield.metrics.sample import Samples
from swarmfield.registry import METRICS

if TYPE_CHECKING:
    from swarmfield.record.result import SimulationResult

__all__ = [
    "RunSize",
    "summary",
    "study_columns",
    "table_rows",
    "per_agent_keys",
    "split_per_agent",
    "scalar_types",
    "scalars",
]


class RunSize(Metric):
    """``n_agents``, ``duration`` (s, the last sample's time) and ``dt`` (s) of the run."""

    keys = ("n_agents", "duration", "dt")
    quantities = {
        "n_agents": ("agents", "count"),
        "duration": ("run length", "s"),
        "dt": ("time step", "s"),
    }
    counts = frozenset({"n_agents"})

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.t_last = 0.0

    def update(self, s: Samples) -> None:
        self.t_last = float(s.t[-1])

    def result(self, b: int, ids=None) -> dict:
        return {"n_agents": self.ctx.N, "duration": self.t_last, "dt": self.ctx.dt}

    @classmethod
    def columns(cls, values: dict) -> dict:
        return {}


def summary(result: SimulationResult) -> Summary:
    """Every registered metric of one run.

    From the record when every agent was recorded at every step (each metric's accumulator fed
    the record); otherwise (``recording`` in the scenario) the same accumulators as the run fed
    them at every step.
    """
    if not result.complete:
        if result.online is None:
            raise ValueError("this result recorded only part of the run and carries no on-the-fly metrics")
        return result.online
    return evaluate_record(result)


def study_columns(values: Summary | dict) -> dict:
    """The columns of a study's table (compare, degrade) for one run: every registered metric's ``columns``."""
    values = values.to_dict() if isinstance(values, Summary) else values
    out: dict = {}
    for _, metric in METRICS.items():
        out.update(metric.columns(values))
    return out


def table_rows(values: Summary | dict) -> list[tuple[str, object, bool]]:
    """The rows ``swarmfield run`` prints: (label, value, per-agent) in the registry's order."""
    values = values.to_dict() if isinstance(values, Summary) else values
    rows = []
    for _, metric in METRICS.items():
        for key, label in metric.table.items():
            rows.append((label, values[key], key in metric.per_agent))
    return rows


def per_agent_keys() -> frozenset[str]:
    """The keys of every registered metric that hold one value per agent."""
    return frozenset().union(*(metric.per_agent for _, metric in METRICS.items()))


def split_per_agent(values: Summary | dict) -> tuple[dict, dict]:
    """(the run's scalars and lists of pairs, the per-agent arrays) of a summary, in its key order."""
    values = values.to_dict() if isinstance(values, Summary) else values
    keys = per_agent_keys()
    return {k: v for k, v in values.items() if k not in keys}, {k: v for k, v in values.items() if k in keys}


def scalar_types() -> dict[str, str]:
    """Every registered metric's scalar keys (those of ``run --json`` that are not lists, mappings or
    per-agent arrays), in the registry's order, each with its type: ``bool``, ``int`` or ``float``.

    The columns of a study's dataset (:mod:`swarmfield.studies.dataset`); any of them may be None.
    """
    out: dict[str, str] = {}
    for _, metric in METRICS.items():
        for key in metric.keys:
            if key in metric.per_agent or key in metric.structured:
                continue
            out[key] = "bool" if key in metric.flags else "int" if key in metric.counts else "float"
    return out


def scalars(values: Summary | dict) -> dict:
    """The scalar values of a summary (:func:`scalar_types`), by key."""
    values = values.to_dict() if isinstance(values, Summary) else values
    return {k: values[k] for k in scalar_types()}

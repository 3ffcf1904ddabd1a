"""The contract of a metric, the context it is built with, and :class:`Summary`.

A metric is a class registered in :data:`swarmfield.registry.METRICS`. Its contract:

1. ``keys``: the names of the values it reports (the JSON keys of ``run --json``).
2. ``__init__(ctx)``: a fresh accumulator for the run described by a :class:`MetricContext`.
3. ``update(samples)``: fold in a block of consecutive :class:`~swarmfield.metrics.sample.Samples`
   (one sample at a time during a run, or a whole record at once). Blocks arrive in order.
4. ``result(b, ids) -> dict``: the values of swarm ``b``, agents in their own order (``ids`` maps
   the engine's internal index to the agent).
5. ``permute(perm)`` (optional): the engine reordered its agents (new internal k is old perm[k]).
6. ``table`` (optional): key -> label of the rows ``swarmfield run`` prints (``per_agent`` keys as
   min, mean and max); ``columns(values) -> dict``: the columns of a study's table (compare,
   degrade) from the run's values; by default the scalar keys as they are.
7. ``quantities`` (optional): key -> (name, SI unit) of its scalar keys, what a figure over a
   study writes on its axis (``("least pairwise distance", "m")``); a key without one reads
   "unit not known".

So a metric is defined once: the value of a whole record is the accumulator fed the record
(:func:`evaluate_record`), and a partially recorded run feeds the same accumulator every step.
:func:`swarmfield.testing.check_metric` holds a metric to this (fed sample by sample, on the fly and
whole, the same values).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from swarmfield.metrics.sample import Samples
from swarmfield.registry import LAWS, METRICS
from swarmfield.sensing.obstacles import ObstacleGeometry

__all__ = [
    "Metric",
    "MetricContext",
    "Summary",
    "MetricSet",
    "evaluate_record",
    "context_of_record",
    "restore_order",
    "lyapunov_applies",
]


@dataclass(frozen=True)
class MetricContext:
    """What a metric knows of the run before the first sample.

    Attributes
    ----------
    B, N : swarms and agents per swarm.
    dt : the step, s; eps : the convergence tolerance, m^2/s^2.
    targets : (K, 3) or (K, N, 3) target velocities (NaN for waypoints); scenario : the scenario
        (None for a bare record); plan : the formation plan or None.
    obstacles : (M, 3); geometry : shaped obstacles (:class:`~swarmfield.sensing.obstacles.ObstacleGeometry`) or None.
    lyapunov : whether V_i exists and Eq. 2.15 applies (:func:`~swarmfield.metrics.lyapunov.lyapunov_applies`).
    """

    B: int
    N: int
    dt: float
    eps: float
    targets: np.ndarray
    scenario: Any
    plan: Any
    obstacles: np.ndarray
    geometry: Any
    lyapunov: bool


def lyapunov_applies(scenario) -> bool:
    """Whether V_i (Eq. 2.44) exists and Eq. 2.15 applies: a law that declares ``has_lyapunov`` (the
    thesis's) on its own plant
    (point masses in still air, with perfect sensing; a vehicle model, the wind or sensing
    errors change the system it was derived for)."""
    return (
        LAWS.get(scenario.controller.law, "controller.law").has_lyapunov
        and scenario.point_masses_in_still_air
        and scenario.sensing is None
        and not scenario.faults
        and not scenario.has_waypoints
        and not scenario.shaped_obstacles
    )


def restore_order(arr: np.ndarray, ids: np.ndarray | None) -> np.ndarray:
    """A per-agent array in the engine's internal order put back in agent order."""
    if ids is None:
        return arr
    out = np.empty_like(arr)
    out[ids] = arr
    return out


class Metric:
    """Base of the metrics (see the module docstring for the contract)."""

    keys: ClassVar[tuple[str, ...]] = ()
    table: ClassVar[dict[str, str]] = {}
    quantities: ClassVar[dict[str, tuple[str, str]]] = {}
    per_agent: ClassVar[frozenset[str]] = frozenset()
    #: Keys whose value is a list or a mapping (pairs, responses): not a column of a study's dataset.
    structured: ClassVar[frozenset[str]] = frozenset()
    #: Scalar keys that are booleans, and those that are integers; every other scalar is a float
    #: (or None): the types of a study dataset's columns (:func:`~swarmfield.metrics.summary.scalar_types`).
    flags: ClassVar[frozenset[str]] = frozenset()
    counts: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, ctx: MetricContext):
        self.ctx = ctx

    def update(self, samples: Samples) -> None:
        raise NotImplementedError

    def result(self, b: int, ids: np.ndarray | None = None) -> dict:
        raise NotImplementedError

    def permute(self, perm: np.ndarray) -> None:
        """Per-agent state follows the engine's reordering; the default keeps none."""

    @classmethod
    def columns(cls, values: dict) -> dict:
        """The columns of a study's table from the run's values: the scalar keys by default."""
        return {k: values[k] for k in cls.keys if k not in cls.per_agent and not isinstance(values[k], (list, dict))}


class Summary:
    """The values of every registered metric for one run; attribute access by key, JSON by :meth:`to_dict`."""

    def __init__(self, values: dict):
        object.__setattr__(self, "_values", dict(values))

    def __getattr__(self, key: str):
        try:
            return self._values[key]
        except KeyError:
            raise AttributeError(key) from None

    def __setattr__(self, key, value):
        raise AttributeError("a Summary is read-only")

    def __eq__(self, other) -> bool:
        return isinstance(other, Summary) and self._values == other._values

    def __repr__(self) -> str:
        return f"Summary({self._values!r})"

    def to_dict(self) -> dict:
        """Key -> value, in the registry's order (the JSON of ``run --json``)."""
        return dict(self._values)


#: The on-the-fly metrics take the samples of a run in blocks of up to this many agent-samples
#: (B x N x samples): a few samples at once for small swarms, one at a time for large ones.
BLOCK_AGENT_SAMPLES = 1 << 17

#: ... and of at most this many samples: each held sample costs a few kilobytes whatever N (its
#: arrays and their headers), so a block of 2^16 samples of two agents held 320 MB.
BLOCK_SAMPLES = 512


class MetricSet:
    """Every registered metric (or the named ones) as one observer: what a run keeps on the fly.

    Samples handed one at a time are passed on in blocks (:data:`BLOCK_AGENT_SAMPLES`,
    :data:`BLOCK_SAMPLES`), so what is held is bounded whatever the number of steps: each metric
    takes blocks, and a block of many small samples costs about what one costs.
    """

    def __init__(self, ctx: MetricContext, names: list[str] | None = None):
        self.ctx = ctx
        chosen = [(n, m) for n, m in METRICS.items() if names is None or n in names]
        self.metrics = [m(ctx) for _, m in chosen]
        self.block = max(1, min(BLOCK_SAMPLES, BLOCK_AGENT_SAMPLES // max(ctx.B * ctx.N, 1)))
        self.pending: list[Samples] = []
        self.held = 0  # samples in ``pending``

    def update(self, samples: Samples) -> None:
        self.pending.append(samples)
        self.held += samples.S
        if self.held >= self.block:
            self.flush()

    def flush(self) -> None:
        """Pass the samples held back on to every metric, as one block."""
        if not self.pending:
            return
        block = self.pending[0] if len(self.pending) == 1 else Samples.concat(self.pending)
        self.pending, self.held = [], 0
        for m in self.metrics:
            m.update(block)

    def permute(self, perm: np.ndarray) -> None:
        self.flush()  # the samples held back are in the old order
        for m in self.metrics:
            m.permute(perm)

    def summary(self, b: int, ids: np.ndarray | None = None) -> Summary:
        self.flush()
        values: dict = {}
        for m in self.metrics:
            values.update(m.result(b, ids))
        return Summary(values)


def context_of_record(result) -> MetricContext:
    """The :class:`MetricContext` of a finished result (one swarm)."""
    scn = result.scenario
    from_scenario = scn is not None
    geometry = ObstacleGeometry.of(scn.obstacles) if from_scenario and scn.shaped_obstacles else None
    return MetricContext(
        B=1,
        N=result.n_agents,
        dt=result.dt,
        eps=result.convergence_tolerance,
        targets=result.targets,
        scenario=scn,
        plan=getattr(result, "formation", None),
        obstacles=result.obstacles,
        geometry=geometry,
        lyapunov=from_scenario and lyapunov_applies(scn),
    )


def evaluate_record(result, names: list[str] | None = None) -> Summary:
    """The named registered metrics (default: all) of a whole record, each its accumulator fed the
    record as one block."""
    metrics = MetricSet(context_of_record(result), names)
    metrics.update(Samples.of_record(result))
    return metrics.summary(0)

"""The study file: a base scenario, axes over its keys, and what ``sweep``, ``tune`` and ``falsify`` do.

A study is YAML validated strictly, as a scenario is (unknown keys are errors, types are not
coerced). The minimal form::

    scenario: case1                 # a built-in name or a scenario file (relative to the study)
    seed: 7
    axes:                           # crossed unless zipped
      swarm.formation.ring.radius: {grid: "7.5:8.6:0.1"}
      swarm.formation.ring.speed: {values: [8.0, 10.0, 12.0]}

Every key named anywhere (``set``, ``axes``, ``tune.parameters``, ``falsify.space``) must be a key
of the scenario schema (:func:`~swarmfield.scenario.keys.check_scenario_key`), every metric a scalar metric of ``run --json``
(:func:`~swarmfield.metrics.summary.scalar_types`); the whole file is checked before anything runs
or is written (:func:`load_study`). docs/studies.md is the user's reference.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, StrictBool, StrictFloat, StrictInt, StrictStr, ValidationError, model_validator

from swarmfield.config.types import StrictModel
from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import scalar_types
from swarmfield.scenario.keys import check_scenario_key
from swarmfield.scenario.load import builtin_names, parse_yaml
from swarmfield.scenario.messages import from_validation_error
from swarmfield.scenario.safe_yaml import not_regular, read_text_bounded
from swarmfield.studies.axes import axis_values, check_value  # the axes' own checks and their values'
from swarmfield.studies.constraints import parse_constraint
from swarmfield.studies.stl import parse_stl

#: At most this many runs in one study: a sweep's runs, a tune's trials, a falsify budget.
MAX_RUNS = 5_000_000

__all__ = [
    "MAX_RUNS",
    "Axis",
    "Perturbation",
    "Perturb",
    "Parameter",
    "Objective",
    "TuneSpec",
    "FalsifySpec",
    "Study",
    "load_study",
    "builtin_studies",
]

Number = StrictFloat | StrictInt
Pair = Annotated[list[Number], Field(min_length=2, max_length=2)]

#: The largest magnitude of a falsify.space bound: far beyond any gain, speed or error of a swarm,
#: and below where a scenario's arithmetic overflows (a range to 1e300 samples only overflow).
MAX_SPACE_BOUND = 1e6


class Axis(StrictModel):
    """One axis: exactly one of ``grid`` (``START:STOP:STEP``, STOP included when on the grid),
    ``values`` (a list), ``log`` (``START:STOP:COUNT``, geometric), or a seeded random sample of
    ``samples`` values: ``uniform: [low, high]``, ``normal: [mean, sd]``, ``integers: [low, high]``
    (both included)."""

    grid: StrictStr | None = None
    values: Annotated[list[Any], Field(min_length=1)] | None = None
    log: StrictStr | None = None
    uniform: Pair | None = None
    normal: Pair | None = None
    integers: Annotated[list[StrictInt], Field(min_length=2, max_length=2)] | None = None
    samples: Annotated[StrictInt, Field(ge=1)] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> Axis:
        given = [k for k in ("grid", "values", "log", "uniform", "normal", "integers") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of grid, values, log, uniform, normal, integers")
        random = given[0] in ("uniform", "normal", "integers")
        if random and self.samples is None:
            raise ValueError(f"{given[0]} needs samples: how many values to draw")
        if not random and self.samples is not None:
            raise ValueError(f"samples applies to uniform, normal and integers, not to {given[0]}")
        return self

    @property
    def kind(self) -> str:
        return next(
            k for k in ("grid", "values", "log", "uniform", "normal", "integers") if getattr(self, k) is not None
        )


class Perturbation(StrictModel):
    """Each agent's offset drawn uniformly in a ``box`` (each component within +-box) or a ``ball``
    (of that radius); m for positions, m/s for velocities."""

    box: Annotated[float, Field(gt=0)] | None = None
    ball: Annotated[float, Field(gt=0)] | None = None

    @model_validator(mode="after")
    def _one(self) -> Perturbation:
        if (self.box is None) == (self.ball is None):
            raise ValueError("give one of box and ball")
        return self

    @property
    def size(self) -> float:
        return float(self.box if self.box is not None else self.ball)


class Perturb(StrictModel):
    """Every agent's start perturbed, independently per run (drawn from the run's seed).

    ``dims``: the components perturbed, 2 (x, y) or 3; ``auto`` takes 2 when the scenario is planar
    (every start position, velocity and target has z = 0) and 3 otherwise.
    """

    position: Perturbation | None = None
    velocity: Perturbation | None = None
    dims: Literal[2, 3, "auto"] = "auto"

    @model_validator(mode="after")
    def _some(self) -> Perturb:
        if self.position is None and self.velocity is None:
            raise ValueError("give position, velocity or both")
        return self


class Parameter(StrictModel):
    """A tuned parameter: a ``range`` [low, high], searched on a log scale with ``log``, over
    integers with ``integer``; or a list of ``choices``."""

    range: Pair | None = None
    log: StrictBool = False
    integer: StrictBool = False
    choices: Annotated[list[Any], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _check(self) -> Parameter:
        if (self.range is None) == (self.choices is None):
            raise ValueError("give one of range and choices")
        if self.range is not None:
            lo, hi = self.range
            if not lo < hi:
                raise ValueError(f"range must be [low, high] with low < high, got {self.range}")
            if self.log and lo <= 0:
                raise ValueError("a log range must be positive")
        elif self.log or self.integer:
            raise ValueError("log and integer apply to a range, not to choices")
        return self


class Objective(StrictModel):
    """A metric to minimise or maximise, aggregated over the study's runs (``mean``, ``worst``, or a
    ``quantile`` q: the q-quantile of the values for a minimised metric, the (1-q)-quantile for a
    maximised one, so that q = 0.9 is a near-worst case either way)."""

    metric: StrictStr
    direction: Literal["minimize", "maximize"] = "minimize"
    aggregate: Literal["mean", "worst", "quantile"] = "mean"
    quantile: Annotated[float, Field(gt=0, lt=1)] | None = None

    @model_validator(mode="after")
    def _q(self) -> Objective:
        if (self.aggregate == "quantile") != (self.quantile is not None):
            raise ValueError("aggregate: quantile needs quantile: q (and quantile needs aggregate: quantile)")
        return self


class TuneSpec(StrictModel):
    """``swarmfield tune``: parameters, objectives, constraints, trials, sampler and storage."""

    parameters: Annotated[dict[str, Parameter], Field(min_length=1)]
    objective: Objective | Annotated[list[Objective], Field(min_length=1)]
    constraints: list[StrictStr] = []
    trials: Annotated[StrictInt, Field(ge=1, le=MAX_RUNS)] = 50  # runs, as a sweep's are capped
    sampler: Literal["auto", "tpe", "cmaes", "random", "nsga2"] = "auto"
    storage: StrictStr | None = None
    study_name: StrictStr | None = None

    @property
    def objectives(self) -> list[Objective]:
        return self.objective if isinstance(self.objective, list) else [self.objective]


class FalsifySpec(StrictModel):
    """``swarmfield falsify``: the search space (``space``: scenario keys with ranges, beside the
    study's ``perturb`` of the start), the robustness (the default safety margin, or ``stl``),
    the budget in runs, and the optimiser's settings."""

    space: dict[str, Annotated[Pair, Field()]] = {}
    stl: StrictStr | None = None
    budget: Annotated[StrictInt, Field(ge=4, le=MAX_RUNS)] = 400  # runs, as a sweep's are capped
    restarts: Annotated[StrictInt, Field(ge=0)] = 2
    popsize: Annotated[StrictInt, Field(ge=2)] | None = None
    sigma0: Annotated[float, Field(gt=0, le=1)] = 0.3
    baseline: StrictBool = True


class Study(StrictModel):
    """A study file (see the module doc and docs/studies.md)."""

    scenario: StrictStr
    name: StrictStr | None = None
    description: StrictStr | None = None
    set: dict[str, Any] = {}
    seed: Annotated[StrictInt, Field(ge=0)] = 0
    axes: dict[str, Axis] = {}
    zip: list[Annotated[list[StrictStr], Field(min_length=2)]] = []
    repeat: Annotated[StrictInt, Field(ge=1)] = 1
    perturb: Perturb | None = None
    batch: Annotated[StrictInt, Field(ge=1, le=4096)] | None = None
    tune: TuneSpec | None = None
    falsify: FalsifySpec | None = None


def _check_overlaps(study: Study) -> None:
    """Refuse two places that set one value: the same key twice (``set`` and an axis, a tuned
    parameter and an axis, ...), or a key and one inside it (``targets.0`` and ``targets.0.velocity``).

    One exception, which is not ambiguous: a ``set`` value may hold a key that an axis, a tuned
    parameter or a searched dimension varies (``set: {swarm.velocities: ...}`` with
    ``swarm.velocities.0.0`` searched), because ``set`` is the base every run starts from and the
    varied value replaces one item inside it."""
    named: list[tuple[str, str, str]] = [("set", k, f"set.{k}") for k in study.set]
    named += [("axes", k, f"axes.{k}") for k in study.axes]
    if study.tune is not None:
        named += [("tune.parameters", k, f"tune.parameters.{k}") for k in study.tune.parameters]
    if study.falsify is not None:
        named += [("falsify.space", k, f"falsify.space.{k}") for k in study.falsify.space]
    for i, (_, key, label) in enumerate(named):
        for where, other, other_label in named[:i]:
            if key == other:
                if where == "axes":
                    raise ScenarioError(label, "is also an axis of the study; give it in one place")
                raise ScenarioError(label, f"is also {other_label}; give it in one place")
            inner, outer = (key, other) if len(key) > len(other) else (other, key)
            set_holds_it = (where == "set") != (named[i][0] == "set") and outer == (
                key if named[i][0] == "set" else other
            )
            if inner.startswith(outer + ".") and not set_holds_it:
                raise ScenarioError(label, f"overlaps {other_label} ({outer!r} holds {inner!r}); give it in one place")


def _check_metric(name: str, label: str) -> None:
    known = scalar_types()
    if name not in known:
        raise ScenarioError(label, f"unknown metric {name!r} (scalar metrics: {', '.join(known)})")


def load_study(source: str | Path) -> tuple[Study, Path]:
    """Read and check a study file; returns the study and the folder its relative paths start from.

    Raises :class:`ScenarioError` (one line, the field and the problem) for anything wrong: the YAML,
    an unknown key, an empty axis, a key that is not in the scenario schema, a zip of unknown or
    unequal axes, an objective or constraint on an unknown metric.
    """
    path = Path(source)
    what = not_regular(path)
    if what is not None:  # a folder, /dev/zero, a fifo: not a file to read whole
        raise ScenarioError("study", f"{str(source)!r} is {what}, not a study file: give a study file (.yaml)")
    if not path.is_file():
        if str(source) in builtin_studies():
            path = Path(str(resources.files("swarmfield.studies") / "builtin" / f"{source}.yaml"))
        else:
            raise ScenarioError(
                "study",
                f"no such study file or built-in study {str(source)!r} (built-ins: {', '.join(builtin_studies())})",
            )
    data = parse_yaml(read_text_bounded(path), "study")
    try:
        study = Study.model_validate(data)
    except ValidationError as err:
        raise from_validation_error(err) from None
    folder = path.resolve().parent
    check_study(study, folder)
    return study, folder


def builtin_studies() -> list[str]:
    """Names of the study files shipped in the package (``swarmfield falsify case1-falsify``)."""
    folder = resources.files("swarmfield.studies") / "builtin"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def scenario_source(study: Study, folder: Path) -> str:
    """The study's base scenario: a built-in name, or its file's path (relative to the study file)."""
    candidate = folder / study.scenario
    if candidate.is_file():
        return str(candidate)
    if study.scenario in builtin_names():
        return study.scenario
    raise ScenarioError("scenario", f"no such scenario file or built-in {study.scenario!r} (from {folder})")


def check_study(study: Study, folder: Path) -> None:
    """Every check of :func:`load_study` that needs more than the schema."""
    scenario_source(study, folder)
    for key, value in study.set.items():
        check_scenario_key(key, f"set.{key}")
        check_value(value, f"set.{key}")
    lengths = {}
    for key, axis in study.axes.items():
        check_scenario_key(key, f"axes.{key}")
        lengths[key] = len(axis_values(key, axis, study.seed))
    seen: set[str] = set()
    for g, group in enumerate(study.zip):
        for key in group:
            if key not in study.axes:
                raise ScenarioError(f"zip[{g}]", f"{key!r} is not one of the axes")
            if key in seen:
                raise ScenarioError(f"zip[{g}]", f"{key!r} is in two zip groups")
            seen.add(key)
        sizes = {lengths[k] for k in group}
        if len(sizes) > 1:
            raise ScenarioError(
                f"zip[{g}]", "zipped axes must have equal lengths: " + ", ".join(f"{k} has {lengths[k]}" for k in group)
            )
    if study.tune is not None:
        for key, parameter in study.tune.parameters.items():
            check_scenario_key(key, f"tune.parameters.{key}")
            if parameter.choices is not None:
                check_value(parameter.choices, f"tune.parameters.{key}.choices")
        for i, obj in enumerate(study.tune.objectives):
            _check_metric(obj.metric, "tune.objective" + (f"[{i}]" if isinstance(study.tune.objective, list) else ""))
        for i, text in enumerate(study.tune.constraints):
            parse_constraint(text, f"tune.constraints[{i}]")
        if study.tune.sampler == "cmaes" and len(study.tune.objectives) > 1:
            raise ScenarioError("tune.sampler", "cmaes optimises one objective; use nsga2 or tpe for several")
    if study.falsify is not None:
        for key, (lo, hi) in study.falsify.space.items():
            check_scenario_key(key, f"falsify.space.{key}")
            if not lo < hi:
                raise ScenarioError(f"falsify.space.{key}", f"must be [low, high] with low < high, got {[lo, hi]}")
            if not all(math.isfinite(v) and abs(v) <= MAX_SPACE_BOUND for v in (lo, hi)):
                raise ScenarioError(
                    f"falsify.space.{key}",
                    f"must lie within ±{MAX_SPACE_BOUND:g}, got {[lo, hi]}: a search over it samples nothing meaningful",
                )
        if not study.falsify.space and study.perturb is None:
            raise ScenarioError("falsify", "needs a search space: falsify.space, perturb, or both")
        if study.falsify.stl is not None:
            parse_stl(study.falsify.stl, "falsify.stl")
    _check_overlaps(study)

"""A study's runs: its points (axes crossed or zipped, repetitions), their seeds, scenarios and starts.

Each run is named by what it runs: ``run`` is a hash of the base scenario's fingerprint
(:func:`base_fingerprint`), the axis values and the repetition, and its seed derives from the study's seed and that name
(``numpy.random.SeedSequence`` with a spawn key from SHA-256, :func:`run_seed`). So a run is the
same run whatever else the study holds, whichever worker runs it and in whatever order: the
property that makes a study resumable and its dataset independent of the number of workers.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.errors import ScenarioError
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario, read_scenario_data, scenario_data
from swarmfield.scenario.overrides import apply_overrides
from swarmfield.studies.axes import axis_values, key_words
from swarmfield.studies.spec import MAX_RUNS, Axis, Study, scenario_source

__all__ = [
    "RunPoint",
    "fingerprint",
    "StudyPlan",
    "plan_study",
    "plan_over",
    "batchable_scenario",
    "materialize",
    "start_of",
    "run_seed",
    "run_id",
    "base_fingerprint",
    "START_ONLY",
]


#: Keys that change only a swarm's start (its positions and velocities), so that runs differing in
#: them alone can share one ``simulate_batch`` when nothing else reads them (:meth:`StudyPlan.batchable`).
START_ONLY = re.compile(
    r"^swarm\.(formation\.(groups\.\d+\.)?"
    r"(ring\.(radius|speed|center)|random\.(size|center|min_separation|velocity|velocity_noise)"
    r"|lattice\.(spacing|center|velocity))(\.\d+)?|positions(\.\d+)*|velocities(\.\d+)*)$"
)


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def base_fingerprint(scn: Scenario) -> str:
    """The SHA-256 of the base scenario's fully resolved config (every default filled in) as canonical
    JSON, but its ``seed``, which each run replaces with its own: two studies whose bases differ in a
    key no axis varies (another ``duration``) name their runs differently, so a fragment copied from
    one is never taken for the other's (:func:`~swarmfield.studies.dataset.verify_fragments`)."""
    data = {k: v for k, v in scenario_data(scn).items() if k != "seed"}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def run_id(params: dict, repeat: int, base: str) -> str:
    """The run's name: 16 hex digits of the SHA-256 of the base's fingerprint (:func:`base_fingerprint`),
    its parameters and its repetition."""
    text = _canonical({"base": base, "params": params, "repeat": repeat})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_seed(study_seed: int, run: str) -> int:
    """The run's seed (63 bits) from the study's seed and the run's name."""
    ss = np.random.SeedSequence(study_seed, spawn_key=key_words("run:" + run))
    lo, hi = (int(w) for w in ss.generate_state(2, np.uint32))
    return ((hi << 32) | lo) >> 1


@dataclass(frozen=True)
class RunPoint:
    """One run of a study: axis values (key -> value, in the axes' order), repetition, name, seed;
    ``offsets``: explicit (N, 3) position and velocity offsets of the start (a falsifier's point),
    instead of the study's seeded ``perturb``."""

    params: dict
    repeat: int
    run: str
    seed: int
    offsets: tuple | None = field(default=None, compare=False)


@dataclass
class StudyPlan:
    """A checked study, its base scenario (a raw mapping, ``set`` applied) and its runs in order."""

    study: Study
    folder: Path
    base: dict
    points: list[RunPoint]
    axis_keys: list[str]
    base_scenario: Scenario = field(repr=False, default=None)
    base_fingerprint: str = ""  # of base_scenario (:func:`base_fingerprint`), in every run's name

    @property
    def name(self) -> str:
        return self.study.name or self.base_scenario.name

    def scenario(self, point: RunPoint, extra: dict | None = None) -> Scenario:
        """The validated scenario of one run (``extra``: more key -> value, a tuning trial's)."""
        return materialize(self.base, point, extra)

    def batchable(self, extra: dict | None = None) -> bool:
        """Whether runs that differ only in :data:`START_ONLY` keys can share one batch.

        True for small swarms whose run draws nothing after the start (point masses in still air,
        perfect sensing; the seed then changes the start only) and whose targets assign no
        formation slots (the assignment reads the scenario's own start). A batch gives the same
        results as its runs one by one, bit for bit (tested).
        """
        scn = self.base_scenario if not extra else load_scenario(copy.deepcopy(self.base), values=extra)
        return batchable_scenario(scn)

    def group_key(self, point: RunPoint) -> str:
        """Runs with the same key can share a batch (when :meth:`batchable`)."""
        return _canonical({k: v for k, v in point.params.items() if not START_ONLY.match(k)})


#: Swarms of at most this many agents run in batches (many swarms per task); larger ones alone.
SMALL_SWARM = 256


def batchable_scenario(scn: Scenario) -> bool:
    """Whether runs of ``scn`` that differ only in their start can share a batch (see
    :meth:`StudyPlan.batchable`)."""
    return (
        scn.n_agents <= SMALL_SWARM
        and scn.point_masses_in_still_air
        and scn.sensing is None
        and not any(t.formation is not None for t in scn.targets)
    )


def materialize(base: dict, point: RunPoint, extra: dict | None = None) -> Scenario:
    """``base`` with the point's axis values, ``extra`` and the run's seed, validated."""
    values = {**point.params, **(extra or {})}
    data = apply_overrides(base, [], values)
    data["seed"] = point.seed
    return load_scenario(data)


def start_of(scn: Scenario, point: RunPoint, perturb) -> tuple[np.ndarray, np.ndarray]:
    """The run's start (N, 3) positions and velocities: the scenario's own (drawn from the run's seed
    as ``swarmfield run`` draws it), then the point's explicit ``offsets`` if it has them, else the
    study's ``perturb`` drawn from a stream of that seed."""
    arrays = build_swarm(scn, np.random.default_rng(scn.seed))
    x, v = arrays.positions.copy(), arrays.velocities.copy()
    if point.offsets is not None:
        return x + point.offsets[0], v + point.offsets[1]
    if perturb is None:
        return x, v
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(point.seed, spawn_key=key_words("perturb"))))
    dims = perturb_dims(scn, perturb)
    for arr, spec in ((x, perturb.position), (v, perturb.velocity)):
        if spec is not None:
            arr[:, :dims] += offsets(rng, len(arr), dims, spec)
    return x, v


def perturb_dims(scn: Scenario, perturb) -> int:
    """2 or 3: the components a perturbation changes (``perturb.dims``, ``auto`` from the scenario)."""
    if perturb.dims != "auto":
        return int(perturb.dims)
    arrays = build_swarm(scn, np.random.default_rng(scn.seed))
    targets = [t.velocity for t in scn.targets if t.velocity is not None]
    z = np.concatenate([arrays.positions[:, 2], arrays.velocities[:, 2], np.ravel(np.asarray(targets, float))[2::3]])
    return 2 if np.all(z == 0) else 3


def offsets(rng: np.random.Generator, n: int, dims: int, spec) -> np.ndarray:
    """(n, dims) offsets uniform in the box [-s, s]^dims or the ball of radius s."""
    if spec.box is not None:
        return rng.uniform(-spec.box, spec.box, (n, dims))
    direction = rng.standard_normal((n, dims))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return direction * spec.ball * rng.uniform(0.0, 1.0, (n, 1)) ** (1.0 / dims)


def _factors(study: Study, values: dict[str, list]) -> list[list[dict]]:
    """The crossed factors: each a list of {key: value} (an axis alone, or a zip group together)."""
    zipped = {k: g for g in study.zip for k in g}
    factors, done = [], set()
    for key in study.axes:
        if key in done:
            continue
        group = zipped.get(key, [key])
        done.update(group)
        factors.append([dict(zip(group, items)) for items in zip(*(values[k] for k in group))])
    return factors


def plan_over(scn: Scenario, axes: dict[str, list], seed: int = 0, repeat: int = 1) -> StudyPlan:
    """The study of ``scn`` over ``axes`` (key -> list of values), built in code: how the
    reproduction and ``rmin`` run their grids as studies."""
    study = Study(
        scenario=scn.name,
        seed=seed,
        repeat=repeat,
        axes={k: Axis(values=list(v)) for k, v in axes.items()},
    )
    return _expand(study, Path.cwd(), scenario_data(scn), scn)


def plan_study(study: Study, folder: Path) -> StudyPlan:
    """Every run of ``study``, in order (the first axis slowest, repetitions fastest).

    The same parameters twice (a value listed twice, an integer drawn twice) are one run: a run is
    its parameters, and its seed comes from them.
    """
    source = scenario_source(study, folder)
    base = read_scenario_data(source)
    if isinstance(base, dict) and "scenario" in base and base.keys() & {"axes", "set", "tune", "falsify", "perturb"}:
        raise ScenarioError(
            "scenario", f"{source} is a study file, not a scenario: name a scenario file or a built-in scenario"
        )
    base = apply_overrides(base, [], dict(study.set)) if study.set else base
    return _expand(study, folder, base, load_scenario(copy.deepcopy(base)))


def _expand(study: Study, folder: Path, base: dict, base_scenario: Scenario) -> StudyPlan:
    values = {key: axis_values(key, axis, study.seed) for key, axis in study.axes.items()}
    factors = _factors(study, values)
    total = int(np.prod([len(f) for f in factors], dtype=np.float64)) * study.repeat
    if total > MAX_RUNS:
        raise ScenarioError("axes", f"{total:,} runs is too many for one study (at most {MAX_RUNS:,})")
    base_fp = base_fingerprint(base_scenario)
    points, seen = [], set()
    for combo in itertools.product(*factors):
        params: dict = {}
        for part in combo:
            params.update(part)
        params = {k: params[k] for k in study.axes}  # the axes' order
        for r in range(study.repeat):
            name = run_id(params, r, base_fp)
            if name in seen:  # the same parameters twice (integers drawn twice, a value listed twice): one run
                continue
            seen.add(name)
            points.append(RunPoint(params=params, repeat=r, run=name, seed=run_seed(study.seed, name)))
    return StudyPlan(study, folder, base, points, list(study.axes), base_scenario, base_fp)


#: Keys of a study file that change none of its runs: how runs are grouped into tasks, the words
#: describing it, and how many trials a tune goes to (``--trials`` says the same). A study resumes
#: across them.
NOT_IN_FINGERPRINT = ("batch", "description", "tune.trials")


def fingerprint_fields(study: dict) -> dict:
    """A study's fields (its ``model_dump``) that :func:`fingerprint` hashes: a copy without the keys
    of :data:`NOT_IN_FINGERPRINT`."""
    study = copy.deepcopy(study)
    for key in NOT_IN_FINGERPRINT:
        *path, last = key.split(".")
        node = study
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(last, None)
    return study


def fingerprint(plan: StudyPlan) -> str:
    """What makes two invocations the same study: the study and its base scenario, as checked, less
    the keys that change no run (:data:`NOT_IN_FINGERPRINT`)."""
    study = fingerprint_fields(plan.study.model_dump(mode="json"))
    text = json.dumps({"study": study, "base": plan.base}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def differing_keys(held: dict, now: dict, prefix: str = "", most: int = 3) -> list[str]:
    """The dotted keys where two study records (``model_dump`` of a study) differ, at most ``most``."""
    out: list[str] = []
    for key in sorted(set(held) | set(now)):
        a, b = held.get(key), now.get(key)
        if a == b:
            continue
        name = f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            out += differing_keys(a, b, f"{name}.", most - len(out))
        else:
            out.append(name)
        if len(out) >= most:
            break
    return out[:most]

"""``swarmfield falsify``: the worst start (and gains, errors, wind) a controller can meet, by CMA-ES.

The search space is the study's ``perturb`` (every agent's start position and velocity offset, in
a box or a ball) and ``falsify.space`` (scenario keys with ranges), mapped to the unit cube. The
robustness minimised is, by default, the least over the samples of both margins
(``security_margin``: min_i d_i,nn - c_i; ``obstacle_margin``: clearance - b_i), negative exactly
when the run violates a distance; or the robustness of an STL specification (``falsify.stl``,
:mod:`swarmfield.studies.stl`). The optimiser is CMA-ES (``cma``) with bounds, restarted from
random points with a doubled population (IPOP) while the budget lasts; uniform random sampling
with the same budget runs beside it, as the baseline a falsifier must beat (the comparison that
psy-taliro, Breach and VerifAI report). Every run uses the study's seed, so the robustness is a
deterministic function of the point searched and the worst point is replayed exactly:
``counterexample.yaml`` gives its start as explicit positions and velocities (a formation of groups,
which a search cannot perturb, as itself). Every violating run is labelled: its start inside the
safety filter's stated assumptions (a violation there is a real break) or outside them, and why
(:mod:`swarmfield.safety.assumptions`; ``inside_assumptions`` and ``outside_because`` in
``evaluations.parquet``, the counts in ``falsify.json``), and so is each method's worst point
(``worst_start``, the file's header, the command's output).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmfield.errors import Interrupted, ScenarioError, one_line
from swarmfield.extras import require
from swarmfield.metrics.summary import scalar_types
from swarmfield.safety.assumptions import start_assumptions
from swarmfield.scenario.keys import integer_key
from swarmfield.scenario.load import load_scenario, scenario_data, scenario_to_yaml
from swarmfield.scenario.overrides import value_at
from swarmfield.studies.cluster import open_executor, stop_poll
from swarmfield.studies.execute import make_tasks, run_task
from swarmfield.studies.plan import RunPoint, StudyPlan, perturb_dims, plan_study, start_of
from swarmfield.studies.spec import MAX_RUNS, load_study
from swarmfield.studies.stl import check_time_bounds
from swarmfield.studies.sweep import NullProgress
from swarmfield.view.output import check_destination, locked_output, staged_directory
from swarmfield.view.plots import save

__all__ = ["FalsifyReport", "SearchSpace", "classify", "falsify", "margin_of"]


@dataclass
class SearchSpace:
    """The unit cube's coordinates: scenario keys first, then each agent's position and velocity offsets."""

    keys: list[str]
    lows: np.ndarray
    highs: np.ndarray
    n_agents: int
    dims: int
    position: object
    velocity: object
    integers: frozenset = frozenset()

    @property
    def size(self) -> int:
        per = self.dims * self.n_agents
        return len(self.keys) + per * ((self.position is not None) + (self.velocity is not None))

    def decode(self, z: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray]:
        """Point ``z`` in [0, 1]^size as (key -> value, position offsets (N, 3), velocity offsets (N, 3))."""
        z = np.clip(np.asarray(z, dtype=np.float64), 0.0, 1.0)
        k = len(self.keys)
        params = {}
        for key, lo, hi, zi in zip(self.keys, self.lows, self.highs, z[:k]):
            value = float(lo + zi * (hi - lo))
            params[key] = int(round(value)) if key in self.integers else value  # an integer key: the nearest
        offsets = []
        at = k
        for spec in (self.position, self.velocity):
            out = np.zeros((self.n_agents, 3))
            if spec is not None:
                u = 2.0 * z[at : at + self.n_agents * self.dims].reshape(self.n_agents, self.dims) - 1.0
                at += self.n_agents * self.dims
                if spec.box is not None:
                    out[:, : self.dims] = u * spec.box
                else:  # the cube onto the ball: points outside it pulled radially onto its surface
                    norm = np.linalg.norm(u, axis=1, keepdims=True)
                    out[:, : self.dims] = u / np.maximum(norm, 1.0) * spec.ball
            offsets.append(out)
        return params, offsets[0], offsets[1]

    def centre(self, scenario) -> np.ndarray:
        """The study's own point: each key at the scenario's value (clipped to its range; the middle of
        the range where the key has no single number, e.g. under an absent section), no offset."""
        z = np.full(self.size, 0.5)
        for i, key in enumerate(self.keys):
            try:
                value = float(value_at(scenario, key))
            except (AttributeError, IndexError, TypeError, ValueError):
                continue
            z[i] = float(np.clip((value - self.lows[i]) / (self.highs[i] - self.lows[i]), 0.0, 1.0))
        return z


@dataclass
class FalsifyReport:
    """What ``falsify`` found: per method the worst margin, its point, evaluations and violations."""

    out: str
    robustness: str
    budget: int
    nominal_margin: float | None
    cmaes: dict
    random: dict | None
    counterexample: str | None
    wall_s: float
    complete: bool = True

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def margin_of(values: dict) -> float | None:
    """The default robustness of one run: the least of its margins (m), between agents along the
    steps' chords (``swept_margin``, never above the sampled ``security_margin``) and to obstacles."""
    parts = [values.get("swept_margin"), values.get("security_margin"), values.get("obstacle_margin")]
    parts = [p for p in parts if p is not None]
    return min(parts) if parts else None


class _Evaluator:
    """Evaluates points of the unit cube on the executor and keeps every evaluation, in order.

    :meth:`submit` starts a set of points (a random baseline, while CMA-ES runs beside it);
    :meth:`collect` waits for them; calling the evaluator does both. Points are sent in tasks of
    at least :data:`MIN_TASK` (a small swarm's batch costs about the same for 1 run as for 16).
    """

    MIN_TASK = 16

    def __init__(self, executor, plan: StudyPlan, space: SearchSpace, stl: str | None, progress):
        self.executor, self.plan, self.space, self.stl, self.progress = executor, plan, space, stl, progress
        self.log: list[dict] = []
        self.pending = 0  # points submitted and not yet collected (their runs' names are numbered on)

    def submit(self, Z: np.ndarray, method: str, largest: int = 64) -> dict:
        """Start the points ``Z`` (M, size) as study runs with explicit start offsets; a handle for
        :meth:`collect`. Every run has the study's seed, so its robustness is a function of its point."""
        Z = np.atleast_2d(Z)
        start = len(self.log) + self.pending
        self.pending += len(Z)
        points = []
        for n, z in enumerate(Z):
            params, dx, dv = self.space.decode(z)
            points.append(RunPoint(params, 0, f"{method}-{start + n}", self.plan.study.seed, offsets=(dx, dv)))
        parts = max(1, min(-(-len(Z) // self.MIN_TASK), self.executor.workers, len(Z)))
        parts = max(parts, -(-len(Z) // largest))
        tasks = make_tasks(self.plan, points, per_task=-(-len(Z) // parts), stl=self.stl)
        handles = {self.executor.submit(run_task, t): n for n, t in enumerate(tasks)}
        return {"Z": Z, "points": points, "method": method, "handles": handles}

    def collect(self, batch: dict) -> np.ndarray:
        rows: dict[str, dict] = {}
        pending = set(batch["handles"])
        try:
            while pending:
                for handle, got in self.executor.wait_any(pending, stop_poll):
                    pending.discard(handle)
                    if isinstance(got, BaseException):
                        raise got
                    rows.update((r["run"], r) for r in got)
        finally:
            self.executor.cancel(pending)
        self.pending -= len(batch["points"])
        margins = []
        for z, point in zip(batch["Z"], batch["points"]):
            row = rows[point.run]
            rob = None if row["status"] != "ok" else row["robustness"] if self.stl else margin_of(row)
            dx, dv = point.offsets
            self.log.append(
                {
                    **row,
                    "method": batch["method"],
                    "z": z,
                    "params": point.params,
                    "dx": dx,
                    "dv": dv,
                    "robustness": rob,
                }
            )
            margins.append(np.nan if rob is None else rob)
        bad = sum(rows[p.run]["status"] != "ok" for p in batch["points"])
        self.progress.advance(len(batch["points"]) - bad, bad)
        return np.array(margins)

    def __call__(self, Z: np.ndarray, method: str) -> np.ndarray:
        return self.collect(self.submit(Z, method))


def _space(plan: StudyPlan) -> SearchSpace:
    spec, study = plan.study.falsify, plan.study
    if study.axes:
        raise ScenarioError("axes", "falsify searches falsify.space and perturb; give the axes to sweep instead")
    scn = plan.base_scenario
    groups = scn.swarm.formation is not None and scn.swarm.formation.groups is not None
    if study.perturb is not None and groups:
        raise ScenarioError(
            "perturb", "falsify writes its counterexample's start explicitly, which a formation with groups cannot hold"
        )
    keys = list(spec.space)
    for key in keys:  # a range searches numbers: a key holding text or a flag cannot take one
        try:
            held = value_at(scn, key)
        except (AttributeError, IndexError, KeyError, TypeError, ValueError):
            continue  # a key the scenario leaves unset: the scenario's checks say what is wrong
        if isinstance(held, (str, bool)) or (held is not None and not isinstance(held, (int, float))):
            raise ScenarioError(
                f"falsify.space.{key}",
                f"a range searches numbers, and {key} holds {type(held).__name__} ({held!r}): search a numeric key",
            )
    lows = np.array([float(spec.space[k][0]) for k in keys])
    highs = np.array([float(spec.space[k][1]) for k in keys])
    p = study.perturb
    dims = 3 if p is None else perturb_dims(scn, p)
    position, velocity = (None, None) if p is None else (p.position, p.velocity)
    integers = frozenset(k for k in keys if integer_key(k))
    return SearchSpace(keys, lows, highs, scn.n_agents, dims, position, velocity, integers)


def _cmaes(evaluate, space: SearchSpace, spec, seed: int, z0: np.ndarray, budget: int) -> None:
    import cma

    d = space.size
    popsize = spec.popsize or (4 + int(3 * math.log(max(d, 1))))
    left, restart = budget, 0
    rng = np.random.default_rng(seed)
    x0 = z0
    while left > 0 and restart <= spec.restarts:
        if d == 1:  # cma needs two coordinates: the one-dimensional search samples on a grid instead
            evaluate(np.linspace(0, 1, left)[:, None], "cmaes")
            return
        opts = {"bounds": [0.0, 1.0], "popsize": popsize, "seed": int(seed) + 1 + restart, "verbose": -9}
        es = cma.CMAEvolutionStrategy(list(x0), spec.sigma0, opts)
        while not es.stop() and left > 0:
            Z = np.array(es.ask())
            if len(Z) > left:  # the budget ends inside a generation: evaluated, not told
                evaluate(Z[:left], "cmaes")
                return
            m = evaluate(Z, "cmaes")
            finite = np.isfinite(m)
            worst = np.max(m[finite]) if finite.any() else 0.0
            es.tell(list(Z), list(np.where(finite, m, worst + 1.0)))  # a failed run ranks last
            left -= len(Z)
        restart += 1
        popsize *= 2  # IPOP: a larger population from a random point
        x0 = rng.uniform(0.0, 1.0, d)


def _measured(r: dict) -> bool:
    return r["robustness"] is not None and bool(np.isfinite(r["robustness"]))


def _summary(log: list[dict], method: str, start: bool = False) -> dict:
    """One method's evaluations: how many, failed, its worst point and whether it violates.

    ``start``: the study's own point (CMA-ES's start) counts as one of the method's points for the
    worst and the verdict (not in ``evaluations``), so that a search never reports a margin or a
    counterexample better than the point it started from."""
    mine = [r for r in log if r["method"] == method]
    ok = [r for r in mine if _measured(r)]
    first = next((r for r in mine if r["status"] != "ok" or not _measured(r)), None)
    why = None if first is None else (first.get("message") or "no robustness")
    pool = ok + ([r for r in log if r["method"] == "nominal" and _measured(r)] if start else [])
    if not pool:
        return {
            "evaluations": len(mine),
            "failed": len(mine),
            "worst_margin": None,
            "violation_found": False,
            "first_failure": why,
        }
    worst = min(range(len(pool)), key=lambda i: pool[i]["robustness"])
    viol = [i for i, r in enumerate(mine) if r["robustness"] is not None and r["robustness"] < 0]
    return {
        "evaluations": len(mine),
        "failed": len(mine) - len(ok),
        "first_failure": why,
        "worst_margin": float(pool[worst]["robustness"]),
        # the start is (one of) the worst: nothing the search found is worse (a tie counts as the start)
        "worst_is_start": any(r["method"] == "nominal" and r["robustness"] <= pool[worst]["robustness"] for r in pool),
        "violation_found": bool(viol) or pool[worst]["robustness"] < 0,
        "violations": len(viol),
        "first_violation_at": (viol[0] + 1) if viol else None,
        "worst_params": pool[worst]["params"],
        "_worst": pool[worst],
    }


def _start(plan: StudyPlan, entry: dict):
    """The scenario of one evaluation and its start (N, 3) positions and velocities."""
    point = RunPoint(entry["params"], 0, "counterexample", plan.study.seed, offsets=(entry["dx"], entry["dv"]))
    scn = plan.scenario(point)
    return scn, *start_of(scn, point, None)


def classify(plan: StudyPlan, entry: dict) -> dict:
    """Whether one evaluation's start was inside the safety filter's stated assumptions
    (:func:`~swarmfield.safety.assumptions.start_assumptions`): a violation from inside is a real
    break of the filter, one from outside is not (braking alone cannot save it)."""
    scn, x, v = _start(plan, entry)
    inside, why = start_assumptions(scn, x, v)
    return {"inside_assumptions": inside, "outside_because": why}


def counterexample_yaml(plan: StudyPlan, entry: dict, robustness: str, start: dict | None = None) -> str:
    """The replayable scenario of one evaluation: its keys set, its start written out whole
    (``start``: :func:`classify`'s verdict, written in the header)."""
    scn, x, v = _start(plan, entry)
    data = scenario_data(scn)
    swarm = data["swarm"]
    grouped = scn.swarm.formation is not None and scn.swarm.formation.groups is not None
    if not grouped:
        swarm.pop("formation", None)
        swarm.pop("start", None)
        swarm["positions"] = x.tolist()
        swarm["velocities"] = v.tolist()
    # else: per-group targets need their groups, and a search over groups has no start offsets
    # (_space refuses perturb there), so the formation with the searched keys set is the start
    replay = load_scenario(data)  # what `swarmfield run` will read: checked here
    head = [
        f"# A counterexample of swarmfield falsify: robustness {entry['robustness']!r} ({robustness}).",
        "# swarmfield run on this file reproduces it"
        + (" (the least of swept_margin and obstacle_margin in --json)." if robustness == "safety margin" else "."),
    ]
    if entry["params"]:
        head.append("# Searched keys: " + ", ".join(f"{k} = {v!r}" for k, v in entry["params"].items()))
    if start is not None:
        head.append(f"# Start inside the safety filter's stated assumptions: {start['inside_assumptions']}")
        head += [f"#   outside because {why}" for why in start["outside_because"]]
    return "\n".join(head) + "\n" + scenario_to_yaml(replay)


@locked_output("falsify")
def falsify(
    study_file: str | Path,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    budget: int | None = None,
    force: bool = False,
    progress=None,
) -> FalsifyReport:
    """Search a study's declared space for the least robustness (see the module doc).

    Writes to ``out`` (new or empty, or ``force``): ``falsify.json``, ``evaluations.parquet``,
    ``counterexample.yaml`` (CMA-ES's worst point), ``random_worst.yaml`` and ``search.png``.
    """
    plan = plan_study(*load_study(study_file))
    spec = plan.study.falsify
    if spec is None:
        raise ScenarioError("falsify", "the study has no falsify section")
    require("cma", "falsify")
    space = _space(plan)
    if spec.stl is not None:
        check_time_bounds(spec.stl, float(plan.base_scenario.duration))
    budget = spec.budget if budget is None else budget  # 0 is a request, not "the default"
    if budget < 4:
        raise ScenarioError("--budget", f"must be at least 4 runs, got {budget}")
    if budget > MAX_RUNS:
        raise ScenarioError("--budget", f"must be at most {MAX_RUNS:,} runs (as a sweep's), got {budget:,}")
    out = Path(out)
    check_destination(out, force)  # before the search, not after it
    robustness_name = "safety margin" if spec.stl is None else f"STL {spec.stl}"
    progress = progress or NullProgress()
    t0 = time.perf_counter()
    executor = open_executor(workers, scheduler)
    evaluate = _Evaluator(executor, plan, space, spec.stl, progress)
    try:
        progress.start(budget * (2 if spec.baseline else 1) + 1, 0)
        z0 = space.centre(plan.base_scenario)
        evaluate(z0[None], "nominal")
        own = evaluate.log[0]
        if not _measured(own):  # every point is judged beside it: a search from a point that fails says nothing
            why = own.get("message") or "no robustness"
            raise ScenarioError(
                "falsify",
                f"the study's own point fails ({one_line(str(why), 200)}); fix the study: nothing was searched",
            )
        baseline = None
        if spec.baseline:  # started first, so that it fills the workers CMA-ES's generations leave idle
            rng = np.random.default_rng([plan.study.seed, 0x52414E44])
            baseline = evaluate.submit(rng.uniform(0.0, 1.0, (budget, space.size)), "random")
        _cmaes(evaluate, space, spec, plan.study.seed, z0, budget)
        if baseline is not None:
            evaluate.collect(baseline)
    except KeyboardInterrupt as exc:
        executor.close()
        stop = Interrupted(getattr(exc, "signum", 2), kept=str(out))
        if evaluate.log:  # what was searched is kept, marked incomplete
            _write(out, force, plan, space, spec, evaluate.log, budget, robustness_name, t0, complete=False)
            stop.resume = (
                f"the {len(evaluate.log)} run{'s' if len(evaluate.log) != 1 else ''} done "
                f"{'are' if len(evaluate.log) != 1 else 'is'} kept in {out} (falsify.json: complete false); the search "
                "is deterministic, so run the same command with --force to search again to the full budget"
            )
        else:
            stop.resume = "nothing was written; run the same command again"
        raise stop from None
    finally:
        executor.close()
    return _write(out, force, plan, space, spec, evaluate.log, budget, robustness_name, t0, complete=True)


def _write(out, force, plan, space, spec, log, budget, robustness_name, t0, complete: bool) -> FalsifyReport:
    """The report and every file of a search (or of the part of it done, ``complete`` false)."""
    nominal = next((r["robustness"] for r in log if r["method"] == "nominal"), None)
    nominal = np.nan if nominal is None else nominal
    cm, rnd = _summary(log, "cmaes", start=True), (_summary(log, "random") if spec.baseline else None)
    # every violation labelled (its start inside the filter's assumptions or not), and each method's worst
    labels = _label_violations(plan, log)
    for method, got in (("cmaes", cm), ("random", rnd)):
        if got is None:
            continue
        if got.get("_worst") is not None:
            got["worst_start"] = labels.get(id(got["_worst"])) or classify(plan, got["_worst"])
        mine = [labels[id(r)] for r in log if r["method"] == method and id(r) in labels]
        got["violations_inside_assumptions"] = sum(x["inside_assumptions"] for x in mine)
        got["violations_outside_assumptions"] = len(mine) - got["violations_inside_assumptions"]
    report = FalsifyReport(
        out=str(out),
        robustness=robustness_name,
        budget=budget,
        nominal_margin=None if not np.isfinite(nominal) else float(nominal),
        cmaes={k: v for k, v in cm.items() if not k.startswith("_")},
        random=None if rnd is None else {k: v for k, v in rnd.items() if not k.startswith("_")},
        counterexample=None if cm.get("_worst") is None else str(out / "counterexample.yaml"),
        wall_s=time.perf_counter() - t0,
        complete=complete,
    )
    with staged_directory(out, force) as stage:  # whole or not at all
        if cm.get("_worst") is not None:
            text = counterexample_yaml(plan, cm["_worst"], robustness_name, cm["worst_start"])
            (stage / "counterexample.yaml").write_text(text)
        if rnd is not None and rnd.get("_worst") is not None:
            text = counterexample_yaml(plan, rnd["_worst"], robustness_name, rnd["worst_start"])
            (stage / "random_worst.yaml").write_text(text)
        (stage / "falsify.json").write_text(json.dumps(report.to_dict(), indent=1, default=float) + "\n")
        _write_log(stage / "evaluations.parquet", log, space, labels)
        _figure(stage / "search.png", log, robustness_name)
    return report


def _label_violations(plan: StudyPlan, log: list[dict]) -> dict[int, dict]:
    """:func:`classify` of every evaluation with a negative robustness (a counterexample), keyed by
    the entry's id: which of them are real breaks of the filter and which started outside its
    assumptions. A search of the unfiltered law labels each at once ("no safety filter")."""
    return {id(r): classify(plan, r) for r in log if r["robustness"] is not None and r["robustness"] < 0}


def _write_log(path: Path, log: list[dict], space: SearchSpace, labels: dict[int, dict] | None = None) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    labels = labels or {}
    cols = {
        "evaluation": list(range(len(log))),
        "method": [r["method"] for r in log],
        "robustness": [r["robustness"] for r in log],
        "status": [r["status"] for r in log],
        "message": [r["message"] for r in log],
        # null where the run kept every margin (no counterexample to label)
        "inside_assumptions": [labels[id(r)]["inside_assumptions"] if id(r) in labels else None for r in log],
        "outside_because": ["; ".join(labels[id(r)]["outside_because"]) if id(r) in labels else None for r in log],
    }
    for k in space.keys:
        cols[k] = [r["params"][k] for r in log]
    for k in scalar_types():
        cols[k] = [r.get(k) for r in log]
    cols["point"] = [list(map(float, r["z"])) for r in log]
    pq.write_table(pa.table(cols), path)


def _figure(path: Path, log: list[dict], robustness_name: str) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for method, colour in (("cmaes", "crimson"), ("random", "steelblue")):
        m = np.array([np.inf if r["robustness"] is None else r["robustness"] for r in log if r["method"] == method])
        if len(m):
            ax.plot(np.arange(1, len(m) + 1), np.minimum.accumulate(m), c=colour, label=f"{method}: least so far")
            ax.scatter(np.arange(1, len(m) + 1), m, s=4, c=colour, alpha=0.3)
    ax.axhline(0.0, c="k", lw=0.8, ls="--", label="violation below")
    ax.set_xlabel("runs")
    ax.set_ylabel(f"robustness ({robustness_name})")
    ax.legend(fontsize=8)
    ax.set_title("Falsification: CMA-ES against uniform random sampling, same budget")
    fig.tight_layout()
    save(fig, path)

"""``swarmfield tune``: gains that optimise a metric over a study's runs, under constraints (optuna).

Each trial sets the ``tune.parameters`` and runs every run of the study (its axes, repetitions and
perturbed starts: the set a gain must be good on), on the same executor as ``sweep``. The
objective is a metric aggregated over those runs (mean, worst case or a quantile); several
objectives give a Pareto front. Constraints (``min_distance >= security_distance``) go to the
sampler as optuna constraints (feasible when every run satisfies them), not as penalties, so the
best trial is the best *feasible* one. The optuna study lives in a database (SQLite in the output
folder by default, or any optuna storage URL): a killed tune resumes, re-running the trials that
were in flight, and several ``tune`` processes may share one storage.

Outputs in the folder: ``optuna.db``, ``trials.parquet``, ``best.yaml`` (a ready scenario with
the best feasible parameters), ``history.png`` and, with several objectives, ``pareto.png``
(:mod:`~swarmfield.studies.tune_output`). Where the study is kept: :mod:`~swarmfield.studies.tune_storage`;
trials a killed tune left running: :mod:`~swarmfield.studies.tune_orphans`.
"""

from __future__ import annotations

import copy
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmfield.errors import Interrupted, ScenarioError, SwarmfieldError, one_line
from swarmfield.extras import require
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.cluster import open_executor, stop_poll
from swarmfield.studies.constraints import parse_constraint
from swarmfield.studies.execute import make_tasks, run_task
from swarmfield.studies.plan import StudyPlan, fingerprint, plan_study
from swarmfield.studies.spec import MAX_RUNS, load_study
from swarmfield.studies.sweep import (
    NullProgress,
    _write_study_file,
    clear_study_files,
    prepare_folder,
)
from swarmfield.studies.tune_orphans import owner_tag, recover_orphans
from swarmfield.studies.tune_output import is_feasible, trial_dict, write_best, write_figures, write_trials
from swarmfield.studies.tune_storage import (
    check_resumable,
    file_storage,
    redact,
    redact_text,
    refuse_memory,
    sqlite_file,
)
from swarmfield.view.output import locked_output, make_folder

__all__ = ["TuneReport", "tune", "aggregate"]


@dataclass
class TuneReport:
    """What a tune found: the best feasible trial (or Pareto front), the baseline, where it is kept."""

    out: str
    storage: str
    study_name: str
    trials: int
    complete: int
    feasible: int
    best: dict | None
    pareto: list[dict]
    baseline: dict
    wall_s: float
    first_failure: str | None = None  # why the first failed trial failed (said when none completed)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def aggregate(values: list[float], direction: str, how: str, q: float | None) -> float:
    """The objective over a trial's runs: ``mean``, ``worst`` or the q-quantile toward the worst."""
    a = np.asarray(values, dtype=np.float64)
    if how == "mean":
        return float(a.mean())
    if how == "worst":
        return float(a.max() if direction == "minimize" else a.min())
    return float(np.quantile(a, q if direction == "minimize" else 1.0 - q))


def _distributions(spec):
    import optuna

    out = {}
    for key, p in spec.parameters.items():
        if p.choices is not None:
            out[key] = optuna.distributions.CategoricalDistribution(p.choices)
        elif p.integer:
            lo, hi = int(math.ceil(p.range[0])), int(math.floor(p.range[1]))
            if lo > hi:
                raise ScenarioError(f"tune.parameters.{key}.range", f"holds no integer: {p.range}")
            out[key] = optuna.distributions.IntDistribution(lo, hi, log=p.log)
        else:
            out[key] = optuna.distributions.FloatDistribution(float(p.range[0]), float(p.range[1]), log=p.log)
    return out


def _constraints_of(trial) -> list[float]:
    return trial.user_attrs.get("constraint_values", [1.0])


def _set_constraint_api() -> bool:
    """optuna 5 takes constraint values on the trial (``Trial.set_constraint``); before, a function."""
    import optuna

    return hasattr(optuna.trial.Trial, "set_constraint")


def _sampler(spec, seed: int):
    import optuna

    multi = len(spec.objectives) > 1
    constraints = _constraints_of if spec.constraints and not _set_constraint_api() else None
    name = spec.sampler if spec.sampler != "auto" else "tpe"
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, constraints_func=constraints, multivariate=True)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, constraints_func=constraints)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if spec.constraints:
        raise ScenarioError("tune.sampler", "optuna's cmaes sampler takes no constraints; use tpe or nsga2")
    if multi:  # pragma: no cover - refused by the study's checks
        raise ScenarioError("tune.sampler", "cmaes optimises one objective")
    return optuna.samplers.CmaEsSampler(seed=seed)


def _evaluate(plan: StudyPlan, spec, constraints, rows: list[dict], params: dict) -> dict:
    """Objective values, constraint values and counts of one trial's rows."""
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        return {"failed": f"{len(failed)} of {len(rows)} runs failed: {failed[0]['message']}"}
    values = []
    for obj in spec.objectives:
        column = [r[obj.metric] for r in rows]
        missing = sum(v is None for v in column)
        if missing:
            return {"failed": f"{obj.metric} has no value in {missing} of {len(rows)} runs"}
        values.append(aggregate([float(v) for v in column], obj.direction, obj.aggregate, obj.quantile))
    scn = load_scenario(copy.deepcopy(plan.base), values=params)
    cons = [max(c.violation(r, scn) for r in rows) for c in constraints]
    return {"values": values, "constraints": cons, "feasible": all(c <= 0 for c in cons), "runs": len(rows)}


@locked_output("tune")  # the whole command: a refusal comes before any check that reads the folder
def tune(
    study_file: str | Path,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    trials: int | None = None,
    storage: str | None = None,
    force: bool = False,
    progress=None,
) -> TuneReport:
    """Run ``tune`` for a study file (see the module doc); ``trials`` and ``storage`` override the file's.

    Raises :class:`ScenarioError` for a bad study, folder, storage or scheduler (nothing written), and
    :class:`~swarmfield.errors.Interrupted` on SIGINT/SIGTERM (finished trials kept in the storage).
    """
    plan = plan_study(*load_study(study_file))
    spec = plan.study.tune
    if spec is None:
        raise ScenarioError("tune", "the study has no tune section (parameters, objective)")
    optuna = require("optuna", "tune")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = Path(out)
    prepare_folder(out, plan, force, kind="tune")
    constraints = [parse_constraint(c, f"tune.constraints[{i}]") for i, c in enumerate(spec.constraints)]
    distributions = _distributions(spec)
    sampler = _sampler(spec, plan.study.seed)
    target = spec.trials if trials is None else trials  # 0 is a request, not "the default"
    if target < 1:
        raise ScenarioError("--trials", f"must be at least 1, got {target}")
    if target > MAX_RUNS:
        raise ScenarioError("--trials", f"must be at most {MAX_RUNS:,} (the runs a study may hold), got {target:,}")
    if storage is not None and not storage.strip():
        raise ScenarioError(
            "--storage", "is empty: give an optuna storage URL, or leave the option out for sqlite in --out"
        )
    label = "--storage" if storage else "tune.storage"  # where the URL came from, for every error about it
    refuse_memory(storage or spec.storage, label)
    url = storage or (None if spec.storage is None else file_storage(spec.storage, out))
    url = url or f"sqlite:///{(out / 'optuna.db').resolve()}"
    t0 = time.perf_counter()
    executor = open_executor(workers, scheduler)
    fresh = force or not out.exists() or not any(out.iterdir())
    made_folder = not out.exists()
    try:
        make_folder(out)  # the folder's lock (locked_output) is held from the start: no one wrote here since
        study, name, baseline = _start(
            optuna, out, force, url, plan, spec, sampler, constraints, executor, fresh, made_folder, label
        )
        _optimise(study, executor, plan, spec, constraints, distributions, target, progress or NullProgress())
        report = _report(study, plan, spec, out, url, name, baseline, time.perf_counter() - t0)
    finally:
        executor.close()
    return report


def _start(
    optuna, out: Path, force: bool, url: str, plan, spec, sampler, constraints, executor, fresh, made_folder, label
):
    """Open (or resume) the optuna study and its baseline: ``(study, name, baseline)``.

    A start that fails, or is stopped, before the baseline is stored leaves nothing behind: the
    folder is removed if this call made it (emptied if it was empty), and so is a SQLite database
    this call created elsewhere.
    """
    db = sqlite_file(url)
    made_db = db is not None and not db.exists() and out.resolve() not in db.resolve().parents
    try:
        if force and out.exists():
            clear_study_files(out)  # a study's own files only: prepare_folder refused anything else
        out.mkdir(parents=True, exist_ok=True)
        name = spec.study_name or f"{plan.name}-{fingerprint(plan)[:12]}"
        if not fresh:  # resuming: the storage must still hold what this folder's trials were kept in
            check_resumable(optuna, url, db, name, out, label)
        try:
            study = optuna.create_study(
                storage=redact(url),
                study_name=name,
                sampler=sampler,
                directions=[o.direction for o in spec.objectives],
                load_if_exists=True,
            )
        except Exception as exc:  # noqa: BLE001 - a storage URL optuna cannot open
            why = redact_text(one_line(str(exc), 300), url)
            raise ScenarioError(label, f"cannot open {redact(url)}: {type(exc).__name__}: {why}") from None
        _write_study_file(out, plan, "tune")
        recover_orphans(study)
        baseline = study.user_attrs.get("baseline")
        if baseline is None:  # the study's own scenario, for comparison (once; kept in the storage)
            rows = _rows(executor, plan, {})
            baseline = _evaluate(plan, spec, constraints, rows, {})
            study.set_user_attr("baseline", baseline)
    except BaseException:
        if fresh:
            _remove_start(out, made_folder, db if made_db else None)
        raise
    return study, name, baseline


def _remove_start(out: Path, folder: bool, db: Path | None) -> None:
    """What a failed first start wrote: the folder (or its contents) and a database made elsewhere."""
    import contextlib

    if folder:
        shutil.rmtree(out, ignore_errors=True)
    elif out.is_dir():
        for entry in out.iterdir():
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    entry.unlink()
    if db is not None:
        for path in (db, db.with_name(db.name + "-journal"), db.with_name(db.name + "-wal")):
            with contextlib.suppress(OSError):
                path.unlink()


def _failed_task(executor, result: BaseException) -> SwarmfieldError:
    """A task that could not run (a worker died): one line, and how to go on."""
    return SwarmfieldError(
        f"a task could not run on {executor.description} ({type(result).__name__}: {one_line(str(result), 200)}); "
        "the finished trials are kept in the study's storage: run the same command again to go on"
    )


def _rows(executor, plan, params) -> list[dict]:
    rows = []
    for _, result in executor.run(run_task, make_tasks(plan, plan.points, params), stop_poll):
        if isinstance(result, BaseException):
            raise _failed_task(executor, result)
        rows.extend(result)
    return rows


def _finished(study) -> int:
    """Trials that ran to the end (complete, or failed for a reason of their own, not a stop)."""
    from optuna.trial import TrialState

    ended = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED))
    return sum(not t.user_attrs.get("interrupted") for t in ended)


def _optimise(study, executor, plan, spec, constraints, distributions, target, progress) -> None:
    from optuna.trial import TrialState

    parallel = executor.workers
    done = _finished(study)
    progress.start(target, min(done, target))
    flight: dict = {}  # trial number -> [trial, pending handles, rows]
    owner_of: dict = {}  # handle -> trial number
    try:
        while done + len(flight) < target or flight:
            while done + len(flight) < target and len(flight) < parallel:
                trial = study.ask(distributions)
                trial.set_user_attr("owner", owner_tag())
                handles = {executor.submit(run_task, t) for t in make_tasks(plan, plan.points, dict(trial.params))}
                flight[trial.number] = [trial, handles, []]
                for h in handles:
                    owner_of[h] = trial.number
            pending = set().union(*(f[1] for f in flight.values()))
            for handle, result in executor.wait_any(pending, stop_poll):
                number = owner_of.pop(handle)
                entry = flight[number]
                entry[1].discard(handle)
                if isinstance(result, BaseException):
                    raise _failed_task(executor, result)
                entry[2].extend(result)
                if entry[1]:
                    continue
                trial, _, rows = flight.pop(number)
                got = _evaluate(plan, spec, constraints, rows, dict(trial.params))
                if "failed" in got:
                    trial.set_user_attr("failed", got["failed"])
                    trial.set_user_attr("constraint_values", [1.0] * max(1, len(constraints)))
                    if _set_constraint_api():
                        for text in spec.constraints:
                            trial.set_constraint(text, 1.0)
                    study.tell(trial, state=TrialState.FAIL)
                else:
                    trial.set_user_attr("constraint_values", got["constraints"] or [0.0])
                    if _set_constraint_api():
                        for text, value in zip(spec.constraints, got["constraints"]):
                            trial.set_constraint(text, float(value))
                    trial.set_user_attr("runs", got["runs"])
                    study.tell(trial, got["values"])
                done = _finished(study)
                progress.advance(1 if "failed" not in got else 0, 0 if "failed" not in got else 1)
    except KeyboardInterrupt as exc:
        executor.cancel({h for f in flight.values() for h in f[1]})
        for trial, _, _ in flight.values():  # not run to the end: failed now, queued again on resume
            trial.set_user_attr("interrupted", True)
            study.tell(trial, state=TrialState.FAIL)
            study.enqueue_trial(dict(trial.params), user_attrs={"retry_of": trial.number})
        stop = Interrupted(getattr(exc, "signum", 2))
        stop.resume = (
            f"{_finished(study)} of {target} trials are kept in the study's storage; "
            "run the same command again to go on (the trials in flight are run again)"
        )
        raise stop from None


def _report(study, plan, spec, out: Path, url: str, name: str, baseline: dict, wall_s: float) -> TuneReport:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    feasible = [t for t in complete if is_feasible(t)]
    write_trials(out / "trials.parquet", trials, spec)
    pareto = []
    candidates = feasible  # one objective: the best feasible trial
    if len(spec.objectives) > 1 and feasible:  # several: the feasible Pareto front, its best on the first
        candidates = sorted((t for t in study.best_trials if is_feasible(t)), key=lambda t: t.number)
        pareto = [trial_dict(t, spec) for t in candidates]
    sign = 1.0 if spec.objectives[0].direction == "minimize" else -1.0
    top = min(candidates, key=lambda t: (sign * t.values[0], t.number)) if candidates else None
    best = None if top is None else trial_dict(top, spec)
    if best is not None:
        write_best(out / "best.yaml", plan, spec, best, baseline)
    write_figures(out, complete, spec, baseline)
    return TuneReport(
        out=str(out),
        storage=redact(url),
        study_name=name,
        trials=len(trials),
        complete=len(complete),
        feasible=len(feasible),
        best=best,
        pareto=pareto,
        baseline=baseline,
        wall_s=wall_s,
        first_failure=next((t.user_attrs["failed"] for t in trials if "failed" in t.user_attrs), None),
    )

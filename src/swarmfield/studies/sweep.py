"""``swarmfield sweep``: every run of a study, in parallel, to a resumable Parquet dataset.

The driver plans the runs (:mod:`~swarmfield.studies.plan`), leaves out those the dataset already
holds, splits the rest into tasks (:func:`~swarmfield.studies.execute.make_tasks`), hands them to
the executor (:mod:`~swarmfield.studies.cluster`) and writes each finished task's rows as one
fragment (:mod:`~swarmfield.studies.dataset`). Killed at any point, it has lost at most the tasks
in flight; the same command then runs only what is missing, and a finished study rerun does
nothing. The rows do not depend on the workers, the scheduler or the order.
"""

from __future__ import annotations

import fnmatch
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from swarmfield.errors import Interrupted, ScenarioError, SwarmfieldError, one_line
from swarmfield.studies.cluster import open_executor, stop_poll
from swarmfield.studies.dataset import (
    STUDY_FILE,
    fragments,
    is_study_fragment,
    read_study_file,
    schema,
    value_kind,
    verify_fragments,
    write_fragment,
)
from swarmfield.studies.execute import make_tasks, run_task
from swarmfield.studies.plan import RunPoint, StudyPlan, differing_keys, fingerprint, fingerprint_fields, plan_study
from swarmfield.studies.spec import Study, load_study
from swarmfield.version import __version__
from swarmfield.view.manifest import foreign_files
from swarmfield.view.output import check_destination, make_folder, output_lock

__all__ = ["SweepReport", "sweep", "sweep_plan", "prepare_folder", "NullProgress"]


class NullProgress:
    """What :func:`sweep` reports to (the CLI passes a progress bar): nothing."""

    def start(self, total: int, done: int) -> None:
        pass

    def advance(self, ok: int, errors: int) -> None:
        pass


@dataclass
class SweepReport:
    """What a sweep did: the folder, runs in the study, already there, run now (ok, error), time."""

    out: str
    total: int
    skipped: int
    ok: int
    errors: int
    wall_s: float
    executor: str
    start_s: float = 0.0  # of wall_s, the executor's start (a local cluster's processes)

    def to_dict(self) -> dict:
        rate = (self.ok + self.errors) / self.wall_s if self.wall_s > 0 else None
        return {**self.__dict__, "runs_per_s": rate}


#: Runs whose scenarios are checked before a study starts, at most (each is one validation).
CHECK_RUNS = 512


def check_axis_values(plan: StudyPlan) -> None:
    """Refuse, before any run, an axis none of whose values makes a valid scenario (``controller.k:
    [abc, def]``): every run would fail. One bad value among good ones is that value's runs' error rows.

    Each axis's values are first checked alone, on the base scenario (with the axes it is zipped
    with), so that the axis blamed is the one whose every value fails, never another axis whose runs
    fail because of it. Then real combinations (the code's comment says which) until one is valid:
    where every run fails though each axis has a valid value alone, the combination is what fails,
    and the line names the first one."""
    if not plan.points:
        return
    zipped = {k: g for g in plan.study.zip for k in g}
    seed = plan.points[0].seed
    for key in plan.axis_keys:
        group = zipped.get(key, [key])
        alone: dict[str, dict] = {}
        for point in plan.points:
            params = {k: point.params[k] for k in group}
            alone.setdefault(json.dumps(params, sort_keys=True, default=str), params)
        errors = []
        for params in alone.values():
            try:
                plan.scenario(RunPoint(params=params, repeat=0, run="", seed=seed))
            except ScenarioError as exc:
                errors.append(exc)
            else:
                break
        if errors and len(errors) == len(alone):
            raise ScenarioError(
                f"axes.{key}", f"no value makes a valid scenario, so every run would fail (the first: {errors[0]})"
            )
    # Then real combinations, until one is valid: the first planned run of each value of each axis
    # (one check per value where the runs are valid), and then every run, up to CHECK_RUNS. A study
    # is refused only when every run checked fails and every run was checked (a bad value first in
    # one axis's list once refused a study whose other combinations were valid).
    order: dict[int, RunPoint] = {}
    for key in plan.axis_keys:
        seen: set[str] = set()
        for index, point in enumerate(plan.points):
            value = json.dumps(point.params[key], sort_keys=True, default=str)
            if value not in seen:
                seen.add(value)
                order.setdefault(index, point)
    candidates = list(order.values()) + [p for i, p in enumerate(plan.points) if i not in order]
    first_error = None
    for point in candidates[:CHECK_RUNS]:
        try:
            plan.scenario(point)
        except ScenarioError as exc:
            first_error = first_error or (point, exc)
        else:
            return
    if first_error is not None and len(candidates) <= CHECK_RUNS:
        point, exc = first_error
        combo = ", ".join(f"{k}={json.dumps(v, default=str)}" for k, v in point.params.items())
        raise ScenarioError(
            "axes",
            f"each axis has a valid value alone, but no run makes a valid scenario, so every run "
            f"would fail (the first: {combo}: {exc})",
        )


def prepare_folder(out: Path, plan: StudyPlan, force: bool, kind: str = "sweep") -> None:
    """Check ``out`` before anything is written: new, empty, or this same study's (to resume it).

    ``force`` starts over: what a study wrote there is removed (:func:`clear_study_files`), and a
    folder holding anything else is refused, naming it. Raises :class:`ScenarioError` naming ``--out``.
    """
    out = Path(out)
    check_destination(out, force=True, study=True)  # not the current folder, one above it, a root or a file
    if not out.exists() or not any(out.iterdir()):
        return
    foreign = foreign_entries(out)
    if foreign:  # --force replaces a study's files, never the user's
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ScenarioError(
            "--out",
            f"{out} holds files no study wrote ({shown}); move them or give a new folder"
            + (" (--force replaces only a study's own files)" if force else ""),
        )
    if not (out / STUDY_FILE).is_file():  # a study writes its record first: without one, nothing here is a study's
        raise ScenarioError(
            "--out",
            f"{out} is not empty and holds no study record ({STUDY_FILE}); give a new folder"
            + (
                " (--force replaces only a study's own files, and cannot tell them from yours without it)"
                if force
                else ""
            ),
        )
    alien = [p.name for p in fragments(out) if not is_study_fragment(p)] if force else []
    if alien:  # --force would remove them: each must be a sweep's (a damaged one is named, to delete by hand)
        shown = ", ".join(alien[:3]) + (f" and {len(alien) - 3} more" if len(alien) > 3 else "")
        raise ScenarioError(
            "--out",
            f"{out} holds Parquet files that are not a sweep's whole fragments ({shown}: no swarmfield "
            "study metadata); --force removes only a study's own files: move or delete them, or give a new folder",
        )
    if force:
        try:
            other = read_study_file(out).get("kind", "sweep")
        except ScenarioError:  # a damaged record: --force starts the study over
            return
        if other != kind:  # a tune's --force never deletes a sweep's dataset, nor a sweep's a tune's trials
            raise ScenarioError(
                "--out",
                f"{out} holds a {other} study, not a {kind}: --force replaces only a {kind}'s own files; give another folder",
            )
        return
    held = read_study_file(out)
    if held.get("kind", "sweep") != kind:
        raise ScenarioError("--out", f"{out} holds a {held.get('kind')} study, not a {kind}; give another folder")
    if held.get("fingerprint") != fingerprint(plan):
        study = held.get("study") if isinstance(held.get("study"), dict) else {}
        keys = differing_keys(fingerprint_fields(study), fingerprint_fields(plan.study.model_dump(mode="json")))
        if not keys and held.get("base") != plan.base:
            keys = ["the base scenario"]
        which = f"this study with {', '.join(keys)} changed" if keys else f"another study ({held.get('name')})"
        raise ScenarioError(
            "--out",
            f"{out} holds {which}; its runs are not these: give a new folder, or --force to start over",
        )
    if held.get("version") != __version__:
        raise ScenarioError(
            "--out", f"{out} was started with swarmfield {held.get('version')}, this is {__version__}; use --force"
        )
    if kind == "sweep" and held.get("columns") not in (None, _columns(plan)):
        raise ScenarioError(
            "--out", f"{out} holds rows with other columns (metrics) than this swarmfield writes; use --force"
        )
    if kind == "sweep":
        verify_fragments(out, plan)  # a damaged or foreign fragment is found before anything runs or is written


#: What sweep, tune and plot write in a study's folder (names and patterns); anything else is the user's.
STUDY_NAMES = (
    STUDY_FILE,
    "_lock",  # the in-folder lock file of earlier versions: a study's own, removed by --force
    "part-*.parquet",
    ".part-*.tmp",
    f".{STUDY_FILE}.tmp",
    "optuna.db",
    "optuna.db-journal",
    "optuna.db-wal",
    "optuna.db-shm",
    "trials.parquet",
    "trials.parquet.tmp",
    "best.yaml",
    "best.yaml.tmp",
    "history.png",
    "pareto.png",
)
#: What plot writes by default: figures, their JSON and page, in ``_plots/``.
STUDY_PLOTS = ("_plots", *(f"_plots/{p}" for p in ("*.png", "*.svg", "*.pdf", "*.json", "*.html", ".*.tmp.*")))


def _study_written(entry: Path) -> bool:
    if entry.is_symlink():
        return False
    if entry.is_dir():
        return entry.name in STUDY_PLOTS
    return any(fnmatch.fnmatchcase(entry.name, pattern) for pattern in STUDY_NAMES)


def foreign_entries(out: Path) -> list[str]:
    """The paths in ``out`` that no study writes (:func:`~swarmfield.view.manifest.foreign_files`):
    ``--force`` must not remove them."""
    return foreign_files(out, (*STUDY_NAMES, *STUDY_PLOTS))


def clear_study_files(out: Path) -> None:
    """Empty ``out`` of what a study wrote, for ``--force`` (:func:`prepare_folder` has refused a
    folder holding anything else)."""
    for entry in out.iterdir():
        if not _study_written(entry):
            continue
        if entry.is_dir():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def _write_study_file(out: Path, plan: StudyPlan, kind: str) -> None:
    info = {
        "kind": kind,
        "name": plan.name,
        "fingerprint": fingerprint(plan),
        "version": __version__,
        "runs": len(plan.points),
        "axes": plan.axis_keys,
        "columns": _columns(plan),
        "study": plan.study.model_dump(mode="json"),
        "base": plan.base,
    }
    tmp = out / f".{STUDY_FILE}.tmp"
    tmp.write_text(json.dumps(info, indent=1, default=str) + "\n")
    tmp.replace(out / STUDY_FILE)


def _columns(plan: StudyPlan) -> list[str]:
    """The dataset's columns: resuming into rows of another schema would mix two datasets."""
    return schema(axis_kinds(plan)).names


def axis_kinds(plan: StudyPlan) -> dict[str, str]:
    """Each axis's column type (:func:`~swarmfield.studies.dataset.value_kind`)."""
    return {k: value_kind([p.params[k] for p in plan.points]) for k in plan.axis_keys}


def sweep(
    study: str | Path | Study,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    dashboard: bool = False,
    progress=None,
) -> SweepReport:
    """Run every run of ``study`` that ``out`` does not hold yet; see the module doc.

    Parameters
    ----------
    study : a study file (or a checked :class:`Study`, whose relative paths start at the cwd).
    out : the dataset's folder (new, empty, or this study's: then it resumes).
    workers : processes of a local Dask cluster (default: one per core); 0 runs here, serially.
    scheduler : address of an existing Dask scheduler instead (``tcp://HOST:8786``).
    force : start over in a folder that holds something else.
    progress : an object with ``start(total, done)`` and ``advance(ok, errors)``.

    Raises
    ------
    ScenarioError : a bad study, folder or scheduler; nothing is written.
    Interrupted : SIGINT or SIGTERM; the finished tasks are kept (``kept``) and ``resume`` says how
        to go on.
    """
    if isinstance(study, Study):
        plan = plan_study(study, Path.cwd())
    else:
        plan = plan_study(*load_study(study))
    return sweep_plan(plan, out, workers, scheduler, force, dashboard, progress)


def sweep_plan(plan: StudyPlan, out, workers=None, scheduler=None, force=False, dashboard=False, progress=None):
    """:func:`sweep` of a planned study (what the reproduction calls with its own studies)."""
    out = Path(out)
    progress = progress or NullProgress()
    check_axis_values(plan)
    check_destination(out, force=True, study=True)  # not the current folder, one above it, a root or a file
    with output_lock(out, "sweep"):  # one writer: any other command on this folder is refused here
        prepare_folder(out, plan, force)
        t0 = time.perf_counter()
        executor = open_executor(workers, scheduler, dashboard)  # an unreachable scheduler fails here, before any write
        start_s = time.perf_counter() - t0
        try:
            make_folder(out)
            skipped, ok, errors = _sweep_locked(plan, out, executor, force, progress)
        finally:
            executor.close()
    return SweepReport(
        out=str(out),
        total=len(plan.points),
        skipped=skipped,
        ok=ok,
        errors=errors,
        wall_s=time.perf_counter() - t0,
        executor=executor.description,
        start_s=start_s,
    )


def _sweep_locked(plan: StudyPlan, out: Path, executor, force: bool, progress) -> tuple[int, int, int]:
    """The sweep's writes, under the folder's lock: (runs already there, ok now, failed now)."""
    prepare_folder(out, plan, force)  # again: another sweep may have written here before the lock was ours
    if force:
        clear_study_files(out)
    for stale in out.glob(".part-*.tmp"):  # a fragment being written when the last run was killed
        stale.unlink()
    _write_study_file(out, plan, "sweep")
    done = verify_fragments(out, plan)
    missing = [p for p in plan.points if p.run not in done]
    kinds = axis_kinds(plan)
    sch = schema(kinds)
    tasks = make_tasks(plan, missing)
    skipped = len(plan.points) - len(missing)
    progress.start(len(plan.points), skipped)
    ok = errors = 0
    try:
        for task, rows in executor.run(run_task, tasks, stop_poll):
            if isinstance(rows, BaseException):  # a worker died or the task could not run: not a row
                raise SwarmfieldError(
                    f"task {task.name} could not run on {executor.description} ({type(rows).__name__}: "
                    f"{one_line(str(rows), 200)}); {skipped + ok + errors} of {len(plan.points)} runs are kept "
                    f"in {out}: run the same command again to go on"
                ) from None
            write_fragment(out, task.name, rows, sch, kinds, plan.base_fingerprint)
            bad = sum(r["status"] != "ok" for r in rows)
            ok, errors = ok + len(rows) - bad, errors + bad
            progress.advance(len(rows) - bad, bad)
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", 2)
        kept = skipped + ok + errors
        stop = Interrupted(signum, kept=str(out))
        stop.resume = f"{kept} of {len(plan.points)} runs are kept in {out}; run the same command again to run the rest"
        raise stop from None
    return skipped, ok, errors

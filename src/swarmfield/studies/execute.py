"""Running a study's runs: tasks of batches, and the rows they give (what a Dask worker executes).

A :class:`Task` is what one worker runs at a time: a list of batches, each a list of runs that
share one :func:`~swarmfield.engine.run.simulate_batch` (small swarms that differ only in their
start) or a single run (a large swarm, a run that draws during its steps). :func:`run_task` is a
plain function of plain data, so it pickles to any Dask worker; it returns the rows and writes
nothing (the driver alone writes the dataset).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from swarmfield.engine.run import simulate_batch
from swarmfield.errors import SwarmfieldError, one_line
from swarmfield.metrics.summary import scalar_types, summary
from swarmfield.studies.cluster import one_thread_in_a_worker
from swarmfield.studies.plan import RunPoint, StudyPlan, materialize, start_of
from swarmfield.studies.stl import robustness
from swarmfield.version import __version__

__all__ = ["Task", "make_tasks", "run_task", "run_here", "row_of", "TASK_RUNS"]

#: Runs per batch at most by default (``study.batch``): a batch of small swarms costs about
#: 1 + B / BATCH_COST_RUNS single runs (the steps' fixed cost in Python is paid once per batch).
TASK_RUNS = 128
BATCH_COST_RUNS = 16


def batch_cost(size: int) -> float:
    """The work of one batch of ``size`` small-swarm runs, in single runs (measured: Case I, 2026-12)."""
    return 1.0 + size / BATCH_COST_RUNS


@dataclass(frozen=True)
class Task:
    """Batches of runs for one worker: ``base`` scenario mapping, ``batches`` of points, the
    study's ``perturb``, ``extra`` values common to every run (a tuning trial's), and ``name``."""

    base: dict
    batches: tuple[tuple[RunPoint, ...], ...]
    perturb: object
    extra: dict
    name: str
    metrics: tuple[str, ...] | None = None  # registered metrics kept (default all; the others' columns are None)
    stl: str | None = None  # an STL specification: each row also holds its ``robustness`` (the run recorded)


def make_tasks(
    plan: StudyPlan,
    points: list[RunPoint],
    extra: dict | None = None,
    per_task: int | None = None,
    metrics: tuple[str, ...] | None = None,
    stl: str | None = None,
):
    """Split ``points`` into tasks of batches of at most ``per_task`` runs (``study.batch``, default
    :data:`TASK_RUNS`), each task the work of one full batch (:func:`batch_cost`): one batch of
    ``per_task`` runs, or as many single runs as cost the same.

    Runs that can share a batch (:meth:`StudyPlan.batchable`, same :meth:`StudyPlan.group_key`) are
    batched together in the study's order; the others are batches of one, several to a task. The
    split depends on the study alone, never on the number of workers.
    """
    per_task = per_task or plan.study.batch or TASK_RUNS
    extra = dict(extra or {})
    if plan.batchable(extra):
        groups: dict[str, list[RunPoint]] = {}
        for p in points:
            groups.setdefault(plan.group_key(p), []).append(p)
        batches = [tuple(g[i : i + per_task]) for g in groups.values() for i in range(0, len(g), per_task)]
    else:
        batches = [(p,) for p in points]
    budget = batch_cost(per_task)  # one full batch, or as many single runs as cost the same
    tasks, current, cost = [], [], 0.0
    for batch in batches:
        if current and cost + batch_cost(len(batch)) > budget:
            tasks.append(_task(plan, current, extra, metrics, stl))
            current, cost = [], 0.0
        current.append(batch)
        cost += batch_cost(len(batch))
    if current:
        tasks.append(_task(plan, current, extra, metrics, stl))
    return tasks


def _task(plan: StudyPlan, batches: list, extra: dict, metrics, stl) -> Task:
    name = hashlib.sha256("".join(p.run for b in batches for p in b).encode()).hexdigest()[:16]
    return Task(plan.base, tuple(batches), plan.study.perturb, extra, name, metrics=metrics, stl=stl)


def row_of(point: RunPoint, version: str, values: dict | None = None, error: str | None = None) -> dict:
    """One row of the dataset: axis values, repetition, seed, name, status, message, version, metrics."""
    row = dict(point.params)
    row.update(repeat=point.repeat, seed=point.seed, run=point.run)
    row.update(status="ok" if error is None else "error", message=error, version=version)
    values = values or {}
    row.update({k: values.get(k) for k in scalar_types()})  # a metric not kept (Task.metrics) is None
    return row


def run_task(task: Task) -> list[dict]:
    """Every run of ``task``, as rows (in the task's order). A run that fails is a row with status
    ``error`` and the one-line message; the others go on."""
    one_thread_in_a_worker()
    rows = []
    for batch in task.batches:
        rows.extend(_run_batch(task, batch, __version__))
    return rows


def _message(exc: BaseException) -> str:
    text = str(exc) if isinstance(exc, SwarmfieldError) else f"{type(exc).__name__}: {exc}"
    return one_line(text, 400)


def _run_batch(task: Task, batch: tuple[RunPoint, ...], version: str) -> list[dict]:
    ready, rows = [], {}
    for point in batch:
        try:
            scn = materialize(task.base, point, task.extra)
            ready.append((point, scn, start_of(scn, point, task.perturb)))
        except Exception as exc:  # noqa: BLE001 - a bad value on an axis is that run's error, not the study's
            rows[point.run] = row_of(point, version, error=_message(exc))
    # an STL robustness needs the recorded signals; otherwise nothing is recorded, every metric on the fly
    fields = None if task.stl else ()
    if len(ready) > 1:
        x0 = np.stack([s[0] for _, _, s in ready])
        v0 = np.stack([s[1] for _, _, s in ready])
        try:
            results = simulate_batch(ready[0][1], x0, v0, fields=fields, metrics=task.metrics)
            for (point, _, _), res in zip(ready, results):
                rows[point.run] = _row_of_result(task, point, version, res)
            ready = []
        except Exception:  # noqa: BLE001 - one diverging swarm stops a batch: run each alone to say which
            pass
    for point, scn, (x0, v0) in ready:
        try:
            res = simulate_batch(scn, x0[None], v0[None], fields=fields, metrics=task.metrics)[0]
            rows[point.run] = _row_of_result(task, point, version, res)
        except Exception as exc:  # noqa: BLE001
            rows[point.run] = row_of(point, version, error=_message(exc))
    return [rows[p.run] for p in batch]


def _row_of_result(task: Task, point: RunPoint, version: str, res) -> dict:
    if task.stl is None:
        return row_of(point, version, res.online.to_dict())

    return {**row_of(point, version, summary(res).to_dict()), "robustness": robustness(task.stl, res)}


def run_here(
    plan: StudyPlan, points: list[RunPoint] | None = None, extra: dict | None = None, metrics=None, progress=None
) -> list[dict]:
    """The rows of ``points`` (default: every run of ``plan``), run in this process, in order.

    ``metrics``: registered metric names to keep (default all; the others' columns are None).
    ``progress``: advanced by the runs of each batch as it finishes (:mod:`swarmfield.engine.progress`).
    """
    points = plan.points if points is None else points
    rows = {}
    for task in make_tasks(plan, points, extra, metrics=None if metrics is None else tuple(metrics)):
        got = run_task(task)
        for row in got:
            rows[row["run"]] = row
        if progress is not None:
            progress.advance(len(got))
    return [rows[p.run] for p in points]

"""``swarmfield bench --batch``: runs per second of small swarms, the bulk of every study.

The workload is the thesis's Case I (5 agents, 5 s, dt = 1 ms, RK4, every metric of ``run --json``)
from ``runs`` start radii drawn uniformly in 6-10 m. Three ways, in the same process and run:

- ``sweep``: the study engine as a user runs it (``swarmfield sweep``: a local Dask cluster of
  ``workers`` processes, batches of runs per task, the dataset written), timed from the call to
  the last fragment written, cluster start and shut-down included;
- ``engine``: the same study in this process (``--workers 0``): batches through the compiled batch
  loop (:mod:`swarmfield.engine.run`, blocks of steps, a thread per slice of swarms), no Dask;
  ``runs_per_second`` in the report;
- ``loop``: the baseline, a plain Python loop of :func:`~swarmfield.engine.run.simulate` calls
  (one run at a time, the full record, then its summary), over ``loop_runs`` of the same starts;
  ``baseline_runs_per_second``.

Where the time goes is reported beside: the cluster's start, and the engine's seconds per run.

``laws`` (:func:`law_batches`) does the same for the other laws and the filter: Case I with each
compiled law, and behind the ``backup`` and ``braking`` filters (held over each 1 ms step), as one
batch of ``runs`` swarms through the compiled batch loop (:mod:`swarmfield.engine.batch_kernels`)
against a loop of :func:`~swarmfield.engine.run.simulate` calls. Any law in
:data:`swarmfield.registry.LAWS` can take those rows' place (``laws``, unfiltered:
:func:`law_rows`).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from swarmfield.engine.progress import SILENT
from swarmfield.engine.run import simulate, simulate_batch
from swarmfield.metrics.summary import summary
from swarmfield.registry import LAWS
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.cluster import default_workers
from swarmfield.studies.execute import run_here
from swarmfield.studies.plan import plan_study
from swarmfield.studies.spec import Axis, Study
from swarmfield.studies.sweep import sweep_plan

__all__ = ["batch_throughput", "law_batches", "law_rows", "LAW_BATCHES"]

#: The rows of :func:`law_batches`: (law, safety, the scenario's overrides).
LAW_BATCHES = (
    ("gradient_apf", "none", ["controller.law=gradient_apf"]),
    ("olfati_saber", "none", ["controller.law=olfati_saber"]),
    ("reynolds", "none", ["controller.law=reynolds"]),
    ("thesis", "cbf backup", ["controller.safety=cbf"]),
    (
        "gradient_apf",
        "cbf braking",
        ["controller.law=gradient_apf", "controller.safety=cbf", "controller.cbf.form=braking"],
    ),
)

RADIUS = "swarm.formation.ring.radius"


def law_rows(laws) -> tuple:
    """Rows as :data:`LAW_BATCHES` has them for the named laws (any registered), unfiltered; a law
    that holds a shape (``needs_formation``) holds a spacing of 4 m."""

    rows = []
    for law in laws:
        overrides = [f"controller.law={law}"]
        if LAWS.get(law, "--batch-laws").needs_formation:
            overrides.append("targets.0.formation={spacing: 4.0}")
        rows.append((law, "none", overrides))
    return tuple(rows)


class _SweepBar:
    """The sweep's progress contract (``start``, ``advance(ok, errors)``) onto a bar."""

    def __init__(self, progress):
        self.progress = progress

    def start(self, total: int, done: int) -> None:
        self.progress.advance(done)

    def advance(self, ok: int, errors: int) -> None:
        self.progress.advance(ok + errors)


def _study(runs: int) -> Study:
    return Study(scenario="case1", name="bench-batch", seed=1, axes={RADIUS: Axis(uniform=[6.0, 10.0], samples=runs)})


def batch_throughput(
    runs: int = 1000, workers: int | None = None, loop_runs: int = 50, log=print, progress=SILENT, laws=None
) -> dict:
    """Runs per second of Case I through ``sweep``, the engine alone and a loop of ``simulate``
    (over ``loop_runs`` runs, at most ``runs``). ``progress``: one bar per stage, in runs.
    ``laws``: the laws of :func:`law_batches` (default the rows of :data:`LAW_BATCHES`)."""
    workers = workers or default_workers()
    rows = LAW_BATCHES if laws is None else law_rows(laws)
    laws = law_batches(min(runs, 128), min(loop_runs, runs, 10), log=log, progress=progress, rows=rows)
    loop_runs = min(loop_runs, runs)
    plan = plan_study(_study(runs), Path.cwd())
    log(f"Case I x {runs}: warming up (compiling) ...")
    progress.section("warm-up", 2)
    run_here(plan, plan.points[:2], progress=progress)  # the kernels compiled (and cached) before anything is timed
    with tempfile.TemporaryDirectory(prefix="swarmfield-bench-") as tmp:
        log(f"sweep with a local cluster of {workers} processes ...")
        progress.section("sweep", runs)
        t0 = time.perf_counter()
        report = sweep_plan(plan, Path(tmp) / "sweep", workers=workers, progress=_SweepBar(progress))
        sweep_s = time.perf_counter() - t0
    log(f"the engine in this process over {min(runs, 256)} runs ...")
    sub = plan.points[: min(runs, 256)]
    progress.section("engine", len(sub))
    t0 = time.perf_counter()
    run_here(plan, sub, progress=progress)
    engine_s = time.perf_counter() - t0
    log(f"a loop of simulate() over {loop_runs} runs ...")
    progress.section("loop of simulate()", loop_runs)
    t0 = time.perf_counter()
    for p in plan.points[:loop_runs]:
        summary(simulate(load_scenario("case1", values={RADIUS: p.params[RADIUS]})))
        progress.advance(1)
    loop_s = time.perf_counter() - t0
    loop_rate = loop_runs / loop_s
    return {
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()},
        "workload": "Case I: 5 agents, 5 s, dt = 1 ms, RK4, every metric of run --json",
        "runs": runs,
        "workers": workers,
        "sweep": {
            "wall_s": sweep_s,
            "runs_per_s": runs / sweep_s,
            "cluster_start_s": report.start_s,
            "runs_per_s_after_start": runs / max(sweep_s - report.start_s, 1e-9),
        },
        "engine": {"runs": len(sub), "wall_s": engine_s, "runs_per_s": len(sub) / engine_s},
        "loop": {"runs": loop_runs, "wall_s": loop_s, "runs_per_s": loop_rate},
        "runs_per_second": len(sub) / engine_s,
        "baseline_runs_per_second": loop_rate,
        "sweep_over_loop": (runs / sweep_s) / loop_rate,
        "engine_over_loop": (len(sub) / engine_s) / loop_rate,
        "laws": laws,
    }


def law_batches(runs: int = 128, loop_runs: int = 10, log=print, progress=SILENT, rows=LAW_BATCHES) -> list[dict]:
    """Runs per second of Case I with each row of ``rows`` (default :data:`LAW_BATCHES`): one batch
    of ``runs`` swarms (start radii uniform in 6-10 m, every metric on the fly, as a study runs them)
    against a loop of ``loop_runs`` :func:`~swarmfield.engine.run.simulate` calls (the full record,
    then its summary)."""
    rng = np.random.default_rng(1)
    radii = rng.uniform(6.0, 10.0, runs)
    planned, rows = rows, []
    progress.section("laws in batches", len(planned) * (runs + loop_runs))
    for law, safety, overrides in planned:
        base = load_scenario("case1", ["duration=0.01", *overrides])
        simulate_batch(base, *_starts(base, radii[:2]), fields=())  # compiled (and cached) before the clock
        scn = load_scenario("case1", overrides)
        log(f"{law} ({safety}): a batch of {runs} runs, then a loop of simulate() over {loop_runs} ...")
        t0 = time.perf_counter()
        simulate_batch(scn, *_starts(scn, radii), fields=())
        batch_s = time.perf_counter() - t0
        progress.advance(runs)
        t0 = time.perf_counter()
        for r in radii[:loop_runs]:
            summary(simulate(load_scenario("case1", overrides, values={RADIUS: float(r)})))
            progress.advance(1)
        loop_s = time.perf_counter() - t0
        rows.append(
            {
                "law": law,
                "safety": safety,
                "runs": runs,
                "batch_s": batch_s,
                "runs_per_second": runs / batch_s,
                "loop_runs": loop_runs,
                "loop_s": loop_s,
                "baseline_runs_per_second": loop_runs / loop_s,
            }
        )
    return rows


def _starts(scn, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Case I's ring at each radius (the ring scales about its centre, the origin): (B, N, 3) twice."""
    arrays = build_swarm(scn, np.random.default_rng(scn.seed))
    scale = np.asarray(radii, dtype=np.float64)[:, None, None] / scn.swarm.formation.ring.radius
    x0 = arrays.positions[None] * scale
    return x0, np.broadcast_to(arrays.velocities, x0.shape).copy()

"""``swarmfield bench --laws``: seconds per step of every law, with and without the safety filter.

The swarm is the bench's (:func:`~swarmfield.benchmarks.steps.make_swarm`: uniform in a cube, mean
nearest-neighbour spacing about 4 security distances, 5 m/s along x plus noise). Each row builds
the closed loop that a scenario of that size gets (:func:`~swarmfield.engine.build.make_loop`,
``controller.engine: auto``) for one law, sensing ``controller.neighbours`` = 8 (the default), with
``controller.safety`` none or ``cbf`` (its default form, ``backup``), and times whole steps as the
simulator makes them: the evaluation at t_n, then RK4 with the loop closed at every stage, or,
behind the filter, with the filter's command held over the step (the filter runs once a step,
:mod:`swarmfield.engine.run`). The thesis law is the fused path; its unfiltered row is what the
others are measured against (``vs_thesis``). A law that holds a shape (``needs_formation``:
``formation``) holds a spacing of 4 m. Any law in :data:`swarmfield.registry.LAWS` can be timed
(:func:`check_laws`); :data:`LAWS` are the ones timed by default.

Each row runs in a fresh subprocess, so that its peak memory (per agent, as in ``bench``) is its
own. The median over the timed steps after one warm-up step is reported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from swarmfield.benchmarks.steps import _peak_bytes, _reset_peak, make_swarm
from swarmfield.dynamics.integrators import RK4
from swarmfield.engine.build import make_loop
from swarmfield.engine.loop import StepInput
from swarmfield.engine.progress import SILENT
from swarmfield.errors import ScenarioError
from swarmfield.laws.shapes import FormationPlan, FormationSchedule
from swarmfield.registry import LAWS as REGISTERED
from swarmfield.scenario.load import load_scenario

__all__ = ["LAWS", "SAFETY", "bench_laws", "check_laws", "time_law"]

LAWS = ("thesis", "gradient_apf", "olfati_saber", "reynolds", "formation")
SAFETY = ("none", "cbf")
SPACING_M = 4.0  # the formation law's spacing: the swarm's mean spacing


def check_laws(names, dim: int | None = None, field: str = "--law-names") -> tuple[str, ...]:
    """``names`` as given, each a registered law that runs here (in ``dim`` dimensions), else
    :class:`~swarmfield.errors.ScenarioError` naming ``field`` and the law."""

    names = tuple(dict.fromkeys(names))
    if not names:
        raise ScenarioError(field, "needs at least one law")
    for name in names:
        cls = REGISTERED.get(name, field)
        if dim is not None and dim not in cls.dims:
            raise ScenarioError(field, f"{name} runs in {' or '.join(map(str, cls.dims))} dimensions, not {dim}")
        why = cls.unavailable()
        if why is not None:
            raise ScenarioError(field, f"{name} cannot run here: {why}")
    return names


def _needs_formation(law: str) -> bool:

    return REGISTERED.get(law).needs_formation


def _scenario(n: int, law: str, safety: str):
    values = {
        "swarm.formation.ring.count": n,
        "controller.law": law,
        "controller.safety": safety,
        "controller.repulsive.type": "sinusoidal",
        "targets.0.velocity": [-5.0, -1.0, 0.0],
    }
    if _needs_formation(law):
        values["targets.0.formation"] = {"spacing": SPACING_M}
    return load_scenario("case1", values=values)


def _loop(scn, n: int):
    ones = np.ones((1, n))
    extra = {}
    if _needs_formation(scn.controller.law):
        plan = FormationPlan(slots=np.full((1, n, 3), np.nan), spacing=np.array([SPACING_M]), tolerance=np.array([0.5]))
        extra["formation"] = FormationSchedule(plan)
    return make_loop(
        scn,
        security_distance=ones,
        obstacle_clearance=ones,
        max_acceleration=10.0 * ones,
        obstacles=np.zeros((0, 3)),
        sensing_range=np.inf,
        **extra,
    )


def time_law(n: int, law: str, safety: str, steps: int, limit_s: float, dim: int = 3) -> dict:
    """One row, in this process: median seconds per step and peak bytes per agent."""
    # compile on a small swarm first, so that the large one's memory and time are its own (a small
    # one's own untimed first step warms it)
    if n > 1200:
        warm_scn = _scenario(1200, law, safety)
        _run_steps(_loop(warm_scn, 1200), np.stack(make_swarm(1200, dim, np.random.default_rng(0))), 1, 60.0, safety)
    rss0 = _reset_peak()
    scn = _scenario(n, law, safety)
    loop = _loop(scn, n)
    y = np.stack(make_swarm(n, dim, np.random.default_rng(1)))
    times = _run_steps(loop, y, steps, limit_s, safety)
    peak = max(_peak_bytes() - rss0, 0) / n
    return {
        "law": law,
        "safety": safety,
        "n": n,
        "s_per_step": float(np.median(times)),
        "steps_timed": len(times),
        "engine": type(loop).__name__ + ("" if getattr(loop, "kernel", None) is None else " (compiled law)"),
        "peak_bytes_per_agent": peak,
    }


def _run_steps(loop, y, steps: int, limit_s: float, safety: str) -> list[float]:
    """Seconds of each step after a warm-up step, as the simulator steps (module doc)."""
    vt = np.array([[[-5.0, -1.0, 0.0]]])
    dt = 0.001
    order = getattr(loop, "preferred_order", None)
    perm = order(y[0]) if order is not None else None
    if perm is not None:  # as the simulator does every RESORT_EVERY steps
        y = np.ascontiguousarray(y[:, :, perm])
        loop.permute(perm)
    times: list[float] = []
    t_total = time.perf_counter()
    for k in range(steps + 1):
        t0 = time.perf_counter()
        now = StepInput(t=k * dt, v_target=vt, target_index=np.zeros(1, dtype=np.int64))
        applied = loop.evaluate(y[0], y[1], now).applied
        if safety == "none":
            y = loop.advance(RK4, y, dt, now, applied)
        else:  # the filter's command held over the step (zero-order hold)
            y = RK4.step(lambda _t, st, a=applied: np.stack([st[1], a]), now.t, y, dt, f0=np.stack([y[1], applied]))
        del applied
        if k:
            times.append(time.perf_counter() - t0)
        if times and time.perf_counter() - t_total > limit_s:
            break
    return times


def bench_laws(
    sizes: list[int],
    steps: int = 3,
    limit_s: float = 60.0,
    laws: tuple[str, ...] = LAWS,
    safety: tuple[str, ...] = SAFETY,
    dim: int = 3,
    log=print,
    progress=SILENT,
) -> list[dict]:
    """Every (law, safety) row at every size, each in its own subprocess; ``vs_thesis`` added to each."""
    rows = []
    progress.section("laws", len(sizes) * len(laws) * len(safety), unit="rows")
    for n in sizes:
        for s in safety:
            for law in laws:
                args = {"n": n, "law": law, "safety": s, "steps": steps, "limit_s": limit_s, "dim": dim}
                proc = subprocess.run(
                    [sys.executable, "-m", "swarmfield.benchmarks.laws", json.dumps(args)],
                    capture_output=True,
                    text=True,
                    env=dict(os.environ),
                )
                if proc.returncode != 0:
                    raise RuntimeError(f"bench --laws worker ({law}, {s}, N = {n}) failed:\n{proc.stderr[-2000:]}")
                row = json.loads(proc.stdout.strip().splitlines()[-1])
                log(f"N = {n}, {law}, safety {s}: {row['s_per_step'] * 1e3:.4g} ms/step")
                rows.append(row)
                progress.advance(1)
    for row in rows:
        ref = next((r for r in rows if r["n"] == row["n"] and r["law"] == "thesis" and r["safety"] == "none"), None)
        row["vs_thesis"] = None if ref is None else row["s_per_step"] / ref["s_per_step"]
    return rows


if __name__ == "__main__":  # the worker: one row, one JSON line on stdout
    a = json.loads(sys.argv[1])
    print(json.dumps(time_law(a["n"], a["law"], a["safety"], a["steps"], a["limit_s"], a["dim"])))

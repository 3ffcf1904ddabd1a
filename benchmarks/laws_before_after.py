"""``bench --laws`` rows of two versions of the code, alternately, in one run: ratios a busy machine keeps.

    python benchmarks/laws_before_after.py BEFORE_SRC [--sizes 20000] [--laws thesis,gradient_apf,...]
        [--safety none] [--rounds 3] [--steps 10] [--threads N]

BEFORE_SRC is the ``src`` folder of the other version (e.g. ``git worktree add /tmp/before main``,
then ``/tmp/before/src``); this checkout's ``src`` is "after". Each row runs in its own subprocess
as ``bench --laws`` runs it (:mod:`swarmfield.benchmarks.laws`: the loop a scenario of that size
gets, the median of the timed steps after a warm-up step), timing both the wall clock and the
process's CPU time (the work, which a machine busy with other processes inflates far less than the
wall clock; with ``--threads 1`` it is the work of one thread), under each version's ``PYTHONPATH`` in turn;
the order of the two versions alternates from round to round, so that a load that comes and goes
falls on both. Printed, for wall and CPU time: each row's median over the rounds, ms per step, and its ratio to the same
version's unfiltered thesis row; then after / before per row. ``--threads`` sets
``NUMBA_NUM_THREADS`` for the workers (default: as the environment has it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

AFTER_SRC = str(Path(__file__).resolve().parents[1] / "src")


def _row(src: str, n: int, law: str, safety: str, steps: int, threads: int | None) -> tuple[float, float]:
    """(wall, CPU) ms per step of one row, in a subprocess running ``src``."""
    env = dict(os.environ, PYTHONPATH=src)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    args = {"n": n, "law": law, "safety": safety, "steps": steps}
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", json.dumps(args)], capture_output=True, text=True, env=env
    )
    if proc.returncode != 0:
        raise SystemExit(f"worker failed ({src}, {law}, {safety}, N = {n}):\n{proc.stderr[-2000:]}")
    wall, cpu = json.loads(proc.stdout.strip().splitlines()[-1])
    return wall, cpu


def _worker(n: int, law: str, safety: str, steps: int) -> tuple[float, float]:
    """Median wall and process CPU ms per step, the steps as ``bench --laws`` makes them
    (:func:`swarmfield.benchmarks.laws.time_law`: a warm-up on 1,200 agents, then one untimed step)."""
    from swarmfield.dynamics.integrators import RK4
    from swarmfield.engine.loop import StepInput

    try:  # the bench's modules where this version keeps them (swarmfield.benchmarks; before: studies)
        from swarmfield.benchmarks import laws as bl
        from swarmfield.benchmarks.steps import make_swarm
    except ImportError:
        from swarmfield.studies import bench_laws as bl
        from swarmfield.studies.bench import make_swarm

    warm = bl._scenario(1200, law, safety)
    bl._run_steps(bl._loop(warm, 1200), np.stack(make_swarm(1200, 3, np.random.default_rng(0))), 1, 60.0, safety)
    loop = bl._loop(bl._scenario(n, law, safety), n)
    y = np.stack(make_swarm(n, 3, np.random.default_rng(1)))
    perm = loop.preferred_order(y[0]) if hasattr(loop, "preferred_order") else None
    if perm is not None:
        y = np.ascontiguousarray(y[:, :, perm])
        loop.permute(perm)
    vt = np.array([[[-5.0, -1.0, 0.0]]])
    wall, cpu = [], []
    for k in range(steps + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        now = StepInput(t=k * 1e-3, v_target=vt, target_index=np.zeros(1, dtype=np.int64))
        a = loop.evaluate(y[0], y[1], now).applied
        if safety == "none":
            y = loop.advance(RK4, y, 1e-3, now, a)
        else:  # the filter's command held over the step, as bench --laws holds it
            y = RK4.step(lambda _t, st, a=a: np.stack([st[1], a]), now.t, y, 1e-3, f0=np.stack([y[1], a]))
        if k:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return float(np.median(wall)) * 1e3, float(np.median(cpu)) * 1e3


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before_src")
    ap.add_argument("--sizes", default="20000")
    ap.add_argument("--laws", default="thesis,gradient_apf,olfati_saber,reynolds,formation")
    ap.add_argument("--safety", default="none", help="none, cbf, or both (none,cbf)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    if not Path(a.before_src, "swarmfield").is_dir():
        ap.exit(2, f"before_src: no swarmfield package under {a.before_src}\n")
    versions = {"before": a.before_src, "after": AFTER_SRC}
    rows = [
        (int(float(n)), law, s) for n in a.sizes.split(",") for s in a.safety.split(",") for law in a.laws.split(",")
    ]
    ms: dict[tuple, list[float]] = {}
    for r in range(a.rounds):
        order = list(versions) if r % 2 == 0 else list(reversed(versions))
        for name in order:
            for n, law, s in rows:
                wall, cpu = _row(versions[name], n, law, s, a.steps, a.threads)
                ms.setdefault((name, n, law, s), []).append((wall, cpu))
                print(f"round {r + 1}, {name}: N = {n}, {law}, {s}: {wall:.2f} ms/step ({cpu:.2f} ms CPU)", flush=True)
    for which, col in (("wall", 0), ("process CPU", 1)):
        med = {key: float(np.median([t[col] for t in v])) for key, v in ms.items()}
        print(f"\n{which} ms per step, median over rounds (vs the same version's unfiltered thesis step)")
        head = f"{'N':>9} {'law':13} {'safety':6} {'before':>9} {'vs thesis':>9} {'after':>9} {'vs thesis':>9}"
        print(head + f" {'after/before':>12}")
        for n, law, s in rows:
            line = f"{n:9d} {law:13} {s:6}"
            for name in versions:
                ref = med.get((name, n, "thesis", "none"))
                t = med[(name, n, law, s)]
                line += f" {t:9.2f} {'' if ref is None else f'{t / ref:8.2f}x':>9}"
            line += f" {med[('after', n, law, s)] / med[('before', n, law, s)]:11.2f}x"
            print(line)
    return {"|".join(map(str, k)): v for k, v in ms.items()}


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        w = json.loads(sys.argv[2])
        print(json.dumps(_worker(w["n"], w["law"], w["safety"], w["steps"])))
    else:
        print(json.dumps(main()))

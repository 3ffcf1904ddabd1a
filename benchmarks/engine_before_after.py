"""The engine's compiled kernels in two versions of the code, alternately, in one run: the large
swarm's exact RK4 step (``swarmfield bench --sizes``) and the batches of small swarms (``swarmfield
bench --batch``), as ratios a busy machine keeps.

    python benchmarks/engine_before_after.py BEFORE_SRC [--sizes 1000000] [--steps 3] [--runs 64]
        [--duration 1.0] [--rounds 3] [--threads 1] [--only step,batch,blocks]

BEFORE_SRC is the ``src`` folder of the other version (``git worktree add --detach /tmp/before
<commit>``, then ``/tmp/before/src``); this checkout's ``src`` is "after". Each case runs in its own
subprocess under each version's ``PYTHONPATH`` in turn, the order of the two alternating from round
to round, so that a load that comes and goes falls on both; wall clock and process CPU time (the
work, which other processes inflate far less; with ``--threads 1`` the work of one thread) are
timed after the kernels are compiled (or loaded from the cache).

- ``step N``: the large swarm's step as ``bench --sizes`` times it (:mod:`swarmfield.benchmarks.steps`:
  the compiled cell-list loop, the state in cell order, RK4 at dt = 1 ms): the median of ``--steps``
  steps after a warm-up step;
- ``batch LAW SAFETY``: ``--runs`` Case I swarms of ``--duration`` s in one batch through the compiled
  batch loop, as ``bench --batch`` runs each row (:func:`swarmfield.benchmarks.batch.law_batches`:
  every metric on the fly, no record), for Case I itself (the thesis's law, unfiltered: the
  small-swarm blocks of :mod:`swarmfield.engine.fused_kernels`) and each row of
  :data:`swarmfield.benchmarks.batch.LAW_BATCHES` (:mod:`swarmfield.engine.batch_kernels`);
- ``blocks``: the small-swarm blocks kernel alone (:func:`swarmfield.engine.fused_kernels.run_steps`
  through ``FusedThesisLoop.run_steps``): 256 Case I swarms, a block of 100 RK4 steps, the median
  of 15 blocks (``benchmarks/store_select.py``'s batch).

Printed: each case's median over the rounds, per version, and after / before.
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


def _case(src: str, case: dict, threads: int | None) -> tuple[float, float]:
    """(wall, CPU) seconds of one case, in a subprocess running ``src``."""
    env = dict(os.environ, PYTHONPATH=src)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", json.dumps(case)], capture_output=True, text=True, env=env
    )
    if proc.returncode != 0:
        raise SystemExit(f"worker failed ({src}, {case}):\n{proc.stderr[-2000:]}")
    wall, cpu = json.loads(proc.stdout.strip().splitlines()[-1])
    return wall, cpu


def _step(n: int, steps: int) -> tuple[float, float]:
    """Median wall and CPU seconds of the large swarm's RK4 step, as ``bench --sizes`` makes it."""
    from swarmfield.benchmarks.steps import _loops, make_swarm
    from swarmfield.engine.loop import StepInput

    def run(loop, method, y, count):
        perm = loop.preferred_order(y[0])
        if perm is not None:
            y = np.ascontiguousarray(y[:, :, perm])
            loop.permute(perm)
        vt = np.array([[[-5.0, -1.0, 0.0]]])
        wall, cpu = [], []
        for k in range(count + 1):  # the first is a warm-up
            t0, c0 = time.perf_counter(), time.process_time()
            now = StepInput(t=0.0, v_target=vt, target_index=np.zeros(1, dtype=np.int64))
            applied = loop.evaluate(y[0], y[1], now).applied
            y = loop.advance(method, y, 0.001, now, applied)
            del applied
            if k:
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
        return float(np.median(wall)), float(np.median(cpu))

    warm, _, method = _loops(1000)
    run(warm, method, np.stack(make_swarm(1000, 3, np.random.default_rng(0))), 1)
    loop, _, method = _loops(n)
    return run(loop, method, np.stack(make_swarm(n, 3, np.random.default_rng(1))), steps)


def _batch(law: str, runs: int, duration: float) -> tuple[float, float]:
    """Wall and CPU seconds of one batch of ``runs`` Case I swarms with ``law``'s row, as ``bench --batch``."""
    from swarmfield.benchmarks.batch import LAW_BATCHES, _starts
    from swarmfield.engine.run import simulate_batch
    from swarmfield.scenario.load import load_scenario

    rows = {f"{name} {safety}": overrides for name, safety, overrides in LAW_BATCHES}
    overrides = [] if law == "thesis none" else rows[law]
    radii = np.random.default_rng(1).uniform(6.0, 10.0, runs)
    warm = load_scenario("case1", ["duration=0.01", *overrides])
    simulate_batch(warm, *_starts(warm, radii[:2]), fields=())  # compiled (or loaded) before the clock
    scn = load_scenario("case1", [f"duration={duration}", *overrides])
    t0, c0 = time.perf_counter(), time.process_time()
    simulate_batch(scn, *_starts(scn, radii), fields=())
    return time.perf_counter() - t0, time.process_time() - c0


def _blocks(swarms: int, blocks: int) -> tuple[float, float]:
    """Median wall and CPU seconds of one block of 100 RK4 steps of ``swarms`` Case I swarms."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from store_select import _case1_batch

    from swarmfield.dynamics.integrators import RK4

    loop, y, now = _case1_batch(swarms)
    loop.run_steps(RK4, y, 1e-3, now, 100)  # compiled (or loaded)
    wall, cpu = [], []
    for _ in range(blocks):
        t0, c0 = time.perf_counter(), time.process_time()
        loop.run_steps(RK4, y, 1e-3, now, 100)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def _worker(case: dict) -> tuple[float, float]:
    if case["kind"] == "step":
        return _step(case["n"], case["steps"])
    if case["kind"] == "blocks":
        return _blocks(256, 15)
    return _batch(case["law"], case["runs"], case["duration"])


BATCH_ROWS = (
    "thesis none",
    "gradient_apf none",
    "olfati_saber none",
    "reynolds none",
    "thesis cbf backup",
    "gradient_apf cbf braking",
)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before_src")
    ap.add_argument("--sizes", default="1000000")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--only", default="step,batch,blocks")
    ap.add_argument("--batch-rows", default=",".join(BATCH_ROWS))
    a = ap.parse_args(argv)
    if not Path(a.before_src, "swarmfield").is_dir():
        ap.exit(2, f"before_src: no swarmfield package under {a.before_src}\n")
    versions = {"before": a.before_src, "after": AFTER_SRC}
    cases = []
    if "step" in a.only.split(","):
        cases += [{"kind": "step", "n": int(float(n)), "steps": a.steps} for n in a.sizes.split(",")]
    if "batch" in a.only.split(","):
        rows = a.batch_rows.split(",")
        cases += [{"kind": "batch", "law": law, "runs": a.runs, "duration": a.duration} for law in rows]
    if "blocks" in a.only.split(","):
        cases.append({"kind": "blocks"})

    def label(case):
        if case["kind"] == "blocks":
            return "blocks 256 x Case I, 100 steps"
        return f"step N = {case['n']}" if case["kind"] == "step" else f"batch {case['law']}"

    times: dict[tuple, list] = {}
    for r in range(a.rounds):
        order = list(versions) if r % 2 == 0 else list(reversed(versions))
        for case in cases:  # both versions of a case back to back: the load they meet is alike
            for name in order:
                wall, cpu = _case(versions[name], case, a.threads)
                times.setdefault((name, label(case)), []).append((wall, cpu))
                print(f"round {r + 1}, {name}: {label(case)}: {wall:.3f} s ({cpu:.3f} s CPU)", flush=True)
    for which, col in (("wall", 0), ("process CPU", 1)):
        print(f"\n{which} seconds, median over {a.rounds} rounds")
        print(f"{'case':34} {'before':>9} {'after':>9} {'after/before':>12}")
        for case in cases:
            b = float(np.median([t[col] for t in times[("before", label(case))]]))
            f = float(np.median([t[col] for t in times[("after", label(case))]]))
            print(f"{label(case):34} {b:9.4f} {f:9.4f} {f / b:11.3f}x")
    return {"|".join(k): v for k, v in times.items()}


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        print(json.dumps(_worker(json.loads(sys.argv[2]))))
    else:
        print(json.dumps(main()))

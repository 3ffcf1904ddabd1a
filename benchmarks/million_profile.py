"""Where the exact RK4 step of ``swarmfield bench --sizes 1e6`` spends its time: each compiled pass
of the fused cell-list path (the neighbour queries of the trackers, the law given the neighbours,
the first stage, each later stage with its share of the step), timed inside the step, against what
each pass must move through memory at the stream-triad bandwidth measured in the same run.

    python benchmarks/million_profile.py [--n 1000000] [--steps 5] [--threads N]

Every compiled function the fused loop calls (the numba dispatchers in
:mod:`swarmfield.engine.fused`'s namespace) and the trackers' ``nearest`` are wrapped in a timer;
the wrapped calls are the same calls with the same arguments, so the step's numbers do not change
(the script checks the state against an unwrapped step). Printed per pass: calls per step, wall ms
per step, its share of the step, the bytes it moves per agent (its reads and writes of float64 and
int64 arrays, counted from its arguments: a lower bound, as a neighbour's state is a gather), and
that traffic's time at the measured bandwidth. The bench's own bound (240 B per agent a step:
the state read by 4 stages and written once) is printed beside them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads is not None:
        os.environ["NUMBA_NUM_THREADS"] = str(args.threads)

    import numba
    import numpy as np

    from swarmfield.benchmarks import steps as bench_steps
    from swarmfield.engine import fused
    from swarmfield.engine.loop import StepInput

    n = int(args.n)
    rng = np.random.default_rng(0)
    x, v = bench_steps.make_swarm(n, 3, rng)
    loop, _, method = bench_steps._loops(n)
    bandwidth = bench_steps.stream_triad_bandwidth()
    y = np.stack([x, v])
    perm = loop.preferred_order(y[0])  # the cells' order, as the simulator and the bench sort the agents
    y = np.ascontiguousarray(y[:, :, perm])
    loop.permute(perm)
    now = StepInput(t=0.0, v_target=np.array([[[-5.0, -1.0, 0.0]]]), target_index=np.zeros(1, dtype=np.int64))
    dt = 1e-3

    def step(y):
        applied = loop.evaluate(y[0], y[1], now).applied
        return loop.advance(method, y, dt, now, applied)

    y = step(y)  # compile and build the trackers
    reference = step(y.copy())  # the unwrapped step's numbers

    spent: dict[str, float] = defaultdict(float)
    cpu_spent: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    traffic: dict[str, float] = defaultdict(float)

    def moved(arrays) -> int:
        """Bytes of the (B, N, ...) arrays among a call's arguments, per agent: each read or written once."""
        total = 0
        for a in arrays:
            if isinstance(a, np.ndarray) and n in a.shape:
                total += a.nbytes
            elif isinstance(a, tuple):
                total += moved(a) * n
        return total // n

    def timed(name, fn):
        def call(*a, **k):
            t0, c0 = time.perf_counter(), time.process_time()
            out = fn(*a, **k)
            spent[name] += time.perf_counter() - t0
            cpu_spent[name] += time.process_time() - c0
            calls[name] += 1
            traffic[name] += moved(a)
            return out

        return call

    wrapped = {}
    for name, obj in list(vars(fused).items()):
        if isinstance(obj, numba.core.registry.CPUDispatcher):
            wrapped[name] = obj
            setattr(fused, name, timed(name, obj))
    for tracker in loop.trackers:
        tracker.nearest = timed("tracker.nearest (cell list query)", tracker.nearest)

    again = step(y.copy())
    assert np.array_equal(again, reference), "a wrapped step changed the numbers"
    for d in (spent, cpu_spent, calls, traffic):
        d.clear()

    wall = []
    cpu0 = time.process_time()
    for _ in range(args.steps):
        t0 = time.perf_counter()
        y = step(y)
        wall.append(time.perf_counter() - t0)
    cpu = (time.process_time() - cpu0) / args.steps
    for name, fn in wrapped.items():
        setattr(fused, name, fn)

    S = args.steps
    total = float(np.median(wall))
    print(f"N = {n:,}, {numba.get_num_threads()} threads, {S} timed steps; stream triad {bandwidth / 1e9:.2f} GB/s")
    print(f"step: median {total * 1e3:.1f} ms wall, {cpu * 1e3:.1f} ms CPU (all threads) per step")
    print(f"bench bound: 240 B/agent -> {240 * n / bandwidth * 1e3:.1f} ms")
    print(f"{'pass':<36} {'calls':>5} {'wall ms':>8} {'CPU ms':>8} {'CPU share':>9} {'B/agent':>8} {'at bw, ms':>9}")
    accounted = 0.0
    for name in sorted(spent, key=lambda k: -spent[k]):
        ms = spent[name] / S * 1e3
        accounted += spent[name] / S
        per_agent = traffic[name] / S
        print(
            f"{name:<36} {calls[name] / S:>5.0f} {ms:>8.1f} {cpu_spent[name] / S * 1e3:>8.1f} "
            f"{cpu_spent[name] / S / cpu:>9.1%} {per_agent:>8.0f} {per_agent * n / bandwidth * 1e3:>9.1f}"
        )
    print(f"{'(outside the passes: Python, allocation)':<36} {'':>5} {(total - accounted) * 1e3:>8.1f}")


if __name__ == "__main__":
    main()

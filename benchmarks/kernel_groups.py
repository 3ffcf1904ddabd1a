"""The small kernels whose arguments travel as tuples (vehicle rates, the small QP, the Lyapunov
rounding bound, the swept chord scan), timed in two source trees alternately, in subprocesses on one
thread; prints the CPU time per call of each and the ratio after / before (below 1: faster).

    python benchmarks/kernel_groups.py --before /tmp/k2base/src --after src --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

_CHILD = r"""
import json, time
import numpy as np
from swarmfield.dynamics.vehicles.kernels import MULTIROTOR, rates_compiled
from swarmfield.metrics.lyapunov import lyapunov_rounding
from swarmfield.metrics.swept import _chord_scan
from swarmfield.safety.smallqp import solve_batch

rng = np.random.default_rng(0)
B, N = 8, 500
a, v, s = (rng.normal(0, 3, (B, N, 3)) for _ in range(3))
code = np.full(N, MULTIROTOR, dtype=np.int64)
table = np.tile([0.3, 8.0, 3.0, 6.0, 4.0], (N, 1)).astype(np.float64)
wind = np.zeros(3)
L, K = 4000, 6
A = rng.normal(0, 1, (L, K, 3)); bq = rng.normal(0, 1, (L, K)); used = rng.random((L, K)) < 0.8
bound = rng.uniform(1, 5, L); ud = rng.normal(0, 4, (L, 3))
V = rng.uniform(0, 10, (B, N)); vt = rng.normal(0, 1, (B, 1, 3)); x = rng.normal(0, 30, (B, N, 3))
nbr = rng.integers(-1, N, (B, N)); c = rng.uniform(0.5, 1.5, N); ob = np.full((B, N), -1); obst = np.zeros((0, 3))
xs = rng.normal(0, 30, (20, 2, 60, 3)); pi, pj = np.triu_indices(60, 1); thr = np.full((2, len(pi)), 1.0)
bad = np.zeros((2, len(pi)), dtype=np.bool_)
cases = {
    "vehicle rates (8 x 500 multirotors)": lambda: rates_compiled(a, v, s, wind, code, table),
    "small QP (4000 problems, 6 rows)": lambda: solve_batch(A, bq, used, bound, ud),
    "Lyapunov rounding (8 x 500)": lambda: lyapunov_rounding(V, v, vt, x, nbr, c, ob, obst, c),
    "swept chord scan (20 steps, 2 x 1770 pairs)": lambda: _chord_scan(xs, pi, pj, thr, bad),
}
out = {}
for name, f in cases.items():
    f()  # compile (or load the cache)
    n = 0
    t0 = time.process_time()
    while time.process_time() - t0 < 0.4:
        f()
        n += 1
    out[name] = (time.process_time() - t0) / n
print(json.dumps(out))
"""


def _time(src: str) -> dict:
    env = dict(os.environ, PYTHONPATH=src, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="the old tree's src directory")
    ap.add_argument("--after", required=True, help="the new tree's src directory")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    runs: dict[str, list[list[float]]] = {}
    for _ in range(args.rounds):  # alternately, so that the machine's load falls on both alike
        for k, src in enumerate((args.before, args.after)):
            for name, t in _time(src).items():
                runs.setdefault(name, [[], []])[k].append(t)
    print(f"{'kernel':46s} {'before us':>10s} {'after us':>10s} {'after/before':>13s}")
    for name, (old, new) in runs.items():
        o, n = sorted(old)[len(old) // 2], sorted(new)[len(new) // 2]
        print(f"{name:46s} {o * 1e6:10.1f} {n * 1e6:10.1f} {n / o:13.3f}")


if __name__ == "__main__":
    main()

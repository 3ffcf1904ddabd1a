"""How a compiled kernel's parameters are best passed: a float array, a record, or a named tuple.

The same pair term (the gradient family's repulsion over 8 neighbours of 2x10^4 agents, as
``swarmfield.laws.kernels`` computes it) read from each of the three, timed alternately on one
thread; then the cost of one call of an empty compiled function with each. A record scalar
(``arr[0]``) cannot be an argument of a parallel kernel in numba 0.68 (it fails to lower), so the
record travels as a 1-element structured array, read as ``prm[0].field``: the form
``swarmfield.laws.kernels.LAW_PARAMS`` takes.

``python benchmarks/kernel_records.py [rounds]`` (default 400).
"""

from __future__ import annotations

import sys
import time
from collections import namedtuple

import numba
import numpy as np
from numba import njit, prange

Params = namedtuple("Params", "k k_r p code eps")
RECORD = np.dtype([("k", "f8"), ("k_r", "f8"), ("p", "i8"), ("code", "i8"), ("eps", "f8")], align=True)


@njit(inline="always")
def _pair_from_array(prm, r0, r1, r2):  # pragma: no cover - compiled
    q = r0 * r0 + r1 * r1 + r2 * r2 - 1.0
    D = q * q
    p = int(prm[2])
    Dp = D
    for _ in range(p - 1):
        Dp *= D
    s = -p / (Dp * D) * 4 * q * prm[1]
    return s * r0, s * r1, s * r2


@njit(inline="always")
def _pair_from_fields(prm, r0, r1, r2):  # pragma: no cover - compiled
    q = r0 * r0 + r1 * r1 + r2 * r2 - 1.0
    D = q * q
    p = prm.p
    Dp = D
    for _ in range(p - 1):
        Dp *= D
    s = -p / (Dp * D) * 4 * q * prm.k_r
    return s * r0, s * r1, s * r2


@njit(inline="always")
def _pair_from_record(prm, r0, r1, r2):  # pragma: no cover - compiled
    return _pair_from_fields(prm[0], r0, r1, r2)


def _kernel(pair):
    @njit(parallel=True)
    def kernel(prm, x, index, u):  # pragma: no cover - compiled
        N, K = index.shape
        for i in prange(N):
            a0 = a1 = a2 = 0.0
            for kk in range(K):
                j = index[i, kk]
                t = pair(prm, x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2])
                a0 += t[0]
                a1 += t[1]
                a2 += t[2]
            u[i, 0], u[i, 1], u[i, 2] = a0, a1, a2

    return kernel


@njit
def _nothing(prm):  # pragma: no cover - compiled
    return 0


def main(rounds: int = 400) -> dict:
    N, K = 20000, 8
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 100, (N, 3))
    index = np.clip(np.arange(N)[:, None] + np.arange(1, K + 1)[None], 0, N - 1)
    u = np.empty((N, 3))
    record = np.zeros(1, RECORD)
    record["k"], record["k_r"], record["p"], record["code"], record["eps"] = 5.0, 1.0, 1, 1, 0.1
    kinds = {
        "float array": (_kernel(_pair_from_array), np.array([5.0, 1.0, 1.0, 1.0, 0.1])),
        "record (1-element array)": (_kernel(_pair_from_record), record),
        "named tuple": (_kernel(_pair_from_fields), Params(5.0, 1.0, 1, 1, 0.1)),
    }
    numba.set_num_threads(1)
    out = {}
    for kernel, prm in kinds.values():
        kernel(prm, x, index, u)
    times = {name: [] for name in kinds}
    for _ in range(rounds):
        for name, (kernel, prm) in kinds.items():
            t0 = time.perf_counter()
            kernel(prm, x, index, u)
            times[name].append(time.perf_counter() - t0)
    print(f"one pass, {N} agents x {K} neighbours, one thread, median of {rounds}:")
    for name, t in times.items():
        out[name] = {"kernel_us": float(np.median(t)) * 1e6}
        print(f"  {name:26s} {out[name]['kernel_us']:8.1f} us")
    print("one call of an empty compiled function:")
    for name, (_, prm) in kinds.items():
        _nothing(prm)
        calls = 100_000
        t0 = time.perf_counter()
        for _ in range(calls):
            _nothing(prm)
        out[name]["call_ns"] = (time.perf_counter() - t0) / calls * 1e9
        print(f"  {name:26s} {out[name]['call_ns']:8.0f} ns")
    return out


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))

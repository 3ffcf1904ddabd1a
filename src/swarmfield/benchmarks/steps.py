"""``swarmfield bench``: seconds per exact RK4 step against a baseline and a bandwidth bound.

For each swarm size N, in a fresh subprocess (so that peak memory is that
size's alone):

- the swarm: N agents uniform in a cube sized for a mean nearest-neighbour
  spacing of about 4 security distances (c = 1 m; for a uniform random
  swarm the mean spacing is 0.554 n^(-1/3)), velocities 5 m/s along x plus
  N(0, 1 m/s) per axis, the thesis's sinusoidal law (k = 5, k_r = 1, p = 1,
  u_max/m = 10 m/s^2), target (-5, -1, 0) m/s, dt = 1 ms;
- (a) swarmfield: ``controller.engine: auto`` as a scenario of that size
  gets it (the compiled law, cell-list neighbours), timed over whole steps
  (``ClosedLoop.advance`` plus the evaluation at t_n that the simulator
  makes anyway);
- (b) the baseline written the obvious way, in the same process: the numpy
  law (:class:`~swarmfield.laws.thesis.ThesisLaw`) with ``scipy.spatial.cKDTree``
  rebuilt and queried at every RK4 stage (``workers=-1``);
- (c) a lower bound on the step time: the bytes a step must move at the
  least (each of the 4 stages reads the state, 48 B per agent, and the step
  writes it once, 48 B: 240 B per agent) divided by a measured stream-triad
  bandwidth.

The median over several steps after a warm-up step is reported (and the
mean, which includes the occasional rebuild of the neighbour index). Peak
memory is the growth of the process's peak resident set from just before
the swarm is made to the end (the peak is reset first through
/proc/self/clear_refs where Linux allows it), per agent: everything the
run holds, state included, with nothing recorded.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from swarmfield.dynamics.integrators import RK4
from swarmfield.engine.build import make_law, make_loop
from swarmfield.engine.governor import ThreadGovernor
from swarmfield.engine.loop import ClosedLoop, StepInput
from swarmfield.engine.progress import SILENT
from swarmfield.scenario.load import load_scenario

__all__ = ["bench", "BenchResult", "stream_triad_bandwidth", "make_swarm"]

BYTES_PER_AGENT_STEP = 240
SPACING = 4.0  # mean nearest-neighbour spacing, in security distances


@dataclass
class BenchResult:
    n: int
    dim: int
    swarmfield_s_per_step: float
    swarmfield_mean_s_per_step: float
    baseline_s_per_step: float | None
    bound_s_per_step: float
    speedup: float | None
    agent_steps_per_s: float
    peak_bytes_per_agent: float
    baseline_note: str = ""
    threads: int | None = None
    threading_layer: str | None = None

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def stream_triad_bandwidth(n: int = 2**24, repeats: int = 5) -> float:
    """Best-of bandwidth of a = b + s c over float64 arrays of ``n`` elements, bytes/s (3 arrays moved)."""
    b = np.ones(n)
    c = np.full(n, 2.0)
    a = np.empty(n)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.multiply(c, 3.0, out=a)
        np.add(a, b, out=a)
        best = min(best, time.perf_counter() - t0)
    # numpy does the triad in two passes: 5 array traversals in all
    return 5 * 8 * n / best


def make_swarm(n: int, dim: int, rng: np.random.Generator):
    """Positions and velocities (1, n, 3) as in the module doc."""
    side = (SPACING / 0.554) * n ** (1.0 / dim) if dim == 3 else (SPACING / 0.5) * n ** (1.0 / dim)
    x = np.zeros((1, n, 3))
    x[0, :, :dim] = rng.uniform(0.0, side, (n, dim))
    v = np.zeros((1, n, 3))
    v[0, :, 0] = 5.0
    v[0, :, :dim] += rng.normal(0.0, 1.0, (n, dim))
    return x, v


def _scenario(n: int):

    return load_scenario("case1", values={"swarm.formation.ring.count": n, "controller.repulsive.type": "sinusoidal"})


def _loops(n: int):

    scn = _scenario(n)
    ones = np.ones((1, n))
    params = dict(
        security_distance=ones, obstacle_clearance=ones, max_acceleration=10.0 * ones, obstacles=np.zeros((0, 3))
    )
    ours = make_loop(scn, **params)

    class KDTreeSearch:
        """The obvious way: a fresh cKDTree at every call."""

        def nearest(self, positions):

            out = np.empty(positions.shape[:2], dtype=np.int64)
            for b in range(positions.shape[0]):
                _, idx = cKDTree(positions[b]).query(positions[b], k=2, workers=-1)
                out[b] = idx[:, 1]
            return out

    base = ClosedLoop(make_law(scn), KDTreeSearch(), **params)
    return ours, base, RK4


def _time_steps(loop, method, y, steps: int, limit_s: float, with_mean: bool = False, governed: bool = True):
    """Median (and mean) seconds per step from state ``y`` (2, 1, N, 3), after a warm-up step; the
    thread count chosen as the simulator chooses it (:mod:`swarmfield.engine.governor`) unless not ``governed``."""
    vt = np.array([[[-5.0, -1.0, 0.0]]])
    order = getattr(loop, "preferred_order", None)
    perm = order(y[0]) if order is not None else None
    if perm is not None:  # as the simulator does every RESORT_EVERY steps
        y = np.ascontiguousarray(y[:, :, perm])
        loop.permute(perm)
    times = []
    t_total = time.perf_counter()
    governor = ThreadGovernor.for_run(y.shape[1] * y.shape[2]) if governed else ThreadGovernor(False)
    try:
        for k in range(steps + 1):  # the first is a warm-up (compilation, caches)
            t0 = time.perf_counter()
            governor.begin()
            now = StepInput(t=0.0, v_target=vt, target_index=np.zeros(y.shape[1], dtype=np.int64))
            applied = loop.evaluate(y[0], y[1], now).applied
            # as the simulator: the evaluation's diagnostics are dropped before the step
            y = loop.advance(method, y, 0.001, now, applied)
            del applied
            governor.end()
            if k:
                times.append(time.perf_counter() - t0)
            if time.perf_counter() - t_total > limit_s and len(times) >= 1:
                break
    finally:
        governor.close()
    median = float(np.median(times)) if times else None
    if with_mean:
        return median, (float(np.mean(times)) if times else None)
    return median


def _status_kib(key: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak() -> int:
    """Reset the peak resident set to the current one (Linux: /proc/self/clear_refs); return current bytes."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    rss = _status_kib("VmRSS")
    return 0 if rss is None else rss * 1024


def _peak_bytes() -> int:
    hwm = _status_kib("VmHWM")
    if hwm is not None:
        return hwm * 1024

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def run_one(n: int, dim: int, steps: int, baseline: bool, baseline_limit_s: float, bandwidth: float) -> BenchResult:
    """Measure one size in this process (see the module doc)."""
    rng = np.random.default_rng(0)
    # Compile on a small swarm first, so that the large one's memory is its own.
    _warm, _, method = _loops(1000)
    _time_steps(_warm, method, np.stack(make_swarm(1000, dim, rng)), steps=1, limit_s=60)
    rss0 = _reset_peak()
    ours, base, method = _loops(n)
    t_ours, mean_ours = _time_steps(
        ours, method, np.stack(make_swarm(n, dim, np.random.default_rng(1))), steps, limit_s=120, with_mean=True
    )
    peak = max(_peak_bytes() - rss0, 0) / n
    del ours
    t_base, note = None, ""
    if baseline:
        y = np.stack(make_swarm(n, dim, np.random.default_rng(1)))  # the same swarm
        t_base = _time_steps(base, method, y, max(1, steps // 2), limit_s=baseline_limit_s, governed=False)
    else:
        note = "skipped"
    bound = BYTES_PER_AGENT_STEP * n / bandwidth
    return BenchResult(
        n=n,
        dim=dim,
        swarmfield_s_per_step=t_ours,
        swarmfield_mean_s_per_step=mean_ours,
        baseline_s_per_step=t_base,
        bound_s_per_step=bound,
        speedup=None if t_base is None else t_base / t_ours,
        agent_steps_per_s=n / t_ours,
        peak_bytes_per_agent=peak,
        baseline_note=note,
        **_threads(),
    )


def _threads() -> dict:
    """The threads the kernels ran on and numba's threading layer (after a parallel kernel ran)."""
    import numba

    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run in this process
        layer = None
    return {"threads": numba.get_num_threads(), "threading_layer": layer}


def _worker(n: int, dim: int, steps: int, baseline: bool, baseline_limit_s: float, bandwidth: float) -> dict:
    """One size measured in a fresh subprocess (its peak memory its own): the worker's JSON."""
    args = {
        "n": n,
        "dim": dim,
        "steps": steps,
        "baseline": baseline,
        "baseline_limit_s": baseline_limit_s,
        "bandwidth": bandwidth,
    }
    cmd = [sys.executable, "-m", "swarmfield.benchmarks.steps", json.dumps(args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    if proc.returncode != 0:
        raise RuntimeError(f"bench worker for N = {n} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


#: What keeps a core busy during ``bench --contention``: one CPU-bound process, pure Python.
BUSY = "while True:\n    pass\n"


def contention(sizes: list[int], dim: int = 3, steps: int = 10, log=print, progress=SILENT) -> list[dict]:
    """Each size quiet, then with one CPU-bound process occupying a core, back to back (``bench --contention``).

    Returns, per size, ``n``, ``quiet_s_per_step``, ``busy_s_per_step`` and ``slowdown`` (busy /
    quiet; the fair share on c cores with one other process is c / (c - 1), 2x on 2 cores), and the
    means beside the medians. The swarm and the step are the bench's (module doc).
    """
    rows = []
    progress.section("contention", 2 * len(sizes), unit="runs")
    for n in sizes:
        quiet = _worker(n, dim, steps, False, 0.0, 1.0)
        progress.advance(1)
        busy_proc = subprocess.Popen([sys.executable, "-c", BUSY])
        try:
            time.sleep(0.5)  # the busy process running before the timing starts
            busy = _worker(n, dim, steps, False, 0.0, 1.0)
        finally:
            busy_proc.kill()
            busy_proc.wait()
        progress.advance(1)
        q, b = quiet["swarmfield_s_per_step"], busy["swarmfield_s_per_step"]
        rows.append(
            {
                "n": n,
                "quiet_s_per_step": q,
                "busy_s_per_step": b,
                "slowdown": b / q,
                "quiet_mean_s_per_step": quiet["swarmfield_mean_s_per_step"],
                "busy_mean_s_per_step": busy["swarmfield_mean_s_per_step"],
            }
        )
        log(f"N = {n}: quiet {q:.4g} s/step, one core busy {b:.4g} s/step ({b / q:.2f}x)")
    return rows


def machine(worker: dict | None = None) -> dict:
    """The machine a bench ran on: cores, platform, Python, and (from a ``worker``'s result) the
    kernels' threads and numba's threading layer."""
    worker = worker or {}
    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "threads": worker.get("threads"),
        "threading_layer": worker.get("threading_layer"),
    }


def bench(
    sizes: list[int],
    dim: int = 3,
    steps: int = 5,
    baseline: bool = True,
    baseline_limit_s: float = 60.0,
    log=print,
    progress=SILENT,
) -> dict:
    """Run every size in its own subprocess; return the JSON-ready report. ``progress``: a bar in sizes."""
    bandwidth = stream_triad_bandwidth()
    results = []
    progress.section("swarm sizes", len(sizes), unit="sizes")
    for n in sizes:
        res = _worker(n, dim, steps, baseline, baseline_limit_s, bandwidth)
        log(f"N = {n}: {res['swarmfield_s_per_step']:.4g} s/step")
        results.append(res)
        progress.advance(1)
    return {
        "machine": {**machine(results[0] if results else None), "stream_triad_GBps": bandwidth / 1e9},
        "dt": 0.001,
        "integrator": "rk4",
        "spacing_security_distances": SPACING,
        "results": results,
    }


if __name__ == "__main__":  # the worker: one size, one JSON line on stdout
    args = json.loads(sys.argv[1])
    print(
        json.dumps(
            run_one(
                args["n"], args["dim"], args["steps"], args["baseline"], args["baseline_limit_s"], args["bandwidth"]
            ).to_dict()
        )
    )

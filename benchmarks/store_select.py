"""The fused store's saturation as selects against the same arithmetic as branches, timed in one run.

``swarmfield.engine.fused_kernels._saturated`` is written with selects (``a if c else b``), not
branches: a branch there stopped the compiler vectorising the small-swarm loop, which ran twice as
slowly. This script compiles the fused kernels a second time with ``_saturated`` replaced by
:func:`saturated_by_branches` (the same numbers, checked here) and times the compiled block loop of
small swarms (``run_steps``: batches of Case I's five agents, as the study engine runs them)
through each, alternately in this process. It prints the median of each and their ratio; a ratio
near 1 means the select form no longer buys anything on this machine and compiler.

``python benchmarks/store_select.py [swarms] [rounds] [steps]`` (defaults 256, 21 and 100).
"""

from __future__ import annotations

import inspect
import math
import sys
import time
import types

import numpy as np
from numba import njit

from swarmfield.dynamics.integrators import RK4
from swarmfield.engine import fused
from swarmfield.engine import fused_kernels as fk
from swarmfield.engine.build import make_loop
from swarmfield.engine.fused import FusedThesisLoop
from swarmfield.engine.loop import StepInput
from swarmfield.scenario.load import load_scenario

_SCALE_DOWN = fk._SCALE_DOWN


@njit(inline="always")
def saturated_by_branches(u0, u1, u2, lim, mode):  # pragma: no cover - compiled
    """``_saturated``'s numbers with an early return per case (the form it must not take)."""
    if mode & 2:
        a0 = lim if u0 > lim else (-lim if u0 < -lim else u0)
        a1 = lim if u1 > lim else (-lim if u1 < -lim else u1)
        a2 = lim if u2 > lim else (-lim if u2 < -lim else u2)
        return a0, a1, a2, (abs(u0) > lim) | (abs(u1) > lim) | (abs(u2) > lim)
    if not lim < math.inf:
        return u0, u1, u2, math.sqrt(u0 * u0 + u1 * u1 + u2 * u2) > lim
    big = max(abs(u0), abs(u1), abs(u2))
    if big == math.inf:
        w0 = math.copysign(1.0, u0) if math.isinf(u0) else 0.0
        w1 = math.copysign(1.0, u1) if math.isinf(u1) else 0.0
        w2 = math.copysign(1.0, u2) if math.isinf(u2) else 0.0
        norm = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        k = _SCALE_DOWN
    elif big > 1e150:
        k = _SCALE_DOWN
        w0, w1, w2 = u0 * k, u1 * k, u2 * k
        norm = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    else:
        norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if norm > lim:
            sc = lim / norm
            return u0 * sc, u1 * sc, u2 * sc, True
        return u0, u1, u2, False
    if norm > lim * k:
        sc = lim / norm
        return w0 * sc, w1 * sc, w2 * sc, True
    return w0, w1, w2, False


def branch_form_kernels():
    """``swarmfield.engine.fused_kernels`` compiled again with ``_saturated`` in the branch form
    (:func:`saturated_by_branches`): every kernel the same but for the store."""
    src = inspect.getsource(fk)
    select = inspect.getsource(fk._saturated.py_func)
    branch = inspect.getsource(saturated_by_branches.py_func).replace("saturated_by_branches", "_saturated")
    assert select in src
    src = src.replace(select, branch).replace("cache=True", "cache=False")
    mod = types.ModuleType("fused_kernels_branch_form")
    exec(compile(src, "<fused_kernels, branch form>", "exec"), mod.__dict__)
    return mod


def _case1_batch(swarms: int):
    """A batch of Case I swarms (5 agents) on the fused loop, and its state: what the study engine runs."""
    scn = load_scenario("case1")
    ones = np.ones((swarms, 5))
    loop = make_loop(
        scn, security_distance=ones, obstacle_clearance=ones, max_acceleration=10.0 * ones,
        obstacles=np.zeros((0, 3)), sensing_range=np.inf,
    )  # fmt: skip
    assert type(loop) is FusedThesisLoop, type(loop).__name__
    rng = np.random.default_rng(0)
    y = np.stack([rng.uniform(0.0, 6.0, (swarms, 5, 3)), rng.normal(0.0, 1.0, (swarms, 5, 3))])
    now = StepInput(t=0.0, v_target=np.array([[[1.0, 0.0, 0.0]]]), target_index=np.zeros(swarms, dtype=np.int64))
    return loop, y, now


def main(swarms: int = 256, rounds: int = 21, steps: int = 100) -> dict:
    """Median seconds of one block of ``steps`` RK4 steps (dt = 1 ms) of ``swarms`` Case I swarms,
    through the select form and the branch form, alternately; and their ratio."""
    loop, y, now = _case1_batch(swarms)
    forms = {"select": fk.run_steps, "branch": branch_form_kernels().run_steps}
    outs = {}
    for name, kernel in forms.items():  # compile both, and check they agree
        fused.run_steps = kernel
        outs[name] = loop.run_steps(RK4, y, 1e-3, now, steps)[0]
    fused.run_steps = fk.run_steps
    assert np.array_equal(outs["select"], outs["branch"]), "the two forms must give the same states"
    times: dict[str, list[float]] = {name: [] for name in forms}
    try:
        for r in range(rounds):
            for name in forms if r % 2 == 0 else reversed(list(forms)):
                fused.run_steps = forms[name]
                t0 = time.perf_counter()
                loop.run_steps(RK4, y, 1e-3, now, steps)
                times[name].append(time.perf_counter() - t0)
    finally:
        fused.run_steps = fk.run_steps
    med = {name: float(np.median(t)) for name, t in times.items()}
    ratio = med["branch"] / med["select"]
    print(f"{swarms} Case I swarms, blocks of {steps} RK4 steps, {rounds} alternating rounds, median per block:")
    print(f"  select form (fused_kernels._saturated): {med['select'] * 1e3:.2f} ms")
    print(f"  branch form (same numbers):             {med['branch'] * 1e3:.2f} ms")
    print(f"  branch / select: {ratio:.2f}x")
    return {"select_s": med["select"], "branch_s": med["branch"], "ratio": ratio}


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:4]))

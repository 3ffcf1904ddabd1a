"""Every output a compiled engine kernel is handed comes back written, in every element.

The kernels take their outputs in tuples, and numba 0.68 drops an inlined function's writes through
a tuple of arrays inside a parallel loop's body without a word: the arrays keep what they held. So
each kernel runs twice here on the same input, its outputs filled beforehand with two different
values (NaN and 1e300, -7 and -9, True and False); what comes back must be the same both times.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarmfield.engine.run as engine_run
from swarmfield.engine import batch_kernels, fused
from swarmfield.engine.build import make_law
from swarmfield.engine.fused import FusedCellLoop, FusedThesisLoop
from swarmfield.engine.loop import StepInput, closed_loop_rhs
from swarmfield.engine.run import simulate
from swarmfield.registry import INTEGRATORS
from swarmfield.scenario.load import load_scenario

FILLS = ({"f": np.nan, "i": -7, "b": True}, {"f": 1e300, "i": -9, "b": False})


def _prefilled(kernel, written, fill, seen):
    """``kernel`` with the arrays ``written(args)`` picks filled with ``fill`` first, and copied into ``seen`` after."""

    def call(*args):
        for arr in written(args):
            arr[...] = fill[arr.dtype.kind]
        out = kernel(*args)
        seen.append([arr.copy() for arr in written(args)])
        return out

    return call


def _twice(monkeypatch, module, name, written, run):
    """The arrays ``written`` picks from each call of ``module.name`` during ``run()``, once per fill."""
    kernel = getattr(module, name)
    got = []
    for fill in FILLS:
        seen = []
        with monkeypatch.context() as m:
            m.setattr(module, name, _prefilled(kernel, written, fill, seen))
            run()
        assert seen, f"{name} was not called"
        got.append(seen)
    return got


def _assert_written(got, name):
    first, second = got
    assert len(first) == len(second)
    for call, (a_call, b_call) in enumerate(zip(first, second)):
        for k, (a, b) in enumerate(zip(a_call, b_call)):
            np.testing.assert_array_equal(a, b, err_msg=f"{name}: call {call}, output {k} not written everywhere")


def _small_swarms():
    scn = load_scenario("obstacles", ["controller.obstacle={type: gaussian, gain: 1.0, p: 1}"])
    rng = np.random.default_rng(3)
    B, n = 3, 6
    x = rng.uniform(0, 5.0, (B, n, 3))
    v = rng.normal(0, 1, (B, n, 3))
    loop = FusedThesisLoop(
        make_law(scn), rng.uniform(0.5, 1.0, (B, n)), np.ones((B, n)), rng.uniform(2.0, 12.0, (B, n)),
        np.array([[2.0, 2.0, 2.0]]), sensing_range=3.0,
    )  # fmt: skip
    now = StepInput(t=0.0, v_target=np.array([[[1.0, 0.0, 0.0]]] * B), target_index=np.zeros(B, dtype=np.int64))
    return loop, np.stack([x, v]), now


def test_the_small_swarm_kernels_write_every_output(monkeypatch):
    loop, y, now = _small_swarms()
    rk4 = INTEGRATORS.get("rk4", "integrator")
    got = _twice(monkeypatch, fused, "closed_loop", lambda a: a[4], lambda: loop.evaluate(y[0], y[1], now))
    _assert_written(got, "closed_loop")
    got = _twice(monkeypatch, fused, "run_steps", lambda a: a[6], lambda: loop.run_steps(rk4, y, 1e-3, now, 4, False))
    _assert_written(got, "run_steps")


def _large_swarm(n=400):
    scn = load_scenario("case1", ["controller.obstacle={type: gaussian, gain: 1.0, p: 1}"])
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 4.0 * n ** (1 / 3), (1, n, 3))
    v = np.array([5.0, 0.0, 0.0]) + rng.normal(0, 1, (1, n, 3))
    loop = FusedCellLoop(
        make_law(scn), rng.uniform(0.8, 1.5, (1, n)), np.ones((1, n)), rng.uniform(2.0, 12.0, (1, n)),
        np.array([[10.0, 10.0, 10.0]]), sensing_range=6.0,
    )  # fmt: skip
    now = StepInput(t=0.0, v_target=np.array([[[-5.0, -1.0, 0.0]]]), target_index=np.zeros(1, dtype=np.int64))
    return loop, np.stack([x, v]), now


def _next_stage(step, weights):
    """(nx, nv) of a stage kernel's ``step`` tuple, or none where its ``weights`` say there is no next stage."""
    return () if np.isnan(weights[1]) else step[4:]


def test_the_large_swarm_kernels_write_every_output(monkeypatch):
    loop, y, now = _large_swarm()
    rk4 = INTEGRATORS.get("rk4", "integrator")
    got = _twice(monkeypatch, fused, "law_given_neighbours", lambda a: a[5], lambda: loop.evaluate(y[0], y[1], now))
    _assert_written(got, "law_given_neighbours")
    applied = loop.evaluate(y[0], y[1], now).applied
    steps = []
    # the next stage's state (nx, nv) where there is a next stage (its weight wn not NaN)
    picks = (
        ("first_stage", lambda a: _next_stage(a[1], a[2])),
        ("stage_and_combine", lambda a: _next_stage(a[5], a[6])),
    )
    for name, pick in picks:
        got = _twice(monkeypatch, fused, name, pick, lambda: steps.append(loop.advance(rk4, y, 1e-3, now, applied)))
        _assert_written(got, name)
    # the step's sums (added to, so not filled above) are written too: the stage-by-stage step's numbers
    staged = rk4.step(closed_loop_rhs(loop, now), 0.0, y, 1e-3, f0=np.stack([y[1], applied]))
    for step in steps:
        np.testing.assert_array_equal(step, staged)
    assert not np.array_equal(staged, y)


@pytest.mark.parametrize(
    "overrides, written",
    [
        (["controller.safety=cbf"], lambda a: (*a[6], *a[7])),  # the thesis law's outputs and the filter's
        (["controller.law=gradient_apf"], lambda a: a[6][:8]),  # no filter: the law closed at every stage
    ],
)
def test_the_sensed_batch_kernel_writes_every_output(monkeypatch, overrides, written):
    scn = load_scenario("case1", ["duration=0.05", *overrides])
    assert engine_run._in_blocks(engine_run._build(scn, None, None, None, None))
    got = _twice(monkeypatch, batch_kernels, "run_sensed_steps", written, lambda: simulate(scn))
    _assert_written(got, "run_sensed_steps")

"""The compiled batch loop of the sensed loop (engine.batch_kernels): every compiled law and the
filter in blocks of steps, the same numbers as the simulator's step-by-step loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import swarmfield.engine.run as engine_run
from helpers import batch_and_each_alone, crossing
from swarmfield.engine.run import simulate, simulate_batch
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario

#: Two 4 x 4 lattices crossing at 90 degrees behind the filter: agents are held, then jammed, and
#: the right-hand rule takes over their nominal command (a smaller, shorter crossing than
#: tests/safety/test_robust.py's).
CROSS = crossing(4, 6.0, offset=8.0, cbf={"jam": {"after": 0.2, "hold": 1.0}})

FIELDS = (
    "positions",
    "velocities",
    "acceleration",
    "desired_acceleration",
    "V",
    "neighbour",
    "saturated",
    "filtered",
    "infeasible",
    "jammed",
)


def _blocks_and_steps(monkeypatch, scn):
    """The run in blocks, then step by step (the blocks switched off)."""
    assert engine_run._in_blocks(engine_run._build(scn, None, None, None, None))
    blocks = simulate(scn)
    with monkeypatch.context() as m:
        m.setattr(engine_run, "_in_blocks", lambda run: False)
        steps = simulate(scn)
    return blocks, steps


def _assert_same(blocks, steps):
    for field in FIELDS:
        a, b = getattr(blocks, field), getattr(steps, field)
        assert (a is None) == (b is None), field
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=field)
    assert summary(blocks).to_dict() == summary(steps).to_dict()


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("case1", ["duration=0.6", "controller.law=gradient_apf"]),
        ("case1", ["duration=0.6", "controller.law=olfati_saber"]),
        ("case1", ["duration=0.6", "controller.law=reynolds", "integrator=euler"]),
        ("case1", ["duration=0.4", "controller.law=gradient_apf", "controller.saturation=component"]),
        ("case1", ["duration=0.4", "controller.law=reynolds", "swarm.sensing_range=7.5", "controller.neighbours=2"]),
        ("obstacles", ["duration=0.5", "controller.law=gradient_apf"]),
        ("case1", ["duration=0.6", "controller.safety=cbf"]),
        ("case1", ["duration=0.4", "controller.safety=cbf", "controller.chain_rule=printed"]),
        ("obstacles", ["duration=0.6", "controller.safety=cbf", "controller.cbf.margin=0.2"]),
        ("case1", ["duration=0.4", "controller.safety=cbf", "controller.cbf.form=braking", "controller.law=olfati_saber"]),
        ("obstacles", ["duration=0.5", "controller.safety=cbf", "controller.cbf.form=exponential"]),
        ("case1", ["duration=0.4", "controller.safety=cbf", "controller.cbf.form=exponential", "controller.law=reynolds",
                   "controller.cbf.fallback=drop", "controller.cbf.neighbours=2"]),
    ],
)  # fmt: skip
def test_the_sensed_loop_in_blocks_equals_step_by_step_bit_for_bit(monkeypatch, name, overrides):
    blocks, steps = _blocks_and_steps(monkeypatch, load_scenario(name, overrides))
    _assert_same(blocks, steps)


def _formation(shape: dict, **controller) -> dict:
    """Twelve agents from a random start told to take a shape (one command entry: the shape holds)."""
    return {
        "name": "shape12",
        "seed": 3,
        "duration": 2.0,
        "dt": 0.01,
        "swarm": {
            "formation": {"random": {"count": 12, "size": [30, 30, 0], "min_separation": 3.0}},
            "security_distance": 1.0,
            "max_acceleration": 4.0,
        },
        "controller": {"law": "formation", "k": 1.0, "neighbours": 4, "repulsive": {"type": "gaussian", "gain": 4.0},
                       **controller},
        "commands": [{"at": 0, "velocity": [2, 0, 0], "formation": {**shape, "tolerance": 0.5}}],
    }  # fmt: skip


@pytest.mark.parametrize(
    "shape, controller",
    [
        ({"lattice": {"shape": [4, 3], "spacing": 5.0}, "assign": "optimal"}, {}),
        ({"spacing": 5.0}, {}),
        ({"ring": {"radius": 10.0}, "assign": "optimal"}, {"safety": "cbf", "cbf": {"form": "braking"}}),
    ],
)
def test_a_formation_shape_in_blocks_equals_step_by_step(monkeypatch, shape, controller):
    blocks, steps = _blocks_and_steps(monkeypatch, load_scenario(_formation(shape, **controller)))
    _assert_same(blocks, steps)


def test_jams_and_the_right_hand_rule_in_blocks_equal_step_by_step(monkeypatch):
    blocks, steps = _blocks_and_steps(monkeypatch, load_scenario(CROSS))
    assert blocks.jammed.any() and blocks.filtered.any()  # the detector and the rule were exercised
    _assert_same(blocks, steps)


def test_a_filtered_batch_in_blocks_equals_each_swarm_alone_and_its_metrics_on_the_fly():
    scn = load_scenario(CROSS, ["duration=3.0", "swarm.sensing_range=3.0"])
    batch, online, alones = batch_and_each_alone(scn, np.random.default_rng(5).uniform(0.9, 1.2, 3))
    for b, alone in enumerate(alones):
        for field in ("positions", "acceleration", "jammed"):
            np.testing.assert_array_equal(getattr(batch[b], field), getattr(alone, field), err_msg=field)
        # on the fly the same metrics (the true nearest, past the sensing range), up to the order of sums
        whole, fly = summary(alone).to_dict(), online[b].online.to_dict()
        assert fly["min_distance"] == whole["min_distance"] and fly["jam_time"] == whole["jam_time"]
        assert fly["security_violation"] == whole["security_violation"]
        np.testing.assert_allclose(fly["control_effort"], whole["control_effort"], rtol=1e-12)


@pytest.mark.parametrize("law", ["thesis", "reynolds"])
def test_metrics_on_the_fly_past_a_sensing_range_in_blocks_equal_step_by_step(monkeypatch, law):
    """The metrics measure the true nearest, which a 5 m range hides from Case I's agents (9.4 m
    apart at the start): the blocks give it, the fused thesis loop's and the sensed loop's alike."""
    scn = load_scenario("case1", ["duration=1.0", "swarm.sensing_range=5.0", f"controller.law={law}"])
    run = engine_run._build(scn, None, None, (), None)
    assert run.truth is not None and engine_run._in_blocks(run)
    blocks = simulate_batch(scn, fields=())[0].online.to_dict()
    with monkeypatch.context() as m:
        m.setattr(engine_run, "_in_blocks", lambda run: False)
        steps = simulate_batch(scn, fields=())[0].online.to_dict()
    assert blocks == steps
    assert blocks["min_distance"] < 5.0  # measured past the range


@pytest.mark.parametrize(
    "overrides",
    [
        ["controller.law=gradient_apf", "sensing={position_noise: 0.05}"],  # imperfect sensing
        ["controller.law=gradient_apf", "controller.engine=reference"],  # the numpy law, the reference
        ["controller.safety=cbf", "controller.sample_period=0.01"],  # a command held over ten steps
        ["controller.law=gradient_apf", "swarm.vehicle=multirotor"],  # a vehicle model: the plant steps
    ],
)
def test_what_needs_python_between_steps_runs_step_by_step(overrides):
    scn = load_scenario("case1", ["duration=0.05", *overrides])
    assert not engine_run._in_blocks(engine_run._build(scn, None, None, None, None))

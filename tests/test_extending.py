"""The examples of docs/extending.md run as written: a new law and a new vehicle, each one file and one line."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.registry import LAWS, VEHICLES
from swarmfield.scenario.load import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples" / "extensions.py"


@pytest.fixture
def examples():
    spec = importlib.util.spec_from_file_location("swarmfield_extension_examples", EXAMPLES)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.register()
    yield mod
    LAWS.unregister("soft_separation")
    VEHICLES.unregister("draggy")


def test_a_new_law_runs_from_a_scenario_and_is_its_equation(examples):
    scn = load_scenario(
        "case1",
        ["controller.law=soft_separation", "controller.params={gain: 1.5, radius: 4.0}", "duration=0.5"],
    )
    res = simulate(scn)
    # the first sample's desired command, recomputed from the record with the law's equation
    x, v = res.positions[0], res.velocities[0]
    p = x[:, None, :] - x[None, :, :]
    d = np.linalg.norm(p, axis=-1)
    np.fill_diagonal(d, np.inf)
    with np.errstate(invalid="ignore"):  # inf / inf on the diagonal, masked below
        push = np.where(d < 4.0, (4.0 - d) / d, 0.0)
    expected = -scn.controller.k * (v - res.targets[0]) + 1.5 * np.einsum("ij,ijd->id", push, p)
    np.testing.assert_allclose(res.desired_acceleration[0], expected, rtol=1e-12, atol=1e-12)
    with pytest.raises(Exception, match="controller.params.radius"):
        load_scenario("case1", ["controller.law=soft_separation", "controller.params={radius: -1}"])


def test_a_new_vehicle_runs_and_follows_its_rate(examples):
    scn = load_scenario(
        "case1", ["swarm.vehicle={type: draggy, drag: 0.8}", "duration=0.2", "controller.engine=reference"]
    )
    res = simulate(scn)
    # with RK4 at dt = 1 ms, the velocity change over a step matches the model's rate at its start to O(dt^2)
    dv = (res.velocities[1] - res.velocities[0]) / scn.dt
    rate = res.acceleration[0] - 0.8 * res.velocities[0]
    np.testing.assert_allclose(dv, rate, atol=0.05 * np.abs(rate).max())
    assert not np.allclose(dv, res.acceleration[0], atol=0.05 * np.abs(rate).max())  # the drag acts
    with pytest.raises(Exception, match="swarm.vehicle.drag"):
        load_scenario("case1", ["swarm.vehicle={type: draggy, drag: 0}"])

"""The examples of docs/extending.md run as written: a new law, vehicle and metric, each one file and one line."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import study_columns, summary
from swarmfield.registry import LAWS, METRICS, VEHICLES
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
    METRICS.unregister("peak_speed")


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


def test_a_new_metric_is_in_every_summary_on_the_fly_and_over_a_record(examples):
    full = simulate(load_scenario("case1", ["duration=1.0"]))
    part = simulate(load_scenario("case1", ["duration=1.0", "recording.every=9", "recording.agents=[0]"]))
    speed = np.linalg.norm(full.velocities, axis=-1).max(axis=1)
    a, b = summary(full), summary(part)  # over the record; accumulated at every step
    assert a.peak_speed == pytest.approx(speed.max(), rel=1e-15)
    assert a.peak_speed_time == pytest.approx(full.t[np.argmax(speed)])
    assert (b.peak_speed, b.peak_speed_time) == (a.peak_speed, a.peak_speed_time)
    assert list(a.to_dict())[-2:] == ["peak_speed", "peak_speed_time"]  # in the JSON of run --json
    assert study_columns(a)["peak_speed"] == a.peak_speed  # and in compare's and degrade's tables

"""``controller.cbf.vehicle``: the backup filter's declared vehicle response (lag, tracking error,
jerk) as a margin on every pair; its checks; on RotorPy's quadrotors, within and beyond it."""

from __future__ import annotations

import pytest

from swarmfield.config.controller import VehicleResponseSpec
from swarmfield.engine.run import simulate
from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import summary
from swarmfield.safety.filter import CBFFilter
from swarmfield.safety.response import response_margin
from swarmfield.scenario.load import load_scenario

FILTER = ["controller.safety=cbf", "controller.cbf.max_speed=10.5"]


def test_the_margin_is_twice_the_paths_deviation_over_the_backup_horizon():
    spec = VehicleResponseSpec(lag=0.05, acceleration_error=2.0, jerk=1000.0)
    a, S, T = 10.0, 10.0, 0.01
    H = T + S / a
    D = 3 * (2 * a + 2.0) * 0.05 * H + 0.5 * 2.0 * H * H
    assert response_margin(spec, a, S, T) == pytest.approx(2 * D)
    assert response_margin(VehicleResponseSpec(lag=0, acceleration_error=0), a, S, T) == 0.0
    # the filter a scenario describes carries it on top of its own margin
    scn = load_scenario(
        "case1", [*FILTER, "controller.cbf.margin=0.1", "controller.cbf.vehicle={lag: 0.05, acceleration_error: 2}"]
    )
    assert CBFFilter.from_scenario(scn).margin == pytest.approx(0.1 + response_margin(spec, 10.0, 10.5, 0.001))


@pytest.mark.parametrize(
    "sets, field",
    [
        (["controller.cbf.vehicle={lag: 0.01, acceleration_error: 1, jerk: 1000}"], "controller.cbf.vehicle.lag"),
        (
            ["controller.safety=cbf", "controller.cbf.vehicle={lag: 0.1, acceleration_error: 1}"],
            "controller.cbf.vehicle",
        ),
        (
            ["controller.cbf.form=braking", "controller.cbf.vehicle={lag: 0.1, acceleration_error: 1}"],
            "controller.cbf.vehicle",
        ),
        (["controller.cbf.vehicle={lag: -1, acceleration_error: 1}"], "controller.cbf.vehicle.lag"),
    ],
)
def test_a_response_the_filter_cannot_take_is_refused_by_name(sets, field):
    base = FILTER if sets[0] != "controller.safety=cbf" else []
    with pytest.raises(ScenarioError) as err:
        load_scenario("case1", [*base, *sets])
    assert str(err.value).startswith(field + ":"), str(err.value)


@pytest.mark.heavy
def test_on_rotorpy_the_declared_response_keeps_case1_from_6_5_m_apart_and_without_it_does_not():
    pytest.importorskip("rotorpy")
    base = ["swarm.formation.ring.radius=6.5", "dt=0.002", "duration=2.5", "swarm.vehicle=rotorpy"]
    plain = summary(simulate(load_scenario("case1", [*base, *FILTER])))
    # the hummingbird's velocity setpoint, the bounds benchmarks/rotorpy_bounds.py measures (docs/laws.md)
    declared = "controller.cbf.vehicle={lag: 0.0024, acceleration_error: 110.87, jerk: 8662}"
    within = summary(simulate(load_scenario("case1", [*base, *FILTER, declared])))
    assert plain.violating_pairs and plain.min_distance < 0.9  # the plain filter's plan is a point mass's
    assert not within.violating_pairs and within.min_distance >= 1.0

"""The compiled vehicle models equal their numpy forms (the reference) to 1e-12, limits and flags included."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.config.swarm import VehicleSpec
from swarmfield.dynamics.vehicles.base import (
    build_vehicles,
    project_envelope,
    project_envelope_reference,
    vehicle_rates,
    vehicle_rates_reference,
)
from swarmfield.dynamics.vehicles.multirotor import Multirotor
from swarmfield.engine.run import simulate
from swarmfield.registry import VEHICLES
from swarmfield.scenario.load import load_scenario

SPECS = [
    {"type": "point_mass"},
    {"type": "multirotor", "tau": 0.4, "max_horizontal_speed": 6.0, "max_vertical_speed": 2.0},
    {"type": "fixed_wing", "min_airspeed": 10.0, "max_airspeed": 20.0, "max_climb_rate": 2.0},
    {"type": "multirotor"},
]


def _states(rng, B, N):
    """Commands, velocities, setpoints and gusty wind that reach every limit of the models."""
    a = rng.normal(0.0, 8.0, (B, N, 3))
    v = rng.normal(0.0, 12.0, (B, N, 3))
    s = rng.normal(0.0, 8.0, (B, N, 3))
    wind = rng.normal(0.0, 3.0, (B, N, 3))
    # some setpoints exactly on their speed limits, pushed outward or inward (the anti-windup's branches)
    s[:, ::7, :2] *= (6.0 / np.linalg.norm(s[:, ::7, :2], axis=-1))[..., None]
    s[:, ::5, 2] = 2.0
    return a, v, s, wind


@pytest.mark.parametrize("B, N", [(1, 40), (3, 2000)])  # one thread, then the parallel kernel
def test_compiled_rates_and_envelope_equal_the_numpy_forms(B, N):
    rng = np.random.default_rng(11)
    sizes = [N // 4, N // 4, N // 4, N - 3 * (N // 4)]
    veh = build_vehicles([_spec(spec) for spec in SPECS], sizes)
    assert veh.code is not None
    a, v, s, wind = _states(rng, B, N)
    for w in (wind, np.array([1.0, -2.0, 0.5])):
        got, ref = vehicle_rates(a, v, s, w, veh), vehicle_rates_reference(a, v, s, w, veh)
        for g, r in zip(got[:2], ref[:2], strict=True):
            np.testing.assert_allclose(g, r, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got[2], ref[2])
        assert 0.1 < got[2].mean() < 0.9  # both limited and free agents were checked
        np.testing.assert_allclose(
            project_envelope(v, w, veh), project_envelope_reference(v, w, veh), rtol=0, atol=1e-12
        )


def _spec(spec: dict) -> VehicleSpec:
    return VehicleSpec.model_validate(spec)


def test_a_subclass_of_a_built_in_model_runs_its_own_numpy_form():
    class Sluggish(Multirotor):  # noqa: D101 - a user's variant
        @classmethod
        def rates(cls, a, v, s, wind, veh):
            vd, sd, lim = super().rates(a, v, s, wind, veh)
            return 0.5 * vd, sd, lim

    VEHICLES.register("sluggish_test")(Sluggish)
    try:
        veh = build_vehicles([_spec({"type": "sluggish_test"})], [3])
    finally:
        VEHICLES.unregister("sluggish_test")
    assert veh.code is None
    a, v, s, wind = _states(np.random.default_rng(1), 1, 3)
    np.testing.assert_array_equal(vehicle_rates(a, v, s, wind, veh)[0], vehicle_rates_reference(a, v, s, wind, veh)[0])


def test_a_run_with_the_compiled_vehicles_is_the_run_with_the_numpy_forms(monkeypatch):
    sets = ["swarm.vehicle=multirotor", "wind={velocity: [1, 0, 0], gusts: {intensity: [1, 1, 0.3], "
            "time_constant: [2, 2, 1]}}", "duration=2"]  # fmt: skip
    fast = simulate(load_scenario("case1", sets))
    import swarmfield.dynamics.vehicles.base as base

    monkeypatch.setattr(base, "vehicle_rates", base.vehicle_rates_reference)
    monkeypatch.setattr("swarmfield.engine.plant.vehicle_rates", base.vehicle_rates_reference)
    slow = simulate(load_scenario("case1", sets))
    np.testing.assert_allclose(fast.positions, slow.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.velocities, slow.velocities, rtol=0, atol=1e-9)

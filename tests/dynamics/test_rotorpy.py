"""``swarm.vehicle: rotorpy``: RotorPy's multirotors under its SE3 controller, against RotorPy's own
objects, in the thesis's cases, under every law, behind the filter, mixed with other vehicles."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import summary  # noqa: E402
from swarmfield.registry import LAWS  # noqa: E402
from swarmfield.scenario.load import load_scenario, parse_scenario  # noqa: E402


def _one(vehicle: dict, velocity=(0.0, 0.0, 0.0), target=(3.0, 0.0, 0.0), duration=1.0, dt=0.01, k=2.0):
    """One agent, no neighbours: the thesis law (k) turns it from ``velocity`` to ``target``."""
    return parse_scenario(
        {
            "duration": duration,
            "dt": dt,
            "swarm": {
                "positions": [[0, 0, 0]],
                "velocities": [list(velocity)],
                "vehicle": vehicle,
                "max_acceleration": 6.0,
            },
            "controller": {"k": k},
            "targets": [{"velocity": list(target)}],
        }
    )


@pytest.mark.heavy
@pytest.mark.parametrize("parameters", ["hummingbird", "crazyflie"])
@pytest.mark.parametrize("setpoint", ["velocity", "acceleration"])
def test_the_array_form_flies_rotorpys_own_objects(parameters, setpoint):
    """The numpy form (RK4) against RotorPy's Multirotor.step (RK45) and SE3Control.update, called per
    agent: the same trajectory to the integrators' error."""
    veh = {"type": "rotorpy", "parameters": parameters, "setpoint": setpoint, "control_rate": 200}
    ours = simulate(_one(veh))
    theirs = simulate(_one({**veh, "form": "loop"}))
    np.testing.assert_allclose(
        ours.positions, theirs.positions, atol=1e-3
    )  # RotorPy's RK45 runs at its default rtol 1e-3
    np.testing.assert_allclose(ours.velocities, theirs.velocities, atol=5e-3)
    np.testing.assert_allclose(ours.attitude, theirs.attitude, atol=5e-3)
    # the rotors' lag (hummingbird: 5 ms) is one RK4 step at 200 Hz: their speeds agree to 1 % of the range
    top = {"hummingbird": 1500, "crazyflie": 2500}[parameters]
    np.testing.assert_allclose(ours.rotor_speeds, theirs.rotor_speeds, rtol=0, atol=0.01 * top)
    # it did fly: the turn to 3 m/s is under way and the body tilted into it
    assert ours.velocities[-1, 0, 0] > 1.5
    assert np.abs(ours.attitude[:, 0, 1]).max() > 0.02


@pytest.mark.heavy
def test_a_velocity_step_is_tracked_through_attitude_and_rotors():
    res = simulate(_one({"type": "rotorpy"}, duration=4.0, dt=0.01))
    v = res.velocities[:, 0]
    assert abs(v[-1, 0] - 3.0) < 0.05 and np.abs(v[-1, 1:]).max() < 0.05
    q = res.attitude[:, 0]
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
    # hover rotor speed sqrt(m g / (4 k_eta)) at the start, within the rotors' range throughout
    assert res.rotor_speeds[0, 0] == pytest.approx(np.sqrt(0.5 * 9.81 / (4 * 5.57e-6)))
    assert (res.rotor_speeds >= 0).all() and (res.rotor_speeds <= 1500).all()


@pytest.mark.heavy
def test_case1_converges_on_rotorpy():
    res = simulate(load_scenario("case1", ["swarm.vehicle={type: rotorpy, control_rate: 250}", "dt=0.004"]))
    s = summary(res)
    assert s.convergence_time is not None and s.convergence_time < 4.5
    assert s.min_distance > 0.5
    assert res.attitude.shape == (*res.positions.shape[:2], 4) and np.isfinite(res.attitude).all()
    assert res.rotor_speeds.shape == res.attitude.shape
    assert res.scenario.swarm.vehicle.params["form"] == "numpy"  # the record says which form ran


@pytest.mark.parametrize("law", sorted(LAWS))
def test_every_law_flies_rotorpy(law):
    if law == "orca_pyrvo":
        pytest.importorskip("pyrvo")
        # RVO2's own library is 2-D and a rigid body leaves the plane (its thrust vector's lag):
        # refused by name at the first step out of it; the compiled `orca` flies in 3-D
        with pytest.raises(ScenarioError, match="orca_pyrvo is 2-D"):
            simulate(
                load_scenario("case1", ["controller.law=orca_pyrvo", "duration=2", "dt=0.004", "swarm.vehicle=rotorpy"])
            )
        return
    if law == "formation":  # 24 agents, 25 control periods a step
        res = simulate(load_scenario("formation_change", ["duration=3", "swarm.vehicle=rotorpy"]))
    else:
        res = simulate(
            load_scenario("case1", [f"controller.law={law}", "duration=2", "dt=0.004", "swarm.vehicle=rotorpy"])
        )
    assert np.isfinite(res.positions).all() and np.isfinite(res.attitude).all()
    assert np.abs(res.velocities[-1]).max() < 20


def test_the_filter_on_rotorpy_flies_and_filters():
    sets = ["swarm.vehicle=rotorpy", "controller.safety=cbf", "duration=3", "dt=0.002", "swarm.formation.ring.radius=6"]
    res = simulate(load_scenario("case1", sets))
    s = summary(res)
    assert res.filtered.any() and np.isfinite(res.positions).all()
    assert s.min_distance > 0.5


def test_rotorpy_mixes_with_other_vehicles_per_group():
    scn = parse_scenario(
        {
            "duration": 1.0,
            "dt": 0.01,
            "swarm": {
                "formation": {
                    "groups": [
                        {"lattice": {"shape": [2, 1], "spacing": 5, "velocity": [2, 0, 0]}},
                        {"lattice": {"shape": [2, 1], "spacing": 5, "center": [0, 20, 0], "velocity": [2, 0, 0]}},
                        {"lattice": {"shape": [2, 1], "spacing": 5, "center": [0, 40, 0], "velocity": [2, 0, 0]}},
                    ]
                },
                "vehicle": [
                    {"type": "rotorpy", "parameters": "crazyflie"},
                    "multirotor",
                    {"type": "rotorpy", "parameters": "hummingbird"},
                ],
                "max_acceleration": 5.0,
            },
            "controller": {"k": 1.0},
            "targets": [{"velocity": [3, 0, 0]}],
        }
    )
    res = simulate(scn)
    assert np.isnan(res.attitude[:, 2:4]).all() and np.isfinite(res.attitude[:, [0, 1, 4, 5]]).all()
    # each group's rotors: the crazyflie's hover speed is not the hummingbird's
    assert res.rotor_speeds[0, 0, 0] == pytest.approx(np.sqrt(0.03 * 9.81 / (4 * 2.3e-8)))
    assert res.rotor_speeds[0, 4, 0] == pytest.approx(np.sqrt(0.5 * 9.81 / (4 * 5.57e-6)))
    assert (res.velocities[-1, :, 0] > 2.2).all()


def _error_line(capsys, args) -> str:
    from swarmfield.cli import main

    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_an_unknown_parameter_set_is_one_line_naming_the_field(capsys):
    line = _error_line(capsys, ["validate", "case1", "--set", "swarm.vehicle={type: rotorpy, parameters: bumblebee}"])
    assert "swarm.vehicle.parameters" in line and "bumblebee" in line and "hummingbird" in line


def test_a_command_beyond_the_thrust_is_one_line_naming_the_field(capsys):
    # the crazyflie's thrust over weight is 1.95: 10 m/s^2 straight up needs 19.8 of its 19.2 m/s^2
    line = _error_line(capsys, ["validate", "case1", "--set", "swarm.vehicle={type: rotorpy, parameters: crazyflie}"])
    assert "swarm.max_acceleration" in line and "crazyflie" in line
    line = _error_line(
        capsys, ["validate", "case1", "--set", "swarm.vehicle=rotorpy", "--set", "swarm.max_acceleration=null"]
    )
    assert "swarm.max_acceleration" in line and "unset" in line


def test_without_the_extra_it_is_one_line(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rotorpy", None)
    line = _error_line(capsys, ["validate", "case1", "--set", "swarm.vehicle=rotorpy"])
    assert 'pip install "swarmfield[rotorpy]"' in line


def test_bodies_follow_their_agents_when_the_engine_keeps_cell_order():
    """A compiled law keeps a large swarm in cell order: each RotorPy body (its attitude, rotors,
    parameter set) goes with its agent, so the run is the reference engine's (agent order)."""

    def scn(engine: str):
        box = {"count": 600, "size": [200, 200, 0], "min_separation": 3, "velocity": [5, 0, 0], "velocity_noise": 1}
        return parse_scenario(
            {
                "duration": 0.1,
                "dt": 0.01,
                "seed": 3,
                "swarm": {
                    "formation": {"groups": [{"random": box}, {"random": {**box, "center": [0, 0, 50]}}]},
                    "vehicle": [{"type": "rotorpy", "parameters": "crazyflie"}, "rotorpy"],
                    "security_distance": 1.0,
                    "max_acceleration": 5.0,
                },
                "controller": {"law": "olfati_saber", "k": 1.0, "engine": engine},
                "targets": [{"velocity": [6, 0, 0]}],
            }
        )

    kept, agent_order = simulate(scn("auto")), simulate(scn("reference"))
    np.testing.assert_allclose(kept.positions, agent_order.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(kept.attitude, agent_order.attitude, rtol=0, atol=1e-9)
    np.testing.assert_allclose(kept.rotor_speeds, agent_order.rotor_speeds, rtol=0, atol=1e-6)


def test_sim_vehicle_takes_multirotor_or_rotorpy_by_name(capsys):
    pytest.importorskip("pymavlink")
    line = _error_line(capsys, ["sim-vehicle", "case1", "--vehicle", "fixed_wing"])
    assert line.startswith("swarmfield: error: --vehicle:") and "rotorpy" in line
    line = _error_line(
        capsys, ["sim-vehicle", "case1", "--set", "swarm.vehicle={type: rotorpy, setpoint: acceleration}"]
    )
    assert "swarm.vehicle.setpoint" in line


def test_a_downward_command_beyond_gravity_is_outside_the_quadrotors_envelope():
    """A rotor pushes only along the body's z: a downward acceleration beyond g asks for negative
    collective thrust. RotorPy's SE3Control then clips every rotor to its lowest speed, which leaves no
    moment: the body falls at g, whatever the command. Just inside g a small lateral part already
    asks for a near-horizontal body. The thesis's 10 m/s^2 ball is outside the envelope downward."""
    from swarmfield.dynamics.vehicles.rotorpy import GRAVITY, Bodies, RotorPy, RotorPyParams, _rotation

    def fly(command):
        cols = RotorPy.columns(RotorPyParams(parameters="hummingbird", setpoint="acceleration", control_rate=500.0))
        body = Bodies(1, {k: np.full(1, v) for k, v in cols.items()})
        x, v, s = np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), np.zeros((1, 1, 3))
        lowest = 1.0
        for _ in range(250):
            x, v = body.advance(x, v, s, np.array([[command]]), np.zeros(3), 0.002)
            lowest = min(lowest, float(_rotation(body.q)[0, 0, 2, 2]))
        return v[0, 0], lowest

    v, _ = fly([0.0, 0.0, -12.0])
    assert v[2] >= -GRAVITY * 0.5 - 0.05  # commanded -6 m/s after 0.5 s; free fall gives -4.9
    _, lowest = fly([2.0, 0.0, -9.0])
    assert lowest < 0.5  # F_des = m (2, 0, 0.81): a body tilted beyond 60 degrees
    _, lowest = fly([2.0, 0.0, -5.0])
    assert lowest > 0.85


@pytest.mark.parametrize("key, values", [("control_rate", (100, 500)), ("form", ("numpy", "loop"))])
def test_rotorpy_groups_with_another_controller_loop_are_refused(capsys, key, values):
    """Every rotorpy body of a run is driven by one controller loop in one form: groups that ask for
    two (100 Hz and 500 Hz, numpy and loop) are refused by name rather than run at one of them."""
    a, b = ({"type": "rotorpy", key: v} for v in values)
    veh = "swarm.vehicle=[" + ", ".join("{" + ", ".join(f"{k}: {v}" for k, v in d.items()) + "}" for d in (a, b)) + "]"
    groups = (
        "swarm.formation={groups: [{ring: {count: 2, radius: 4}}, {ring: {count: 2, radius: 4, center: [0, 0, 30]}}]}"
    )
    line = _error_line(capsys, ["run", "case1", "--set", groups, "--set", veh, "--set", "duration=0.05"])
    assert line.startswith(f"swarmfield: error: swarm.vehicle.{key}:") and "same value" in line

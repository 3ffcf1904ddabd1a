"""Vehicle models against their equations, wind and gust statistics, heterogeneous swarms."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.dynamics.vehicles.base import build_vehicles, vehicle_rates
from swarmfield.dynamics.vehicles.fixed_wing import GRAVITY
from swarmfield.dynamics.wind import make_wind
from swarmfield.engine.run import simulate
from swarmfield.metrics.motion import limited_count
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario, parse_scenario


def _one_agent(vehicle: dict, velocity, law_k=1e-9, duration=10.0, dt=0.01, wind=None, target=None, **extra):
    """One agent, no neighbours, a thesis law of negligible gain unless told (so the command is ~0)."""
    data = {
        "duration": duration,
        "dt": dt,
        "integrator": "rk4",
        "swarm": {"positions": [[0, 0, 0]], "velocities": [velocity], "vehicle": vehicle, "max_acceleration": 100.0},
        "controller": {"k": law_k},
        "targets": [{"velocity": target if target is not None else velocity}],
    }
    if wind is not None:
        data["wind"] = wind
    data.update(extra)
    return parse_scenario(data)


def test_point_mass_is_the_thesis_model_bit_for_bit():
    a = simulate(load_scenario("case1", ["duration=1.0"]))
    b = simulate(load_scenario("case1", ["duration=1.0", "swarm.vehicle={type: point_mass}"]))
    np.testing.assert_array_equal(a.positions, b.positions)
    assert limited_count(b).sum() == 0


def test_multirotor_step_response_is_first_order_with_its_time_constant():
    tau = 0.4
    veh = build_vehicles(
        [
            parse_scenario(
                {
                    "duration": 1,
                    "dt": 0.1,
                    "swarm": {
                        "positions": [[0, 0, 0]],
                        "velocities": [[0, 0, 0]],
                        "vehicle": {"type": "multirotor", "tau": tau},
                    },
                    "controller": {"k": 1},
                    "targets": [{"velocity": [0, 0, 0]}],
                }
            ).swarm.vehicle
        ],
        [1],
    )
    # the setpoint steps to 2 m/s (below every limit: 2 / tau = 5 m/s^2 < 8 m/s^2), no command after
    dt, v, s = 1e-3, np.zeros((1, 1, 3)), np.array([[[2.0, 0.0, 0.0]]])
    ts, vs = [], []
    for n in range(2000):
        ts.append(n * dt)
        vs.append(v[0, 0, 0])

        # RK4 on v' = (s - v)/tau with the setpoint fixed
        def f(vv):
            return vehicle_rates(np.zeros((1, 1, 3)), vv, s, np.zeros(3), veh)[0]

        k1 = f(v)
        k2 = f(v + dt / 2 * k1)
        k3 = f(v + dt / 2 * k2)
        k4 = f(v + dt * k3)  # noqa: E702
        v = v + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(vs, 2.0 * (1 - np.exp(-np.array(ts) / tau)), atol=1e-9)


def test_multirotor_in_the_loop_follows_exp_and_respects_its_limits():
    # at rest, target 3 m/s along x with a strong law: the setpoint runs ahead, the vehicle lags by tau
    scn = _one_agent(
        {"type": "multirotor", "tau": 0.3, "max_horizontal_speed": 2.5, "max_horizontal_acceleration": 4.0},
        [0, 0, 0],
        law_k=50.0,
        target=[3, 0, 0],
        duration=6.0,
    )
    res = simulate(scn)
    vx = res.velocities[:, 0, 0]
    assert vx.max() <= 2.5 + 1e-9  # never faster than the speed limit
    accel = np.diff(res.velocities[:, 0, :], axis=0) / scn.dt
    assert np.abs(accel[:, 0]).max() <= 4.0 + 1e-6
    np.testing.assert_allclose(vx[-1], 2.5, atol=1e-6)
    assert limited_count(res)[0] > 0


def test_fixed_wing_turn_at_the_rate_limit_has_the_expected_radius():
    bank = 30.0
    V = 15.0
    # target velocity opposite: a huge lateral command, at the bank limit the whole turn
    scn = _one_agent(
        {"type": "fixed_wing", "min_airspeed": 10, "max_airspeed": 20, "max_bank_angle": bank},
        [0, V, 0],
        law_k=1e-9,
        duration=4.0,
        dt=0.001,
    )
    veh = build_vehicles([scn.swarm.vehicle], [1])
    x, v, s = np.zeros((1, 1, 3)), np.array([[[0.0, V, 0.0]]]), np.zeros((1, 1, 3))

    def left(vv):  # a command of 50 m/s^2 to the left of the velocity, whatever the heading
        return (
            50.0
            * np.stack([-vv[..., 1], vv[..., 0], 0 * vv[..., 2]], axis=-1)
            / np.linalg.norm(vv, axis=-1, keepdims=True)
        )

    pts = []
    dt = 1e-3
    for _ in range(6000):

        def f(xx, vv):
            return vv, vehicle_rates(left(vv), vv, s, np.zeros(3), veh)[0]

        k1x, k1v = f(x, v)
        k2x, k2v = f(x + dt / 2 * k1x, v + dt / 2 * k1v)
        k3x, k3v = f(x + dt / 2 * k2x, v + dt / 2 * k2v)
        k4x, k4v = f(x + dt * k3x, v + dt * k3v)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        pts.append(x[0, 0, :2].copy())
    pts = np.array(pts)
    R = V**2 / (GRAVITY * np.tan(np.radians(bank)))
    centre = np.array([-R, 0.0])  # turning left from the origin heading +y
    np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=1), R, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(v[0, 0]), V, rtol=1e-9)  # the speed does not change in the turn
    assert vehicle_rates(left(v), v, s, np.zeros(3), veh)[2].all()  # and the command is marked not followed


def test_fixed_wing_cannot_stop_and_says_so():
    # target: hover. The speed falls to the minimum air speed and stays there, limited
    scn = _one_agent(
        {"type": "fixed_wing", "min_airspeed": 12, "max_airspeed": 25, "max_acceleration": 3.0},
        [18, 0, 0],
        law_k=5.0,
        target=[0, 0, 0],
        duration=5.0,
    )
    res = simulate(scn)
    speed = np.linalg.norm(res.velocities[:, 0], axis=1)
    assert speed.min() >= 12 - 1e-6
    np.testing.assert_allclose(speed[-1], 12, atol=1e-3)
    assert limited_count(res)[0] >= 0.9 * (len(res.t) - 1)
    assert summary(res).convergence_time is None


def test_fixed_wing_in_wind_keeps_its_air_speed_and_drifts_over_ground():
    # a constant 5 m/s cross wind: the air speed stays at 15 m/s, the ground speed is the vector sum
    scn = _one_agent(
        {"type": "fixed_wing", "min_airspeed": 10, "max_airspeed": 20},
        [15, 5, 0],
        law_k=1e-9,
        wind={"velocity": [0, 5, 0]},
        duration=2.0,
    )
    res = simulate(scn)
    np.testing.assert_allclose(res.velocities[-1, 0], [15, 5, 0], atol=1e-9)
    with pytest.raises(Exception, match="air speed"):
        simulate(
            _one_agent(
                {"type": "fixed_wing", "min_airspeed": 10, "max_airspeed": 20},
                [15, 0, 0],
                wind={"velocity": [14, 0, 0]},
            )
        )


def test_gusts_match_their_settings_over_many_steps():
    rng = np.random.default_rng(0)
    dt, tau, sigma = 0.05, [1.0, 2.0, 0.5], [2.0, 1.0, 0.5]
    spec = parse_scenario(
        {
            "duration": 1,
            "dt": dt,
            "swarm": {"positions": [[0, 0, 0]], "velocities": [[0, 0, 0]]},
            "controller": {"k": 1},
            "targets": [{"velocity": [0, 0, 0]}],
            "wind": {"velocity": [1, 0, 0], "gusts": {"intensity": sigma, "time_constant": tau}},
        }
    ).wind
    field = make_wind(spec, 1, 400, dt, rng)
    samples = [field.now()]
    for _ in range(2000):
        field.step(rng)
        samples.append(field.now())
    w = np.array(samples)[:, 0]  # (S, N, 3)
    g = w - np.array([1.0, 0, 0])
    # 400 agents x 2001 samples, correlated over tau/dt steps: the mean's standard error is < 0.015 sigma
    assert np.all(np.abs(g.mean(axis=(0, 1))) <= 0.05 * np.array(sigma))
    np.testing.assert_allclose(g.std(axis=(0, 1)), sigma, rtol=0.03)
    lag1 = (g[1:] * g[:-1]).mean(axis=(0, 1)) / g.var(axis=(0, 1))
    np.testing.assert_allclose(lag1, np.exp(-dt / np.array(tau)), atol=0.01)


def test_wind_and_vehicles_are_deterministic_under_a_seed():
    over = [
        "duration=1.0",
        "swarm.vehicle={type: multirotor}",
        "wind={velocity: [1, 0, 0], gusts: {intensity: [1, 1, 0.3], time_constant: [1, 1, 1]}}",
    ]
    a = simulate(load_scenario("case1", over))
    b = simulate(load_scenario("case1", over))
    np.testing.assert_array_equal(a.positions, b.positions)
    c = simulate(load_scenario("case1", over + ["seed=1"]))
    assert not np.array_equal(a.positions, c.positions)
    # gusts push even a point mass; a constant wind alone does not
    still = simulate(load_scenario("case1", ["duration=1.0"]))
    calm = simulate(load_scenario("case1", ["duration=1.0", "wind={velocity: [3, 0, 0]}"]))
    np.testing.assert_allclose(calm.positions, still.positions, atol=1e-9)


def test_a_heterogeneous_swarm_has_one_vehicle_per_group():
    scn = load_scenario(
        "head_on", ["duration=2.0", "swarm.vehicle=[{type: multirotor, max_horizontal_speed: 6}, {type: point_mass}]"]
    )
    res = simulate(scn)
    n = scn.n_agents // 2
    assert np.linalg.norm(res.velocities[:, :n, :2], axis=-1).max() <= 6 + 1e-9
    assert limited_count(res)[n:].sum() == 0


@pytest.mark.parametrize(
    "override, field",
    [
        ("swarm.vehicle={type: multirotor, tau: 0}", "swarm.vehicle.tau"),
        ("swarm.vehicle={type: jet}", "swarm.vehicle"),
        ("swarm.vehicle={type: fixed_wing, min_airspeed: 30}", "swarm.vehicle.min_airspeed"),
        ("swarm.vehicle={type: fixed_wing, max_climb_rate: 20}", "swarm.vehicle.max_climb_rate"),
        ("swarm.vehicle={type: fixed_wing, max_bank_angle: 90}", "swarm.vehicle.max_bank_angle"),
        ("swarm.vehicle=[{type: multirotor}]", "swarm.vehicle"),
        ("swarm.vehicle={type: multirotor, taux: 1}", "swarm.vehicle.taux"),
        ("swarm.vehicle={type: fixed_wing}", "swarm.formation"),  # the ring starts the agents too slow
        ("wind={velocity: [1, .nan, 0]}", "wind.velocity"),
        ("wind={gusts: {intensity: [1, 1, -1], time_constant: [1, 1, 1]}}", "wind.gusts.intensity"),
        ("wind={gusts: {intensity: [1, 1, 1], time_constant: [1, 0, 1]}}", "wind.gusts.time_constant"),
        ("wind={gusts: {intensity: [1, 1, 1]}}", "wind.gusts.time_constant"),
        ("wind={speed: 3}", "wind.speed"),
    ],
)
def test_bad_vehicle_and_wind_input_is_one_line_and_exit_2(one_line_error, override, field):
    one_line_error(["run", "case1", "--set", override], field)


def test_a_fixed_wing_given_too_slow_explicit_velocities_names_them(one_line_error):
    one_line_error(
        [
            "run",
            "case1",
            "--set",
            "swarm.formation=null",
            "--set",
            "swarm.positions=[[0, 0], [5, 0]]",
            "--set",
            "swarm.velocities=[[0, 0], [0, 0]]",
            "--set",
            "swarm.vehicle={type: fixed_wing}",
        ],
        "swarm.velocities",
    )


@pytest.mark.parametrize("law", ["olfati_saber", "thesis"])
def test_mixed_vehicles_in_gusts_fly_the_same_whatever_order_the_engine_keeps(law):
    """A compiled law keeps a large swarm in cell order (the sensed loop's, and the fused thesis law
    on the cell list): each agent's vehicle parameters and gust go with it (the reference engine
    keeps agent order), so the two runs are the same numbers."""

    def scn(engine: str):
        box = {"count": 600, "size": [200, 200, 0], "min_separation": 3, "velocity": [15, 0, 0], "velocity_noise": 1}
        return parse_scenario(
            {
                "duration": 0.3,
                "dt": 0.01,
                "seed": 3,
                "swarm": {
                    "formation": {"groups": [{"random": box}, {"random": {**box, "center": [0, 0, 50]}}]},
                    "vehicle": [{"type": "multirotor"}, {"type": "fixed_wing", "min_airspeed": 10}],
                    "security_distance": 1.0,
                    "max_acceleration": 10.0,
                },
                "controller": {"law": law, "k": 1.0, "engine": engine},
                "targets": [{"velocity": [15, 0, 0]}],
                "wind": {"velocity": [1, 0, 0], "gusts": {"intensity": [1, 1, 0.2], "time_constant": [1, 1, 1]}},
            }
        )

    kept, agent_order = simulate(scn("auto")), simulate(scn("reference"))
    ran = kept.scenario.controller  # the fused thesis law on the cell list; the sensed loop's compiled law
    assert (ran.engine, ran.neighbour_search) == (
        ("fused", "cell_list") if law == "thesis" else ("auto", "brute_force")
    )
    np.testing.assert_allclose(kept.positions, agent_order.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(kept.velocities, agent_order.velocities, rtol=0, atol=1e-9)


def test_one_vehicle_for_a_swarm_of_groups_flies_every_group():
    from swarmfield.config.swarm import VehicleSpec

    veh = build_vehicles([VehicleSpec(type="multirotor", tau=0.5)], [100, 100])
    assert len(veh.index) == 200 and len(veh.columns[0]["tau"]) == 200 and (veh.table[:, 0] == 0.5).all()
    res = simulate(load_scenario("head_on", ["swarm.vehicle={type: multirotor, tau: 0.5}", "duration=0.5"]))
    assert np.isfinite(res.positions).all() and res.positions.shape[1] == 200

"""The literature's laws, each against a property its paper or library states."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.laws.apf import potential_force
from swarmfield.metrics.summary import summary
from swarmfield.registry import POTENTIALS
from swarmfield.scenario.generators import target_array
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import BRUTE_FORCE_UP_TO, k_nearest, sense


@pytest.mark.parametrize("family", ["gradient", "gaussian", "sinusoidal"])
def test_gradient_apf_force_is_minus_the_gradient_of_its_potential(family):
    fam = POTENTIALS.get(family)
    rng = np.random.default_rng(0)
    x_i = rng.normal(size=3) * 0.8
    # neighbours 1.0 to 1.6 m away, outside and inside-free of the sphere c = 0.7 (q >= 0.5 m^2)
    dirs = rng.normal(size=(4, 3))
    others = x_i + dirs / np.linalg.norm(dirs, axis=1)[:, None] * np.array([1.0, 1.2, 1.4, 1.6])[:, None]
    c, gain, p = 0.7, 2.5, 2

    def energy(x):
        q = np.sum((x - others) ** 2, axis=1) - c * c
        return gain * np.sum(fam.value(q * q, p))

    r = (x_i - others)[None, None]
    force = potential_force(fam, p, gain, r, np.full((1, 1), c), np.ones((1, 1, 4), bool))[0, 0]
    h = 1e-6
    grad = np.array([(energy(x_i + h * e) - energy(x_i - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(force, -grad, rtol=1e-6, atol=1e-9)


def test_olfati_saber_converges_to_its_lattice_spacing():
    # Olfati-Saber (2006), Sec. VIII: from a random start, neighbours within r settle at d (an alpha-lattice).
    d = 3.0
    data = {
        "name": "lattice",
        "seed": 2,
        "duration": 30.0,
        "dt": 0.02,
        "swarm": {
            "formation": {"random": {"count": 20, "size": [8, 8, 0], "min_separation": 0.5}},
            "security_distance": 0.4,
        },
        "controller": {"law": "olfati_saber", "k": 1.0, "params": {"d": d}, "neighbours": 12},
        "targets": [{"velocity": [1, 0, 0]}],
        "recording": {"every": 50},
    }
    res = simulate(load_scenario(data))
    x = res.positions[-1]
    dist = np.linalg.norm(x[:, None] - x[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    near = dist < 1.2 * d  # neighbours within the interaction range r
    dev = np.abs(dist[near] - d) / d
    # a quasi alpha-lattice (Eq. 11 with delta): every neighbour distance within 1 % of d
    # (measured: 1e-9). Without Algorithm 2's position feedback the flock may split into
    # groups (it did here: 5); each group is a lattice, with at least one neighbour pair each.
    assert near.sum() >= 2 * 15
    assert dev.max() < 0.01, dev.max()
    # and the flock moves at v*
    np.testing.assert_allclose(res.velocities[-1], np.broadcast_to([1.0, 0, 0], (20, 3)), atol=1e-3)


def test_reynolds_rules_point_the_right_way():
    from swarmfield.laws.boids import Reynolds

    x = np.array([[[0.0, 0, 0], [1.0, 0, 0], [0.0, 5.0, 0]]])
    v = np.array([[[0.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0]]])
    nb = sense(
        x,
        v,
        np.zeros((1, 1, 3)),
        2,
        np.inf,
        np.full((1, 3), 0.1),
        np.full((1, 3), 0.1),
        np.full((1, 3), np.inf),
        np.zeros((0, 3)),
    )
    sep = Reynolds(k=0.0, separation=(1.0, 3.0), alignment=(0.0, 6.0), cohesion=(0.0, 6.0))(nb)[0]
    assert sep[0, 0] < 0 and sep[1, 0] > 0  # agents 0 and 1 pushed apart along x
    ali = Reynolds(k=0.0, separation=(0.0, 3.0), alignment=(1.0, 6.0), cohesion=(0.0, 6.0))(nb)[0]
    assert ali[0, 0] > 0  # agent 0 turns toward agent 2's velocity (+x), the mean of its two neighbours'
    coh = Reynolds(k=0.0, separation=(0.0, 3.0), alignment=(0.0, 6.0), cohesion=(1.0, 6.0))(nb)[0]
    np.testing.assert_allclose(coh[0], [0.5, 2.5, 0.0])  # toward the neighbours' centroid


def test_orca_keeps_pyrvo_circle_example_collision_free():
    # RVO2's own example (examples/Circle.cc): agents on a circle swap to antipodal points.
    # Here 40 agents on a 30 m circle, radius 1.5 m (c = 3 m), max speed 2 m/s, through our loop.
    pytest.importorskip("pyrvo")
    n, R = 40, 30.0
    ang = 2 * np.pi * np.arange(n) / n
    pos = np.stack([R * np.cos(ang), R * np.sin(ang)], axis=1)
    # one target per group: each agent is its own group, flying at 2 m/s toward its antipode
    groups = [{"lattice": {"shape": [1, 1], "spacing": 1.0, "center": [float(p[0]), float(p[1]), 0.0]}} for p in pos]
    vel = [[float(-2 * np.cos(a)), float(-2 * np.sin(a)), 0.0] for a in ang]
    data = {
        "name": "circle",
        "duration": 35.0,
        "dt": 0.25,
        "integrator": "euler",
        "swarm": {"formation": {"groups": groups}, "security_distance": 3.0, "max_acceleration": 1e6},
        "controller": {
            "law": "orca",
            "k": 1.0,
            "sample_period": 0.25,
            "neighbours": 10,
            "params": {
                "time_horizon": 10.0,
                "time_horizon_obstacles": 10.0,
                "neighbour_distance": 15.0,
                "max_speed": 2.0,
                "tau": 0.25,
            },
        },
        "targets": [{"groups": vel}],
    }
    res = simulate(load_scenario(data))
    s = summary(res)
    # RVO2's guarantee is for its own discrete steps, in single precision: collision-free to 1 %
    assert s.min_distance > 3.0 * 0.99, s.min_distance
    # pyrvo's own run of the example (its own integration, no acceleration bound) for comparison
    import pyrvo

    sim = pyrvo.RVOSimulator()
    sim.set_time_step(0.25)
    sim.set_agent_defaults(15.0, 10, 10.0, 10.0, 1.5, 2.0)
    for p in pos:
        sim.add_agent((float(p[0]), float(p[1])))
    own_min = np.inf
    for _ in range(140):
        P = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
        d = np.linalg.norm(P[:, None] - P[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        own_min = min(own_min, d.min())
        for i in range(n):
            sim.set_agent_pref_velocity(i, tuple(vel[i][:2]))
        sim.do_step()
    assert own_min > 3.0 * 0.99
    # both jam in the middle at the same radius (a symmetric ORCA deadlock; measured 19.44 m by pyrvo)
    ours = np.linalg.norm(res.positions[-1, :, :2], axis=1).mean()
    assert ours == pytest.approx(np.linalg.norm(P, axis=1).mean(), rel=0.02)


def test_orca_pyrvo_refuses_three_dimensions():
    pytest.importorskip("pyrvo")
    from swarmfield.errors import ScenarioError

    scn = load_scenario("case1", ["controller.law=orca_pyrvo", "targets.0.velocity=[-5, -1, 1]", "duration=0.01"])
    with pytest.raises(ScenarioError, match="orca_pyrvo is 2-D"):
        simulate(scn)


@pytest.mark.parametrize("n", [60, BRUTE_FORCE_UP_TO + 40])
def test_k_nearest_is_the_sorted_brute_force_answer(n):
    rng = np.random.default_rng(n)
    x = rng.uniform(-10, 10, size=(2, n, 3))
    got = k_nearest(x, 5, radius=4.0)
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1)
    d[:, np.arange(n), np.arange(n)] = np.inf
    order = np.argsort(d, axis=2, kind="stable")[:, :, :5]
    want = np.where(np.take_along_axis(d, order, axis=2) <= 4.0, order, -1)
    np.testing.assert_array_equal(got, want)


def test_per_group_targets_give_each_group_its_own_velocity():
    scn = load_scenario("head_on")
    t = target_array(scn)
    assert t.shape == (1, 200, 3)
    np.testing.assert_array_equal(t[0, :100], np.broadcast_to([5.0, 0, 0], (100, 3)))
    np.testing.assert_array_equal(t[0, 100:], np.broadcast_to([-5.0, 0, 0], (100, 3)))
    res = simulate(load_scenario("head_on", ["duration=0.5", "controller.repulsive.type=none"]))
    # no repulsion and already at v*: both groups fly on unchanged
    np.testing.assert_allclose(res.velocities[-1], t[0], atol=1e-12)


def test_r_min_lower_bounds_for_case1():
    from swarmfield.studies.rmin import r_min_lower_bound

    b = r_min_lower_bound(10.0, 1.0, 10.0, 5)
    assert b["any_motion"] == pytest.approx(np.sqrt(10.0))
    assert b["symmetric_planar"] == pytest.approx(10 * np.sqrt(2 * (1 / (2 * np.sin(np.pi / 5))) / 10))
    assert b["any_motion"] < b["symmetric_planar"] < b["radial_braking"]
    # a pair that starts closer than the bound and flies straight in cannot be saved:
    # the best the pair can do against its meeting point is A t*^2 apart
    r = 0.9 * b["any_motion"]
    assert 10.0 * (r / 10.0) ** 2 < 1.0

"""The formation law, its shapes, formation changes on the timeline, and their bad input."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from swarmfield.cli import main
from swarmfield.config.mission import Shape
from swarmfield.engine.build import make_law
from swarmfield.engine.run import simulate
from swarmfield.laws.apf import GradientAPF
from swarmfield.laws.shapes import FormationSchedule, assign_slots, formation_error, formation_plan, shape_error
from swarmfield.laws.thesis import potential_settings
from swarmfield.metrics.commands import command_response
from swarmfield.metrics.distances import min_distance, security_violation
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense


@pytest.fixture(scope="module")
def change_run():
    """The built-in formation_change scenario, whole (lattice, ring once formed, waypoint once formed)."""
    return simulate(load_scenario("formation_change"))


def chain(spacing: float = 4.5, **extra) -> dict:
    """Six agents in a line 3 m apart, told to hold a spacing."""
    return {
        "name": "chain",
        "duration": 40.0,
        "dt": 0.05,
        "swarm": {
            "formation": {"lattice": {"shape": [6, 1], "spacing": 3.0, "velocity": [1, 0, 0]}},
            "max_acceleration": 4.0,
        },
        "controller": {"law": "formation", "k": 1.0, "neighbours": 2},
        "commands": [{"at": 0, "velocity": [1, 0, 0], "formation": {"spacing": spacing, "tolerance": 0.05}}],
        **extra,
    }


def _state(rng, n=7):
    x = rng.uniform(-10, 10, (1, n, 3))
    v = rng.normal(0, 2, (1, n, 3))
    return x, v


def test_the_slot_law_is_its_equation():
    rng = np.random.default_rng(1)
    scn = load_scenario(
        "formation_change",
        ["controller.repulsive=null", "controller.params={k_p: 0.7, k_a: 1.3}", "controller.neighbours=3"],
    )
    law = make_law(scn)
    n = scn.n_agents
    x, v = _state(rng, n)
    vt = np.array([[[3.0, 0.0, 0.0]]])
    nb = sense(x, v, vt, 3, np.inf, np.ones((1, n)), np.ones((1, n)), np.full((1, n), np.inf), np.zeros((0, 3)))
    plan = formation_plan(scn, x[0])
    nb = FormationSchedule(plan).attach(nb, np.zeros(1, dtype=np.int64))
    got = law(nb)[0]
    r = plan.slots[0]
    for i in range(n):
        js = nb.index[0, i]
        shape = np.mean([(x[0, i] - x[0, j]) - (r[i] - r[j]) for j in js], axis=0)
        align = np.mean([v[0, i] - v[0, j] for j in js], axis=0)
        want = -1.0 * (v[0, i] - vt[0, 0]) - 1.3 * align - 0.7 * shape
        np.testing.assert_allclose(got[i], want, rtol=1e-12, atol=1e-12)


def test_the_spacing_law_is_its_equation():
    rng = np.random.default_rng(2)
    scn = load_scenario(chain(6.0), ["controller.neighbours=4"])
    law = make_law(scn)
    x, v = _state(rng, 6)
    vt = np.array([[[1.0, 0.0, 0.0]]])
    nb = sense(x, v, vt, 4, np.inf, np.ones((1, 6)), np.ones((1, 6)), np.full((1, 6), np.inf), np.zeros((0, 3)))
    nb = FormationSchedule(formation_plan(scn, x[0])).attach(nb, np.zeros(1, dtype=np.int64))
    got = law(nb)[0]
    for i in range(6):
        terms = []
        for j in nb.index[0, i]:
            r = x[0, i] - x[0, j]
            d = np.linalg.norm(r)
            if d <= 1.2 * 6.0:
                terms.append((d - 6.0) * r / d)
        shape = np.mean(terms, axis=0) if terms else np.zeros(3)
        align = np.mean([v[0, i] - v[0, j] for j in nb.index[0, i]], axis=0)
        np.testing.assert_allclose(got[i], -(v[0, i] - vt[0, 0]) - align - shape, rtol=1e-12, atol=1e-12)


def test_with_repulsion_the_law_is_gradient_apf_plus_alignment_and_shape():
    rng = np.random.default_rng(3)
    scn = load_scenario("formation_change", ["controller.params={k_p: 0.7, k_a: 1.3}", "controller.neighbours=4"])
    n = scn.n_agents
    x = rng.uniform(-6, 6, (1, n, 3)) * np.array([1.0, 1.0, 0.0])  # packed: the repulsion acts
    v = rng.normal(0, 2, (1, n, 3))
    vt = np.array([[[3.0, 0.0, 0.0]]])
    c = np.full((1, n), 2.0)
    nb = sense(x, v, vt, 4, np.inf, c, c, np.full((1, n), np.inf), np.zeros((0, 3)))
    plan = formation_plan(scn, x[0])
    nb = FormationSchedule(plan).attach(nb, np.zeros(1, dtype=np.int64))
    apf = GradientAPF(k=1.0, **potential_settings(scn.controller))(nb)
    repulsion = apf[0] + (v[0] - vt[0, 0])
    assert np.abs(repulsion).max() > 1e-3
    r = plan.slots[0]
    got = make_law(scn)(nb)[0]
    for i in range(n):
        js = nb.index[0, i]
        shape = np.mean([(x[0, i] - x[0, j]) - (r[i] - r[j]) for j in js], axis=0)
        align = np.mean([v[0, i] - v[0, j] for j in js], axis=0)
        np.testing.assert_allclose(got[i], apf[0, i] - 1.3 * align - 0.7 * shape, rtol=1e-12, atol=1e-12)


def test_optimal_assignment_is_the_least_total_squared_distance():
    rng = np.random.default_rng(4)
    ref = rng.normal(0, 5, (6, 3))
    slots = rng.normal(0, 5, (6, 3))
    slots -= slots.mean(axis=0)
    got = assign_slots(ref, slots)
    centred = ref - ref.mean(axis=0)
    best = min(np.sum((centred - slots[list(p)]) ** 2) for p in itertools.permutations(range(6)))
    assert np.sum((centred - got) ** 2) == pytest.approx(best, rel=1e-12)
    assert sorted(map(tuple, got)) == sorted(map(tuple, slots))  # a permutation of the slots


def test_slot_shapes_are_centred_and_carry_over():
    scn = load_scenario("formation_change")
    plan = formation_plan(scn, np.random.default_rng(0).normal(size=(24, 3)))
    np.testing.assert_allclose(plan.slots[:2].mean(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(plan.slots[1], axis=1), 15.0)  # the ring
    np.testing.assert_array_equal(plan.slots[2], plan.slots[1])  # the waypoint keeps the ring
    lattice = Shape(lattice={"shape": [6, 4], "spacing": 6.0})
    from swarmfield.laws.shapes import slot_offsets

    d = np.linalg.norm(slot_offsets(lattice, 24)[:, None] - slot_offsets(lattice, 24)[None], axis=-1)
    assert np.min(d[d > 0]) == pytest.approx(6.0)


def test_a_scatter_forms_up_changes_shape_and_migrates(change_run):
    res = change_run
    resp = command_response(res)
    assert [r["kind"] for r in resp] == ["velocity+formation", "formation", "waypoint"]
    plan = res.formation
    for k in (0, 1):
        # "converged" waits for the velocity and for the shape: the next command takes over at the
        # first sample at which both hold, judged under the command in force
        s = int(np.argmax(res.target_index == k + 1))
        err = shape_error(res.positions[: s + 1], np.full(s + 1, k), plan)
        e = res.velocities[: s + 1] - res.targets[k]
        vel = np.einsum("snk,snk->sn", e, e).max(axis=1)
        ok = (err <= plan.tolerance[k]) & (vel <= res.convergence_tolerance)
        first = int(np.flatnonzero(ok[int(np.flatnonzero(res.target_index == k)[0]) :])[0]) + int(
            np.flatnonzero(res.target_index == k)[0]
        )
        assert ok[s] and first == s
        assert resp[k]["formation_time"] is not None and resp[k]["formation_error"] <= plan.tolerance[k]
    # the ring is held all the way to the waypoint, and the formation's centre ends on it
    assert resp[2]["formation_time"] == 0.0
    np.testing.assert_allclose(res.positions[-1].mean(axis=0), [250.0, 0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(
        np.linalg.norm(res.positions[-1] - res.positions[-1].mean(axis=0), axis=1), 15.0, atol=0.05
    )
    assert not security_violation(res).violated and min_distance(res).distance > 2.0
    assert formation_error(res)[-1] < 1e-6


def test_a_formation_change_takes_effect_at_its_time_and_not_before():
    base = ["duration=12", "commands.1.at=6.0", "commands.2.at=9.0"]
    changed = simulate(load_scenario("formation_change", base))
    kept = simulate(load_scenario("formation_change", base + ["commands.1.formation.ring.radius=20.0"]))
    s = int(np.argmax(changed.t >= 6.0 - 1e-12))
    assert changed.target_index[s] == 1 and changed.target_index[s - 1] == 0
    np.testing.assert_array_equal(changed.positions[: s + 1], kept.positions[: s + 1])
    np.testing.assert_array_equal(changed.desired_acceleration[:s], kept.desired_acceleration[:s])
    assert np.abs(changed.desired_acceleration[s] - kept.desired_acceleration[s]).max() > 1e-3
    assert [r["onset"] for r in command_response(changed)] == pytest.approx([0.0, 6.0, 9.0])


def test_a_spacing_drives_nearest_neighbours_to_it():
    res = simulate(load_scenario(chain()))
    gaps = np.diff(np.sort(res.positions[-1, :, 0]))
    np.testing.assert_allclose(gaps, 4.5, atol=0.01)
    err = formation_error(res)
    assert err[0] == pytest.approx(1.5) and err[-1] < 0.01
    assert command_response(res)[0]["formation_time"] is not None


def test_agents_can_vanish_from_a_formation_down_to_none():
    some = simulate(
        load_scenario("formation_change", ["duration=10", "faults=[{agents: [0, 5], kind: vanish, at: 3.0}]"])
    )
    assert np.isnan(some.positions[-1, [0, 5]]).all() and np.isfinite(some.positions[-1, 1:5]).all()
    assert np.isfinite(formation_error(some)).all()
    allgone = simulate(
        load_scenario(
            "formation_change", ["duration=5", f"faults=[{{agents: {list(range(24))}, kind: vanish, at: 2.0}}]"]
        )
    )
    assert np.isnan(allgone.positions[-1]).all()
    command_response(allgone)


def test_same_seed_same_run_with_sensing_noise_and_gusts():
    over = [
        "duration=4",
        "sensing={position_noise: 0.1, velocity_noise: 0.05, loss: 0.1}",
        "wind={gusts: {intensity: [1, 1, 0], time_constant: [2, 2, 2]}}",
        "swarm.formation.random.size=[50, 50, 0]",
    ]
    a = simulate(load_scenario("formation_change", over))
    b = simulate(load_scenario("formation_change", over))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.acceleration, b.acceleration)


def test_the_formation_law_behind_the_safety_filter():
    # slot i to agent i sends paths across each other: pairs collide without the filter, none with it
    crossing = ["duration=10", "controller.repulsive=null", "commands.0.formation.assign=index"]
    assert security_violation(simulate(load_scenario("formation_change", crossing))).violated
    res = simulate(load_scenario("formation_change", crossing + ["controller.safety=cbf"]))
    assert not security_violation(res).violated and min_distance(res).distance >= 2.0
    assert res.filtered.any()


def test_run_writes_the_timeline_figure_and_the_formation_metrics(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "formation_change", "--set", "duration=15", "--out", str(out)]) == 0
    assert (out / "commands.png").stat().st_size > 0
    resp = json.loads((out / "metrics.json").read_text())["command_response"]
    assert {"formation_time", "formation_error"} <= set(resp[0])


BAD = [
    (["controller.law=reynolds", "controller.params=null"], "commands[0].formation"),
    (["commands.0.formation=null"], "commands[0].formation"),
    (["commands.0.formation.ring={radius: 10}"], "commands[0].formation"),
    (["commands.0.formation.lattice.shape=[5, 4]"], "commands[0].formation.lattice.shape"),
    (["commands.0.formation={offsets: [[0, 0], [5, 0]]}"], "commands[0].formation.offsets"),
    (["commands.0.formation={offsets: [[0, .nan], [5, 0]]}"], "commands[0].formation.offsets"),
    (["commands.1.formation={spacing: 1.5}"], "commands[1].formation.spacing"),
    (["commands.1.formation={spacing: 5, assign: optimal}"], "commands[1].formation.assign"),
    (["commands.1.formation.assign=nearest"], "commands[1].formation.assign"),
    (["commands.1.formation.tolerance=0"], "commands[1].formation.tolerance"),
    (["commands.1.formation.ring.radius=-3"], "commands[1].formation.ring.radius"),
    (["commands.1.formation.ring.radius=5"], "commands[1].formation"),
    (["commands.1.formation.shape=wedge"], "commands[1].formation.shape"),
    (["commands.0.velocity=null"], "commands[0]"),
    (["controller.params.k_p=-1"], "controller.params.k_p"),
    (["controller.params.ratio=1"], "controller.params.ratio"),
    (["controller.params.gain=1"], "controller.params.gain"),
    (
        [
            "swarm.formation.random.count=5001",
            "swarm.formation.random.size=[2000, 2000, 0]",
            "commands.0.formation={lattice: {shape: [5001, 1], spacing: 3}, assign: optimal}",
        ],
        "commands[0].formation.assign",
    ),
]


@pytest.mark.parametrize("overrides, field", BAD)
def test_bad_formation_input_is_one_line(one_line_error, overrides, field):
    argv = ["run", "formation_change"]
    for o in overrides:
        argv += ["--set", o]
    one_line_error(argv, field)

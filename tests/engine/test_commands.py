"""The operator command timeline: triggers, waypoints, per-command response metrics, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.metrics.commands import command_response
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario, scenario_to_yaml
from swarmfield.scenario.targets import waypoint_velocity
from swarmfield.view.output import json_dumps

TIMELINE = "commands=[{velocity: [-5, -1, 0]}, {at: converged, velocity: [1, 1, 0]}, {at: 4.5, velocity: [0, -3, 0]}]"


def test_a_velocity_timeline_is_the_targets_it_stands_for():
    a = simulate(load_scenario("case2", ["targets=[]", TIMELINE]))
    b = simulate(
        load_scenario(
            "case2",
            [
                "targets=[{velocity: [-5, -1, 0]}, {velocity: [1, 1, 0], after: converged}, {velocity: [0, -3, 0], after: 4.5}]"
            ],
        )
    )
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.target_index, b.target_index)
    # the recorded scenario gives the timeline back, and it loads again
    again = load_scenario(yaml.safe_load(scenario_to_yaml(a.scenario)))
    assert len(again.commands) == 3 and len(again.targets) == 3


def test_each_command_takes_effect_at_its_trigger():
    res = simulate(load_scenario("case2", ["targets=[]", TIMELINE]))
    ti, t = res.target_index, res.t
    first1 = int(np.argmax(ti == 1))
    # converged: the next command is active from the first sample at which max_i |v_i - v1*|^2 <= eps
    e = res.velocities[: first1 + 1] - np.array([-5.0, -1.0, 0.0])
    err = np.einsum("snk,snk->sn", e, e).max(axis=1)
    assert err[first1] <= res.convergence_tolerance and np.all(err[:first1] > res.convergence_tolerance)
    # a time: the first sample t_n >= at
    assert t[int(np.argmax(ti == 2))] == pytest.approx(4.5)
    resp = command_response(res)
    assert [r["onset"] for r in resp] == pytest.approx([0.0, t[first1], 4.5])
    json.loads(json_dumps(summary(res).to_dict()))


def test_command_response_matches_the_record():
    res = simulate(load_scenario("case2", ["targets=[]", TIMELINE]))
    resp = command_response(res)
    r1 = resp[1]
    on = np.flatnonzero(res.target_index == 1)
    w = slice(on[0], on[-1] + 1)
    e = res.velocities[w] - np.array([1.0, 1.0, 0.0])
    ok = np.einsum("snk,snk->sn", e, e).max(axis=1) <= res.convergence_tolerance
    bad = np.flatnonzero(~ok)
    assert r1["realignment_time"] == pytest.approx(res.t[w][bad[-1] + 1] - res.t[on[0]])
    change = np.array([6.0, 2.0, 0.0])
    past = (e @ (change / np.linalg.norm(change))) / np.linalg.norm(change)
    assert r1["overshoot"] == pytest.approx(max(0.0, past.max()))
    assert resp[0]["overshoot"] is None  # nothing before the first
    a = np.linalg.norm(res.acceleration[w], axis=-1)
    assert r1["effort"] == pytest.approx(np.mean(np.trapezoid(a, res.t[w], axis=0)))


def test_a_waypoint_brings_the_swarm_there_and_slows_it_down():
    over = [
        "targets=[]",
        "commands=[{waypoint: {position: [60, 40, 0], speed: 6, slow_radius: 8}}]",
        "duration=30",
        "dt=0.01",
    ]
    res = simulate(load_scenario("case1", over))
    centre = res.positions[-1].mean(axis=0)
    assert np.linalg.norm(centre - [60, 40, 0]) < 3.0
    assert np.linalg.norm(res.velocities[-1], axis=1).max() < 0.5
    r = command_response(res)[0]
    assert r["kind"] == "waypoint" and r["overshoot"] is None
    # the field: full speed far away, linear inside the slow radius
    v = waypoint_velocity(np.array([[0.0, 0, 0], [57.0, 40, 0]]), [60, 40, 0], 6.0, 8.0)
    np.testing.assert_allclose(v[0], 6.0 * np.array([60, 40, 0]) / np.hypot(60, 40))
    np.testing.assert_allclose(v[1], [6.0 * 3 / 8, 0, 0])


def test_a_velocity_after_a_waypoint_and_back():
    over = [
        "targets=[]",
        "duration=12",
        "dt=0.01",
        "commands=[{velocity: [5, 0, 0]}, {at: 3, waypoint: {position: [0, 0, 0], speed: 5}}, {at: converged, velocity: [0, 5, 0]}]",
    ]
    res = simulate(load_scenario("case1", over))
    resp = command_response(res)
    assert [r["kind"] for r in resp] == ["velocity", "waypoint", "velocity"]
    assert resp[1]["onset"] == pytest.approx(3.0)


@pytest.mark.parametrize(
    "override, field",
    [
        (TIMELINE, "commands"),  # case2 already has targets
        ("commands=[{at: 1, velocity: [1, 0, 0]}]", "commands[0].at"),
        ("commands=[{velocity: [1, 0, 0]}, {at: 0, velocity: [0, 1, 0]}]", "commands[1].at"),
        (
            "commands=[{velocity: [1, 0, 0]}, {at: 2, velocity: [0, 1, 0]}, {at: 1, velocity: [1, 1, 0]}]",
            "commands[2].at",
        ),
        ("commands=[{velocity: [1, 0, 0], waypoint: {position: [0, 0], speed: 1}}]", "commands[0]"),
        ("commands=[{at: converged}]", "commands[0]"),
        ("commands=[{velocity: [1, 0, 0]}, {at: soon, velocity: [0, 1, 0]}]", "commands[1].at"),
        ("commands=[{waypoint: {position: [0, 0], speed: 0}}]", "commands[0].waypoint.speed"),
        ("commands=[{waypoint: {position: [0, 0], speed: 1, slow_radius: -1}}]", "commands[0].waypoint.slow_radius"),
        ("commands=[{waypoint: {speed: 1}}]", "commands[0].waypoint.position"),
        ("commands=[{velocity: [1, 0, 0], when: 3}]", "commands[0].when"),
    ],
)
def test_bad_command_input_is_one_line_and_exit_2(tmp_path, capsys, override, field):
    argv = ["run", "case2", "--set", override, "--out", str(tmp_path / "out")]
    if field != "commands":
        argv[2:2] = ["--set", "targets=[]"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "name, over",
    [
        ("formation_change", []),
        ("formation_change", ["commands.1.formation={spacing: 5.0}"]),
        ("case2", ["targets=[]", TIMELINE]),
    ],
)
@pytest.mark.heavy
def test_command_response_on_the_fly_equals_the_whole_records(name, over):
    full = command_response(simulate(load_scenario(name, over)))
    part = summary(simulate(load_scenario(name, over + ["recording.every=7"]))).command_response
    assert len(part) == len(full)
    for a, b in zip(full, part):
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], float):
                assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-12), key
            else:
                assert b[key] == a[key], key


@pytest.mark.heavy
def test_command_response_on_the_fly_finds_the_violating_pairs():
    over = [
        "duration=9",
        "targets=[]",
        "commands=[{groups: [[5, 0, 0], [-5, 0, 0]]}, {at: 8, groups: [[0, 5, 0], [0, -5, 0]]}]",
    ]
    full = command_response(simulate(load_scenario("head_on", over)))
    part = summary(simulate(load_scenario("head_on", over + ["recording.agents=[0, 1]"]))).command_response
    offline, online = set(map(tuple, full[0]["violating_pairs"])), set(map(tuple, part[0]["violating_pairs"]))
    assert online and online <= offline  # nearest-neighbour pairs: a subset
    assert part[0]["effort"] == pytest.approx(full[0]["effort"], rel=1e-9)

"""What a user means by mistake: an error (one line, exit 2) or a one-line warning, never silence."""

from __future__ import annotations

import warnings

import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.engine.start import StartWarning
from swarmfield.scenario.load import load_scenario

ERRORS = [
    (
        "case1",
        ["swarm.formation={random: {count: 5, size: [0, 0, 0]}}"],
        "swarm.formation.random.size: a box of no extent",
    ),
    ("case1", ["faults=[{agents: [0, 1, 2, 3, 4], kind: vanish, at: 0}]"], "faults: every agent vanishes at t = 0"),
    ("case2", ["duration=4", "targets.1.after=4"], "targets[1].after: is at or after the end"),
    ("case1", ["sensing={latency: 5000}"], "sensing.latency:"),
    (
        "case1",
        ["faults=[{agents: [1], kind: vanish, at: 1}, {agents: [1], kind: freeze, at: 2}]"],
        "faults[1].agents: agent 1 already has a fault",
    ),
    (
        "case1",
        ["swarm.formation=null", "swarm.positions=[[0, 0], [3, 0, 0]]", "swarm.velocities=[[0, 0], [0, 0]]"],
        "swarm.positions: mixes 2-D and 3-D",
    ),
]


@pytest.mark.parametrize("name, over, expected", ERRORS, ids=[e.split(":")[0] for _, _, e in ERRORS])
def test_nonsense_is_an_error(capsys, name, over, expected):
    sets = [a for o in over for a in ("--set", o)]
    assert main(["validate", name, *sets]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and expected in err, err


def test_a_time_before_the_end_is_fine():
    assert load_scenario("case2", ["duration=4", "targets.1.after=3.9"]).targets[1].after == 3.9


def test_a_start_inside_the_security_distance_is_a_warning_of_one_line(capsys):
    assert main(["validate", "case1", "--set", "swarm.formation.ring.radius=0.5"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("swarmfield: warning:") and len(err.strip().splitlines()) == 1
    assert "security distance" in err and "t = 0" in err


def test_a_start_inside_an_obstacle_warns_and_the_run_still_reports_it():
    scn = load_scenario("obstacles", ["swarm.positions=[[-1, 0.8, 0], [20, 0, 0]]", "duration=0.01"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(scn)
    assert any(issubclass(w.category, StartWarning) and "obstacle" in str(w.message) for w in caught)
    from swarmfield.metrics.summary import summary

    assert summary(res).obstacle_violation


def test_a_clean_start_says_nothing(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error", StartWarning)
        simulate(load_scenario("case1", ["duration=0.01"]))

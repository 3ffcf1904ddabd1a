"""The reliability issue's reproducers that are not tested elsewhere, each as it was reported."""

from __future__ import annotations

import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario

RANDOM_50 = "swarm.formation={random: {count: 50, size: [30, 30, 0], min_separation: 1.5, velocity: [0, 0, 0]}}"


def test_vanished_agents_do_not_freeze_the_on_the_fly_minimum():
    """50 agents, agents 14 and 17 vanish at 0.5 s, every 7th step of 5 agents recorded: the minimum
    stopped updating at the vanishing (1.1955 at 0.499 against the record's 0.9461 at 0.747)."""
    over = [RANDOM_50, "faults=[{agents: [14, 17], kind: vanish, at: 0.5}]", "duration=2"]
    full = summary(simulate(load_scenario("case1", over)))
    part = summary(simulate(load_scenario("case1", [*over, "recording.every=7", "recording.agents=[0, 1, 2, 3, 4]"])))
    assert part.min_distance == pytest.approx(full.min_distance, rel=1e-12)
    assert part.min_distance_time == pytest.approx(full.min_distance_time, abs=1e-12)
    assert part.violating_pairs == full.violating_pairs
    if part.violating_pairs:  # no pair may be reported closer than the minimum allows
        assert part.security_violation and part.min_distance < 1.0


def test_a_vehicle_can_be_named_bare():
    scn = load_scenario("case1", ["swarm.vehicle=multirotor"])
    assert scn.swarm.vehicle.type == "multirotor"


def test_a_swarm_that_vanished_whole_has_not_converged():
    """Every agent vanishing reported convergence_time = the vanishing time (0.0 at t = 0)."""
    s = summary(
        simulate(load_scenario("case1", ["faults=[{agents: [0, 1, 2, 3, 4], kind: vanish, at: 1}]", "duration=3"]))
    )
    assert s.convergence_time is None
    part = summary(
        simulate(
            load_scenario(
                "case1",
                ["faults=[{agents: [0, 1, 2, 3, 4], kind: vanish, at: 1}]", "duration=3", "recording.every=7"],
            )
        )
    )
    assert part.convergence_time is None

"""``liveness``: the fraction of agents at v* (within the convergence tolerance) at the end of the run."""

from __future__ import annotations

import numpy as np

from swarmfield.engine.run import simulate
from swarmfield.metrics.base import evaluate_record
from swarmfield.scenario.load import load_scenario


def test_liveness_counts_the_agents_at_their_target_at_the_end():
    done = simulate(load_scenario("case1"))  # converged at 2.202 s
    assert evaluate_record(done).liveness == 1.0
    early = simulate(load_scenario("case1", ["duration=0.5"]))  # nobody realigned yet
    v, vt = early.velocities[-1], early.target_velocity[-1]
    expected = float(np.mean(np.einsum("nk,nk->n", v - vt, v - vt) <= 0.05))
    assert evaluate_record(early).liveness == expected < 1.0


def test_liveness_on_the_fly_equals_the_record():
    scn = load_scenario("case1", ["duration=1.2"])
    whole = evaluate_record(simulate(scn)).liveness
    online = simulate(load_scenario("case1", ["duration=1.2", "recording.every=7"])).online.liveness
    assert online == whole


def test_liveness_leaves_out_vanished_agents():
    scn = load_scenario("case1", ["faults=[{agents: [0, 1], kind: vanish, at: 0.5}]"])
    assert evaluate_record(simulate(scn)).liveness == 1.0  # the three left all realign

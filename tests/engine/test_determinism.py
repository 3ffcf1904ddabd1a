"""Same scenario, same bits; agent order is only a labelling; batches equal single runs."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import random_state
from swarmfield.engine.recording import RECORDED_FIELDS
from swarmfield.engine.run import simulate, simulate_batch
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario


def _explicit(x, v, extra=()):
    return load_scenario(
        "case1",
        [
            "swarm.formation=null",
            f"swarm.positions={x.tolist()}",
            f"swarm.velocities={v.tolist()}",
            "duration=1.5",
            *extra,
        ],
    )


@pytest.mark.parametrize("engine", ["reference", "fused"])
def test_same_scenario_twice_is_bit_identical(engine):
    scn = load_scenario("case2", [f"controller.engine={engine}", "duration=3.0"])
    a, b = simulate(scn), simulate(scn)
    for name in RECORDED_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("engine", ["reference", "fused"])
def test_permuting_agents_permutes_the_result(engine):
    """A random, tie-free start: relabelling the agents relabels everything, bit for bit."""
    rng = np.random.default_rng(7)
    x, v = random_state(rng, 1, 7, spread=6.0)
    x, v = x[0], v[0]
    perm = rng.permutation(7)
    masses = rng.uniform(0.5, 2.0, 7)
    c = rng.uniform(0.8, 1.2, 7)

    def params(order):
        return [
            f"swarm.mass={masses[order].tolist()}",
            f"swarm.security_distance={c[order].tolist()}",
            f"controller.engine={engine}",
        ]

    ident = np.arange(7)
    a = simulate(_explicit(x, v, params(ident)))
    b = simulate(_explicit(x[perm], v[perm], params(perm)))
    for name in ("positions", "velocities", "acceleration", "V", "V_r", "saturated"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name)[:, perm], err_msg=name)
    # neighbour indices are labels too: b's agent k is a's agent perm[k]
    np.testing.assert_array_equal(perm[b.neighbour], a.neighbour[:, perm])
    sa, sb = summary(a), summary(b)
    assert sa.min_distance == sb.min_distance
    assert sa.convergence_time == sb.convergence_time
    assert sorted(perm[sb.min_distance_pair]) == sa.min_distance_pair
    np.testing.assert_array_equal(np.array(sb.control_effort), np.array(sa.control_effort)[perm])


@pytest.mark.parametrize("engine", ["reference", "fused"])
def test_batch_equals_single_runs(engine):
    rng = np.random.default_rng(3)
    x, v = random_state(rng, 3, 4, spread=5.0)
    scn = _explicit(x[0], v[0], [f"controller.engine={engine}"])
    batch = simulate_batch(scn, x, v)
    for b in range(3):
        single = simulate(_explicit(x[b], v[b], [f"controller.engine={engine}"]))
        np.testing.assert_array_equal(batch[b].positions, single.positions)
        np.testing.assert_array_equal(batch[b].V, single.V)


def test_result_carries_its_provenance():
    scn = load_scenario("case1", ["duration=0.1"])
    res = simulate(scn)
    # the scenario as it ran: engine auto resolved (Case I: the fused path, brute-force neighbours)
    ran = res.scenario.model_copy(update={"controller": res.scenario.controller.model_copy(update={"engine": "auto"})})
    assert ran == scn and res.scenario.controller.engine == "fused"
    assert res.seed == scn.seed
    assert {"swarmfield", "numpy", "python"} <= set(res.versions)


def test_relabelling_under_noise_and_loss_only_relabels():
    """Keyed noise: an agent's draws follow its id, not its index (the issue's 0.007 of effort)."""
    rng = np.random.default_rng(3)
    x, v = random_state(rng, 1, 7, spread=6.0)
    x, v = x[0], v[0]
    perm = rng.permutation(7)
    noisy = ["sensing={position_noise: 0.1, velocity_noise: 0.2, loss: 0.3, latency: 2}"]
    a = simulate(_explicit(x, v, [*noisy, f"swarm.ids={list(range(7))}"]))
    b = simulate(_explicit(x[perm], v[perm], [*noisy, f"swarm.ids={perm.tolist()}"]))
    for name in ("positions", "velocities", "acceleration", "info_age"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name)[:, perm], err_msg=name)
    np.testing.assert_array_equal(np.array(summary(b).control_effort), np.array(summary(a).control_effort)[perm])
    # without the ids the permuted swarm draws other noise: the run differs (the noise is live)
    c = simulate(_explicit(x[perm], v[perm], noisy))
    assert not np.array_equal(c.positions, a.positions[:, perm])


def test_a_batch_under_noise_equals_its_single_runs():
    rng = np.random.default_rng(4)
    x, v = random_state(rng, 2, 6, spread=6.0)
    scn = _explicit(x[0], v[0], ["sensing={position_noise: 0.1, loss: 0.2}"])
    batch = simulate_batch(scn, x, v)
    for b in range(2):
        alone = simulate_batch(scn, x[b : b + 1], v[b : b + 1])[0]
        np.testing.assert_array_equal(batch[b].positions, alone.positions)

"""Faults on a schedule: each takes effect at its time, vanishing agents down to none, the metrics, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.faults import fault_response
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario
from swarmfield.view.output import json_dumps

BASE = ["duration=2.0", "dt=0.002"]


def _run(faults: str, extra=()):
    return simulate(load_scenario("case1", BASE + [f"faults={faults}", *extra]))


def test_freeze_and_stuck_take_effect_at_their_time():
    res = _run("[{agents: [2], kind: freeze, at: 0.5}, {agents: [3], kind: stuck, at: 0.8, acceleration: [0, 3, 0]}]")
    t = res.t
    on2, on3 = t >= 0.5 - 1e-12, t >= 0.8 - 1e-12
    assert np.all(res.acceleration[on2, 2] == 0) and np.any(res.acceleration[~on2, 2] != 0)
    v2 = res.velocities[on2, 2]
    np.testing.assert_allclose(v2 - v2[0], 0.0, atol=1e-12)  # keeps its velocity
    np.testing.assert_array_equal(res.acceleration[on3, 3], np.tile([0.0, 3.0, 0.0], (on3.sum(), 1)))
    # before any fault the run is the faultless one (the same sensing loop, forced here by a late fault)
    late = _run("[{agents: [2], kind: freeze, at: 1.9}]")
    first = int(np.argmax(on2))
    np.testing.assert_array_equal(res.positions[:first], late.positions[:first])


def test_a_sensor_bias_changes_only_what_the_agent_believes():
    clean = _run("[{agents: [4], kind: freeze, at: 2.0}]")  # the sensing loop, no fault before the end
    biased = _run("[{agents: [4], kind: bias, at: 0.4, velocity_bias: [2, 0, 0]}]")
    k = int(np.argmax(biased.t >= 0.4 - 1e-12))
    np.testing.assert_array_equal(clean.positions[:k], biased.positions[:k])
    assert not np.allclose(clean.acceleration[k, 4], biased.acceleration[k, 4])
    # its law drives its *believed* velocity v + b to v*: the true one settles at v* - b
    np.testing.assert_allclose(biased.velocities[-1, 4], np.array([-5.0, -1.0, 0.0]) - [2.0, 0.0, 0.0], atol=0.05)


def test_vanished_agents_are_gone_from_record_sensing_and_metrics():
    res = _run("[{agents: [1], kind: vanish, at: 0.3}]")
    on = res.t >= 0.3 - 1e-12
    assert np.isnan(res.positions[on, 1]).all() and np.isfinite(res.positions[~on, 1]).all()
    assert not np.any(res.neighbour[on] == 1)  # nobody senses it
    s = summary(res)
    assert s.min_distance is not None and np.isfinite(s.min_distance)
    json.loads(json_dumps(s.to_dict()))  # strict JSON: no NaN leaks into the metrics


@pytest.mark.parametrize(
    "extra", [[], ["recording={every: 10}"], ["controller.safety=cbf"], ["sensing={latency: 3, loss: 0.2}"]]
)
def test_the_whole_swarm_can_vanish(extra):
    res = _run("[{agents: [0, 1], kind: vanish, at: 0.2}, {agents: [2, 3, 4], kind: vanish, at: 0.6}]", extra)
    s = summary(res)
    assert res.complete is (not extra or extra[0] != "recording={every: 10}")
    assert s.convergence_time is None  # a swarm that vanished whole has not converged (issue 12)
    assert s.min_distance is not None and np.isfinite(s.min_distance)  # measured while they flew
    json.loads(json_dumps(s.to_dict()))


def test_vanishing_in_a_large_swarm_uses_the_tree_and_holds():
    over = [
        "duration=0.2",
        "swarm.formation.random.count=600",
        "swarm.formation.random.size=[120, 120, 0]",
        "faults=[{agents: [0, 5, 17, 599], kind: vanish, at: 0.1}]",
        "controller.law=olfati_saber",
    ]
    res = simulate(load_scenario("dense_random", over))
    on = res.t >= 0.1 - 1e-12
    assert np.isnan(res.positions[on][:, [0, 5, 17, 599]]).all()
    assert not np.isin(res.neighbour[on], [0, 5, 17, 599]).any()


def test_fault_response_counts_pairs_with_the_faulty_agent_and_the_others_reconvergence():
    # agent 0 stuck pushing toward agent 1 from t = 0.1 s: they meet; the others re-align anyway
    res = _run("[{agents: [0], kind: stuck, at: 0.1, acceleration: [0, -20, 0]}]", ["duration=4.0"])
    (fr,) = fault_response(res)
    assert fr["kind"] == "stuck" and fr["onset"] == pytest.approx(0.1)
    # recompute both from the record
    x = res.positions
    after = res.t >= 0.1 - 1e-12
    mine = sorted({(0, b) for b in range(1, 5) if (np.linalg.norm(x[after, 0] - x[after, b], axis=1) < 1.0).any()})
    assert [tuple(p) for p in fr["violating_pairs"]] == mine
    e = res.velocities[:, 1:] - np.array([-5.0, -1.0, 0.0])
    ok = (np.einsum("snk,snk->sn", e, e).max(axis=1) <= res.convergence_tolerance)[after]
    bad = np.flatnonzero(~ok)
    expect = None if not ok[-1] else (0.0 if not len(bad) else res.t[after][bad[-1] + 1] - 0.1)
    assert fr["reconvergence_time"] == pytest.approx(expect)


@pytest.mark.parametrize(
    "override, field",
    [
        ("faults=[{agents: [9], kind: vanish}]", "faults[0].agents"),
        ("faults=[{agents: [1, 1], kind: vanish}]", "faults[0].agents"),
        ("faults=[{agents: [], kind: vanish}]", "faults[0].agents"),
        ("faults=[{agents: [1], kind: explode}]", "faults[0].kind"),
        ("faults=[{agents: [1], kind: stuck}]", "faults[0].acceleration"),
        ("faults=[{agents: [1], kind: freeze, acceleration: [1, 0, 0]}]", "faults[0].acceleration"),
        ("faults=[{agents: [1], kind: bias}]", "faults[0]"),
        ("faults=[{agents: [1], kind: vanish, at: 99}]", "faults[0].at"),
        ("faults=[{agents: [1], kind: vanish, at: -1}]", "faults[0].at"),
        ("faults=[{agents: [1], kind: bias, position_bias: [1, .nan]}]", "faults[0].position_bias"),
        ("faults=[{agent: 1, kind: vanish}]", "faults[0].agent"),
    ],
)
def test_bad_fault_input_is_one_line_and_exit_2(one_line_error, override, field):
    one_line_error(["run", "case1", "--set", override], field)


@pytest.mark.heavy
def test_fault_response_on_the_fly_equals_the_whole_records():
    # a vanish the others re-converge after (1.702 s) and a later freeze with a violating pair
    over = ["faults=[{agents: [0], kind: vanish, at: 0.5}, {agents: [1], kind: freeze, at: 2.5}]", "duration=3.5"]
    full = summary(simulate(load_scenario("case1", over))).fault_response
    part = summary(simulate(load_scenario("case1", over + ["recording.every=9"]))).fault_response
    assert len(part) == len(full) == 2
    assert full[0]["reconvergence_time"] is not None and full[1]["violating_pairs"]
    for a, b in zip(full, part):
        assert set(map(tuple, b["violating_pairs"])) <= set(map(tuple, a["violating_pairs"]))
        assert bool(b["violating_pairs"]) == bool(a["violating_pairs"])
        ta, tb = a["reconvergence_time"], b["reconvergence_time"]
        assert (ta is None and tb is None) or tb == pytest.approx(ta, rel=1e-9, abs=1e-12)
        assert {k: a[k] for k in ("kind", "agents", "onset")} == {k: b[k] for k in ("kind", "agents", "onset")}

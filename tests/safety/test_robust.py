"""The robust backup filter: its margin is a true bound, disagreement, fallback, failsafe, jams."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from helpers import crossing
from swarmfield.engine.run import simulate
from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import summary
from swarmfield.safety.backup import backup_filter
from swarmfield.safety.braking import braking_gap, braking_trajectory
from swarmfield.safety.jams import JamMonitor, creep_velocity
from swarmfield.safety.robust import RobustBounds, reach_radius
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense

A_MAX, T, C = 10.0, 0.05, 1.0
TOL = 2e-3  # the backup filter's tolerance: it keeps c + TOL


def _held_then_braking(x, v, u, taus):
    x1, v1 = x + v * T + 0.5 * u * T * T, v + u * T
    after = braking_trajectory(x1, v1, A_MAX, T, np.maximum(taus - T, 0.0))
    inside = (taus <= T)[:, None]
    return np.where(inside, x + np.outer(taus, v) + 0.5 * np.outer(taus**2, u), after)


def _sensed_pair(x, v, copies, age, predicted):
    """Each agent's neighbourhood of the other from its own sensed copy (x_hat, v_hat) of it."""
    nb = sense(x[None], v[None], np.zeros((1, 1, 3)), 1, np.inf, np.full((1, 2), C), np.ones((1, 2)),
               np.full((1, 2), A_MAX), np.zeros((0, 3)))  # fmt: skip
    p = np.stack([x[0] - copies[0][0], x[1] - copies[1][0]])[None, :, None, :]
    vj = np.stack([copies[0][1], copies[1][1]])[None, :, None, :]
    return replace(nb, p=p, v_j=vj, w=v[None, :, None, :] - vj, age=np.full((1, 2), age), predicted=predicted)


@pytest.mark.parametrize("predicted", [False, True])
def test_the_margin_is_a_true_bound_and_disagreement_is_safe(predicted):
    # Randomised: a pair inside the safe set; each agent senses the other with its own error
    # (within the bounds) from information `age` old, during which the other accelerated within
    # its bound. Each agent's accepted command must meet its own part of the TRUE pair condition
    # (q.delta >= -(|q|^2 - c^2)/4 on the true braking trajectories), and so the pair, each
    # agent with its own copy, stays c apart over the step and on the new braking trajectories.
    rng = np.random.default_rng(2026)
    bounds = RobustBounds(position=0.05, velocity=0.1)
    taus = np.linspace(0.0, 3.0, 6001)
    c_eff = C + TOL
    checked = moved = 0
    while checked < 150:
        age = rng.choice([0.0, 0.05, 0.1, 0.2])
        x = np.zeros((2, 3))
        x[1, :2] = rng.uniform(-6, 6, 2)
        v = rng.normal(scale=3.0, size=(2, 3))
        v[:, 2] = 0.0
        if braking_gap(x[0] - x[1], v[0], A_MAX, v[1], A_MAX, T) < c_eff + 0.02:
            continue
        copies = []
        for j in (1, 0):
            a = rng.normal(size=3)
            a *= A_MAX * rng.random() / np.linalg.norm(a)  # what j did over the age
            v_then = v[j] - a * age
            x_then = x[j] - v_then * age - 0.5 * a * age * age
            e_p = rng.uniform(-1, 1, 3) * bounds.position
            e_v = rng.uniform(-1, 1, 3) * bounds.velocity
            v_hat = v_then + e_v
            x_hat = x_then + e_p + (v_hat * age if predicted else 0.0)
            copies.append((x_hat, v_hat))
        nb = _sensed_pair(x, v, copies, age, predicted)
        reach = reach_radius(nb, bounds, T)
        desired = rng.normal(size=(1, 2, 3)) * 8.0
        desired[..., 2] = 0.0
        u, status = backup_filter(desired, nb, T, reach=reach)
        checked += 1
        moved += int((status == 0).sum())
        B = [braking_trajectory(x[k], v[k], A_MAX, T, taus) for k in range(2)]
        X = [_held_then_braking(x[k], v[k], u[0, k], taus) for k in range(2)]
        q = B[0] - B[1]
        slack = (np.einsum("td,td->t", q, q) - c_eff**2) / 4
        for k, sign in ((0, 1.0), (1, -1.0)):
            part = sign * np.einsum("td,td->t", q, X[k] - B[k]) + slack
            assert part.min() >= -1e-9, (checked, k, part.min())
        assert np.linalg.norm(X[0] - X[1], axis=1).min() >= c_eff - 1e-9
    assert moved > 50  # the test is not passed by braking everywhere


def test_zero_bounds_are_the_plain_filter():
    rng = np.random.default_rng(5)
    x = rng.uniform(-5, 5, (1, 12, 3))
    v = rng.normal(scale=2.0, size=(1, 12, 3))
    nb = sense(x, v, np.zeros((1, 1, 3)), 4, np.inf, np.ones((1, 12)), np.ones((1, 12)),
               np.full((1, 12), A_MAX), np.zeros((0, 3)))  # fmt: skip
    reach = reach_radius(nb, RobustBounds(0.0, 0.0), T)
    assert np.all(reach == 0.0)
    desired = rng.normal(size=(1, 12, 3)) * 5
    a = backup_filter(desired, nb, T)
    b = backup_filter(desired, nb, T, reach=reach)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_a_lost_pair_falls_back_to_braking():
    # two agents 0.9 m apart closing at 2 m/s: already inside c, the filter says infeasible and brakes
    x = np.array([[[0.0, 0, 0], [0.9, 0, 0]]])
    v = np.array([[[1.0, 0, 0], [-1.0, 0, 0]]])
    nb = sense(x, v, np.zeros((1, 1, 3)), 1, np.inf, np.ones((1, 2)), np.ones((1, 2)), np.full((1, 2), A_MAX),
               np.zeros((0, 3)))  # fmt: skip
    desired = np.array([[[5.0, 0, 0], [-5.0, 0, 0]]])
    for reach in (None, np.full((1, 2, 1), 0.1)):
        u, status = backup_filter(desired, nb, T, fallback="stop", reach=reach)
        np.testing.assert_array_equal(status, [[2, 2]])
        np.testing.assert_allclose(u[0], [[-A_MAX, 0, 0], [A_MAX, 0, 0]])


HEAD_ON = ["controller.safety=cbf", "controller.sample_period=0.05", "sensing.noise=uniform"]


def test_stale_information_makes_the_robust_filter_brake():
    # 50 % loss with a declared age bound of one sample: whoever holds an older frame brakes
    scn = load_scenario(
        "head_on", [*HEAD_ON, "sensing.loss=0.5", "sensing.bounds={latency: 0.05}", "duration=2.0", "recording.every=1"]
    )
    res = simulate(scn)
    fs = res.failsafe[:-1]
    assert fs.sum() > 100
    age_ok = res.info_age[:-1] <= 0.05 + 1e-9
    np.testing.assert_array_equal(fs, ~age_ok)  # exactly the stale ones
    # braking: against the velocity, at the bound (or what stops it in the last period)
    k, i = np.argwhere(fs)[0]
    v = res.velocities[k, i]
    expected = -v * min(A_MAX, np.linalg.norm(v) / 0.05) / np.linalg.norm(v)
    np.testing.assert_allclose(res.acceleration[k, i], expected, atol=1e-9)


@pytest.mark.heavy
def test_head_on_with_declared_bounded_errors_keeps_every_pair_apart():
    # the first acceptance run, thesis law: today's filter gave 1,000 violating pairs
    scn = load_scenario(
        "head_on",
        [
            *HEAD_ON,
            "sensing.position_noise=0.05",
            "sensing.velocity_noise=0.1",
            "sensing.latency=1",
            "sensing.loss=0.1",
            "sensing.bounds={position: 0.05, velocity: 0.1}",
        ],
    )
    s = summary(simulate(scn))
    assert s.security_violation is False
    assert s.min_distance >= 1.0


def test_a_gaussian_bound_is_a_confidence_level_and_says_so():
    from swarmfield.safety.filter import CBFFilter
    from swarmfield.safety.robust import BoundConfidenceWarning, exceedance

    scn = load_scenario("head_on", ["controller.safety=cbf", "sensing.position_noise=0.1"])
    with pytest.warns(BoundConfidenceWarning, match="probability 0.0027"):
        CBFFilter.from_scenario(scn)
    assert exceedance(0.3, 0.1) == pytest.approx(0.0026998, rel=1e-4)
    assert exceedance(0.1, 0.0) == 0.0


def test_declared_bounds_default_to_the_noise():
    scn = load_scenario("head_on", [*HEAD_ON, "sensing.position_noise=0.1", "sensing.velocity_noise=0.2"])
    assert scn.sensing.declared_bounds() == (0.1, 0.2, None)
    assert scn.robust_filter
    gauss = load_scenario("head_on", ["controller.safety=cbf", "sensing.position_noise=0.1", "sensing.timeout=0.5"])
    assert gauss.sensing.declared_bounds() == pytest.approx((0.3, 0.0, 0.5))  # 3 sigma: a confidence level
    perfect = load_scenario("head_on", ["controller.safety=cbf", "sensing.timeout=0.5"])
    assert not perfect.robust_filter  # no error to cover: the plain form


@pytest.mark.parametrize(
    "overrides, field",
    [
        (["controller.cbf.form=exponential", "controller.cbf.robust=true"], "controller.cbf.robust"),
        (["sensing.position_noise=0.1", "sensing.failsafe=hold", "sensing.timeout=0.5"], "sensing.failsafe"),
    ],
)
def test_robust_preconditions_are_one_line_errors(overrides, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario("head_on", ["controller.safety=cbf", "controller.sample_period=0.05", *overrides])
    assert err.value.field == field


def test_the_jam_monitor_detects_a_held_agent_and_applies_the_rule_for_its_hold():
    m = JamMonitor(rule="right_hand", after=0.2, command=0.25, hold=0.5, gain=5.0, speed=1.0, eps=0.05, period=0.05)
    shape = (1, 2)
    v = np.zeros((1, 2, 3))
    vt = np.array([[[5.0, 0, 0]]])
    held = np.array([[True, False]])
    for n in range(3):  # each held sample counts one period
        m.observe(n * 0.05, held, np.zeros((1, 2, 3)), v, vt, np.full(shape, A_MAX))
    assert m.jammed.tolist() == [[False, False]]  # 0.15 s held
    m.observe(0.15, held, np.zeros((1, 2, 3)), v, vt, np.full(shape, A_MAX))
    assert m.jammed.tolist() == [[True, False]]  # 0.2 s: jammed, the rule in force until 0.65 s
    # a command at the bound, or an agent at v*, is not held
    m2 = JamMonitor(rule="none", after=0.05, command=0.25, hold=0.5, gain=5.0, speed=1.0, eps=0.05, period=0.05)
    m2.observe(0.0, np.array([[True, True]]), np.array([[[10.0, 0, 0], [0, 0, 0]]]), np.array([[[0, 0, 0], [5.0, 0, 0]]]),
               vt, np.full(shape, A_MAX))  # fmt: skip
    assert m2.timer.tolist() == [[0.0, 0.0]]
    # the rule: agent 0 creeps clockwise round its nearest neighbour until 0.2 + 0.5 s
    nb = sense(np.array([[[0.0, 0, 0], [0, 1.0, 0]]]), v, vt, 1, np.inf, np.ones(shape), np.ones(shape),
               np.full(shape, A_MAX), np.zeros((0, 3)))  # fmt: skip
    nominal = np.array([[[10.0, 0, 0], [10.0, 0, 0]]])
    out, ruled = m.perturb(nominal, nb, 0.6)
    assert ruled.tolist() == [[True, False]]
    np.testing.assert_allclose(out[0, 1], nominal[0, 1])
    vc = creep_velocity(np.array([0.0, -1.0, 0]), 1.0)  # neighbour to the north: clockwise is west, 0.3 south
    np.testing.assert_allclose(vc, np.array([-1.0, -0.3, 0]) / np.hypot(1, 0.3))
    np.testing.assert_allclose(out[0, 0], 5.0 * vc)
    np.testing.assert_allclose(m.perturb(nominal, nb, 0.66)[0], nominal)  # the hold is over


def test_jams_are_detected_and_the_right_hand_rule_resolves_them():
    cross = crossing(6, 40.0, sample_period=0.05)
    stuck = summary(simulate(load_scenario(cross, ["controller.cbf.jam.rule=none"])))
    freed = summary(simulate(load_scenario(cross)))
    for s in (stuck, freed):
        assert s.security_violation is False
    assert stuck.jam_time > 100 and stuck.liveness < 0.5  # interlocked for good without a rule
    assert freed.liveness > stuck.liveness and freed.jam_time < stuck.jam_time

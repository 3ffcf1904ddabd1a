"""Imperfect sensing: noise, latency and loss statistics, information age, the failsafe, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.motion import failsafe_count
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense
from swarmfield.sensing.perception import Perception

B, N = 1, 30


def _sense(x, v):
    return sense(
        x, v, np.zeros((1, 1, 3)), 4, np.inf, np.ones((1, N)), np.zeros((1, N)), np.full((1, N), 10.0), np.zeros((0, 3))
    )


def _swarm(rng):
    x = rng.uniform(0, 50, size=(B, N, 3))
    v = rng.normal(size=(B, N, 3))
    return x, v


def test_noise_has_the_set_standard_deviation_and_no_bias():
    rng = np.random.default_rng(1)
    x, v = _swarm(rng)
    per = Perception(0.3, 0.2, 0, 0.0, None, "hold", 0.1)
    errs_x, errs_v = [], []
    truth = _sense(x, v)
    j = truth.index
    for _ in range(400):
        per.update(x, v, _sense, rng)
        errs_x.append(per.xj - x[0][j[0]][None])
        errs_v.append(per.vj - v[0][j[0]][None])
    ex, ev = np.array(errs_x), np.array(errs_v)
    np.testing.assert_allclose(ex.std(), 0.3, rtol=0.02)
    np.testing.assert_allclose(ev.std(), 0.2, rtol=0.02)
    assert abs(ex.mean()) < 0.01 and abs(ev.mean()) < 0.01


def test_uniform_noise_stays_within_its_bound_and_fills_it():
    """``noise: uniform``: every component within +-noise (a bounded error), spread over the whole interval
    (variance a^2 / 3), without bias."""
    rng = np.random.default_rng(2)
    x, v = _swarm(rng)
    per = Perception(0.05, 0.1, 0, 0.0, None, "hold", 0.1, noise="uniform")
    truth = _sense(x, v).index
    ex, ev = [], []
    for _ in range(400):
        per.update(x, v, _sense, rng)
        ex.append(per.xj - x[0][truth[0]][None])
        ev.append(per.vj - v[0][truth[0]][None])
    ex, ev = np.array(ex), np.array(ev)
    assert np.abs(ex).max() <= 0.05 and np.abs(ev).max() <= 0.1
    assert np.abs(ex).max() > 0.0499 and np.abs(ev).max() > 0.0998  # the bound is reached, not just respected
    np.testing.assert_allclose(ex.std(), 0.05 / np.sqrt(3), rtol=0.02)
    np.testing.assert_allclose(ev.std(), 0.1 / np.sqrt(3), rtol=0.02)
    assert abs(ex.mean()) < 0.001 and abs(ev.mean()) < 0.002


def test_uniform_noise_is_keyed_as_the_gaussian_is():
    """A batch sees the uniform noise its swarms see alone, and a seed fixes it."""
    over = ["sensing.noise=uniform", "sensing.position_noise=0.2", "sensing.velocity_noise=0.1", "duration=0.5"]
    scn = load_scenario("case1", over)
    assert summary(simulate(scn)) == summary(simulate(scn))
    assert summary(simulate(scn)) != summary(simulate(load_scenario("case1", [*over, "seed=9"])))
    gaussian = load_scenario("case1", [o for o in over if "noise=uniform" not in o])
    assert summary(simulate(scn)) != summary(simulate(gaussian))


def test_latency_shows_the_swarm_as_it_was_that_many_samples_ago():
    rng = np.random.default_rng(2)
    x, v = _swarm(rng)
    per = Perception(0.0, 0.0, 3, 0.0, None, "hold", 0.1)
    states = []
    for n in range(8):
        xn, vn = x + n * 0.1 * v, v + 0.01 * n
        states.append((xn, vn))
        per.update(xn, vn, _sense, rng)
        xs, vs = states[max(n - 3, 0)]
        then = _sense(xs, vs)
        np.testing.assert_array_equal(per.frame.index, then.index)
        np.testing.assert_allclose(per.xj, xs[0][then.index[0]][None], atol=1e-12)
        np.testing.assert_allclose(per.age, min(n, 3) * 0.1)  # before 3 samples exist the frame shows the start


def test_prediction_places_constant_velocity_neighbours_where_they_are():
    rng = np.random.default_rng(5)
    x, v = _swarm(rng)
    per = Perception(0.0, 0.0, 3, 0.3, None, "hold", 0.1, predict=True)
    plain = Perception(0.0, 0.0, 3, 0.0, None, "hold", 0.1)
    for n in range(40):  # every neighbour flies at constant velocity: dead reckoning is exact
        xn = x + n * 0.1 * v
        per.update(xn, v, _sense, np.random.default_rng(n))
        plain.update(xn, v, _sense, rng)
        seen = per.neighbourhood(xn, v, np.zeros((1, 1, 3)), np.zeros((1, N, 0, 3)))
        j = np.maximum(seen.index, 0)
        truth = np.where(seen.present[..., None], xn[0][j[0]][None], 0.0)
        np.testing.assert_allclose(
            xn[:, :, None, :] - seen.p, np.where(seen.present[..., None], truth, xn[:, :, None, :]), atol=1e-9
        )
    # without it, the frame is read as received: v * age behind
    seen = plain.neighbourhood(xn, v, np.zeros((1, 1, 3)), np.zeros((1, N, 0, 3)))
    lag = (xn[:, :, None, :] - seen.p) - xn[0][seen.index[0]][None]
    np.testing.assert_allclose(lag, -v[0][seen.index[0]][None] * 0.3, atol=1e-9)


def test_prediction_removes_the_formation_lag_under_latency():
    # two samples (0.1 s) of latency: read as received, the formation flies at k v*/(k + k_p tau) = 3/1.1 m/s
    # and never converges; dead-reckoned, the whole timeline runs
    lag = simulate(load_scenario("formation_change", ["duration=40", "sensing={latency: 2}"]))
    np.testing.assert_allclose(np.linalg.norm(lag.velocities[-1], axis=-1), 3.0 / 1.1, rtol=1e-3)
    assert lag.target_index[-1] == 0
    fixed = simulate(load_scenario("formation_change", ["duration=40", "sensing={latency: 2, predict: true}"]))
    assert fixed.target_index[-1] == 2


def test_loss_holds_the_last_frame_at_its_rate_and_ages_it():
    rng = np.random.default_rng(3)
    x, v = _swarm(rng)
    per = Perception(0.0, 0.0, 0, 0.25, 0.35, "hold", 0.1)
    per.update(x, v, _sense, rng)
    lost, held_same, ages_ok = 0, True, True
    prev_x = per.xj.copy()
    for n in range(1, 2001):
        xn = x + n * 0.01
        per.update(xn, v, _sense, rng)
        was_lost = per.held > 0
        lost += was_lost.sum()
        held_same &= np.array_equal(per.xj[was_lost], prev_x[was_lost])
        ages_ok &= np.allclose(per.age, per.held * 0.1)
        np.testing.assert_array_equal(per.in_failsafe, per.age > 0.35 + 1e-12)
        prev_x = per.xj.copy()
    np.testing.assert_allclose(lost / (2000 * N), 0.25, atol=0.015)
    assert held_same and ages_ok


def test_the_failsafe_takes_over_after_the_timeout_and_is_counted():
    over = ["duration=2.0", "sensing={loss: 0.8, timeout: 0.003, failsafe: hold}"]
    res = simulate(load_scenario("case1", over))
    fs = res.failsafe
    counts = failsafe_count(res)
    assert counts.sum() > 0 and summary(res).failsafe_count == counts.tolist()
    # 0.003 s at dt = 0.001 s: at least 3 lost frames in a row
    np.testing.assert_array_equal(fs, res.info_age > 0.003 + 1e-12)
    np.testing.assert_array_equal(res.acceleration[fs], 0.0)  # hold: no command
    brake = simulate(load_scenario("case1", ["duration=2.0", "sensing={loss: 0.8, timeout: 0.003, failsafe: brake}"]))
    a, v = brake.acceleration[brake.failsafe], brake.velocities[brake.failsafe]
    np.testing.assert_allclose(
        np.einsum("ik,ik->i", a, v), -np.linalg.norm(a, axis=1) * np.linalg.norm(v, axis=1), rtol=1e-9, atol=1e-12
    )


def test_perfect_settings_agree_with_the_sampled_reference_loop():
    a = simulate(load_scenario("case1", ["duration=2.0", "sensing={}"]))
    b = simulate(load_scenario("case1", ["duration=2.0", "controller.sample_period=0.001"]))
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
    np.testing.assert_array_equal(a.info_age, 0.0)


def test_every_source_of_randomness_is_fixed_by_the_seed():
    over = [
        "duration=1.0",
        "sensing={position_noise: 0.2, velocity_noise: 0.2, latency: 5, loss: 0.3, timeout: 0.01}",
        "swarm.vehicle={type: multirotor}",
        "controller.safety=cbf",
        "wind={velocity: [1, 0, 0], gusts: {intensity: [0.5, 0.5, 0.1], time_constant: [1, 1, 1]}}",
    ]
    a = simulate(load_scenario("case1", over))
    b = simulate(load_scenario("case1", over))
    for name in ("positions", "velocities", "acceleration", "info_age", "failsafe", "limited", "filtered"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = simulate(load_scenario("case1", over + ["seed=5"]))
    assert not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize(
    "override, field",
    [
        ("sensing={loss: 1.0}", "sensing.loss"),
        ("sensing={loss: -0.1}", "sensing.loss"),
        ("sensing={latency: -1}", "sensing.latency"),
        ("sensing={latency: 1.5}", "sensing.latency"),
        ("sensing={position_noise: -0.1}", "sensing.position_noise"),
        ("sensing={velocity_noise: .nan}", "sensing.velocity_noise"),
        ("sensing={timeout: 0}", "sensing.timeout"),
        ("sensing={failsafe: land}", "sensing.failsafe"),
        ("sensing={lag: 2}", "sensing.lag"),
        ("sensing={predict: 1}", "sensing.predict"),
    ],
)
def test_bad_sensing_input_is_one_line_and_exit_2(one_line_error, override, field):
    one_line_error(["run", "case1", "--set", override], field)

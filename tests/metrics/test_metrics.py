"""Metrics as pure functions of hand-made results with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.metrics.distances import min_distance, min_obstacle_distance, obstacle_violation, security_violation
from swarmfield.metrics.lyapunov import lyapunov_nonincreasing
from swarmfield.metrics.motion import control_effort, convergence_time, saturated_fraction
from swarmfield.record.result import SimulationResult
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.rmin import parse_radii, r_min_from_curve


def _result(
    positions,
    velocities=None,
    targets=((0.0, 0.0, 0.0),),
    target_index=None,
    c=1.0,
    obstacles=(),
    saturated=None,
    V=None,
    dt=0.1,
):
    positions = np.asarray(positions, dtype=float)
    S, N, _ = positions.shape
    velocities = np.zeros_like(positions) if velocities is None else np.asarray(velocities, dtype=float)
    z = np.zeros((S, N))
    return SimulationResult(
        t=np.arange(S) * dt,
        positions=positions,
        velocities=velocities,
        acceleration=np.ones((S, N, 3)),
        desired_acceleration=np.ones((S, N, 3)),
        saturated=np.zeros((S, N), bool) if saturated is None else np.asarray(saturated),
        neighbour=np.full((S, N), -1 if N == 1 else 0),
        obstacle=np.full((S, N), 0 if len(obstacles) else -1),
        target_index=np.zeros(S, int) if target_index is None else np.asarray(target_index),
        V=z if V is None else np.asarray(V, dtype=float),
        V_r=z,
        V_o=z,
        dV_r=z,
        dV_o=z,
        mass=np.ones(N),
        security_distance=np.full(N, c),
        obstacle_clearance=np.full(N, c),
        max_acceleration=np.full(N, np.inf),
        obstacles=np.asarray(obstacles, dtype=float).reshape(-1, 3),
        targets=np.asarray(targets, dtype=float),
        k=1.0,
        dt=dt,
        convergence_tolerance=0.05,
        scenario=load_scenario("case1"),
        seed=0,
    )


def test_convergence_time_needs_every_later_sample():
    # error^2 per sample: 1, 0.01, 1, 0.01, 0.01 -> converged from t = 0.3 (not 0.1: it leaves again)
    speeds = np.sqrt([1.0, 0.01, 1.0, 0.01, 0.01])
    v = np.zeros((5, 2, 3))
    v[:, 0, 0] = speeds
    res = _result(np.zeros((5, 2, 3)) + [[0, 0, 0], [5, 0, 0]], velocities=v)
    assert convergence_time(res) == pytest.approx(0.3)


def test_convergence_time_none_when_not_converged_at_the_end():
    v = np.zeros((3, 2, 3))
    v[-1, 1, 2] = 1.0
    assert convergence_time(_result(np.zeros((3, 2, 3)) + [[0, 0, 0], [5, 0, 0]], velocities=v)) is None


def test_convergence_time_against_the_final_target_only():
    v = np.zeros((4, 1, 3))
    v[:, 0, 0] = [0.0, 0.0, 1.0, 1.0]  # at target 0 first, then at target 1 from t = 0.2
    res = _result(np.zeros((4, 1, 3)), velocities=v, targets=((0, 0, 0), (1, 0, 0)), target_index=[0, 0, 1, 1])
    assert convergence_time(res) == pytest.approx(0.2)
    res_never = _result(np.zeros((4, 1, 3)), velocities=v, targets=((0, 0, 0), (1, 0, 0)))
    assert convergence_time(res_never) is None  # never switched to the final target


def test_min_distance_and_violation():
    x = np.zeros((4, 3, 3))
    x[:, 1, 0] = [3.0, 2.0, 0.5, 2.0]  # agent 1 approaches agent 0, enters at t = 0.2, leaves
    x[:, 2, 1] = 10.0
    res = _result(x)
    md = min_distance(res)
    assert md.distance == pytest.approx(0.5) and md.time == pytest.approx(0.2) and md.pair == (0, 1)
    sv = security_violation(res)
    assert sv.violated and sv.first_time == pytest.approx(0.2) and sv.pairs == [(0, 1)]


def test_per_agent_security_distance_uses_the_larger():
    x = np.zeros((1, 2, 3))
    x[0, 1, 0] = 1.5
    res = _result(x)
    res.security_distance = np.array([1.0, 2.0])
    assert security_violation(res).violated  # agent 1's c = 2 m is broken


def test_obstacle_metrics():
    x = np.zeros((3, 1, 3))
    x[:, 0, 0] = [5.0, 1.5, 0.8]
    res = _result(x, obstacles=[[0, 0, 0], [10, 0, 0]])
    assert min_obstacle_distance(res) == pytest.approx(0.8)
    ov = obstacle_violation(res)
    assert ov.violated and ov.first_time == pytest.approx(0.2) and ov.pairs == [(0, 0)]
    assert min_obstacle_distance(_result(x)) is None


def test_effort_and_saturation():
    res = _result(np.zeros((11, 2, 3)) + [[0, 0, 0], [5, 0, 0]], saturated=np.tile([[True, False]], (11, 1)))
    # |a| = sqrt(3) for 1 s
    np.testing.assert_allclose(control_effort(res), np.sqrt(3.0) * 1.0, rtol=1e-12)
    np.testing.assert_array_equal(saturated_fraction(res), [1.0, 0.0])


def test_lyapunov_check_sees_an_increase_and_ignores_saturated_steps():
    x = np.zeros((3, 1, 3))
    v = np.ones((3, 1, 3))
    up = _result(x, velocities=v, V=[[1.0], [1.1], [1.2]])
    assert not lyapunov_nonincreasing(up)
    sat = _result(x, velocities=v, V=[[1.0], [1.1], [1.2]], saturated=[[True], [True], [True]])
    assert lyapunov_nonincreasing(sat)
    down = _result(x, velocities=v, V=[[1.2], [1.1], [1.0]])
    assert lyapunov_nonincreasing(down)


def test_r_min_is_not_fooled_by_an_unsafe_island():
    radii = parse_radii("5:9:1")
    assert radii.tolist() == [5, 6, 7, 8, 9]
    # safe at 6, unsafe at 7, safe from 8: r_min = 8, not 6
    assert r_min_from_curve(radii, np.array([True, False, True, False, False])) == 8.0
    assert r_min_from_curve(radii, np.array([False] * 5)) == 5.0
    assert r_min_from_curve(radii, np.array([False, False, False, False, True])) is None


def test_parse_radii_includes_stop_and_is_exact():
    assert parse_radii("7.4:7.8:0.1").tolist() == [7.4, 7.5, 7.6, 7.7, 7.8]


@pytest.mark.parametrize("n,spread", [(40, 3.0), (900, 9.0)])  # a small swarm (the scan), a large one (cells)
def test_violating_pairs_are_every_pair_closer_than_the_larger_security_distance(n, spread):
    """Exact against all pairs, with per-agent c (an agent with several neighbours inside, a pair
    seen only by the agent of the larger c) and a vanished agent (NaN)."""
    from swarmfield.metrics.sample import SCAN_UP_TO, Samples, violating_pairs_of

    rng = np.random.default_rng(n)
    x = rng.uniform(-spread, spread, (n, 3))
    x[3] = np.nan
    c = rng.uniform(0.3, 1.2, n)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    d = np.where(np.isnan(d), np.inf, d)
    truth = {(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < max(c[i], c[j])}
    s = Samples(n=np.array([0]), t=np.array([0.0]), x=x[None, None], c=c[None], b=c[None],
                nearest=np.argmin(d, axis=1)[None, None])  # fmt: skip
    inside = s.inside[0, 0]
    assert (inside.sum() > SCAN_UP_TO) == (n == 900)
    i, j = violating_pairs_of(x, c, inside)  # the compiled scan, every agent for each inside one
    assert set(zip(i.tolist(), j.tolist())) == truth
    assert len(truth) > inside.sum() / 2  # several pairs per agent: not only nearest-neighbour pairs
    keys = s.pairs[:, 2]  # as the metrics find them: above SCAN_UP_TO agents, a cell list
    assert {(int(k) // n, int(k) % n) for k in keys} == truth and len(keys) == len(truth)

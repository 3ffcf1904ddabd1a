"""Dense 3-D crowds behind the ``backup`` filter: the guarantee does not rest on a fixed k.

Two cubic lattices at 1.1 m spacing (c = 1 m), started at rest next to each other, are sent
through each other at up to 8 m/s: at that speed a pair's reach (safety.coverage) is about 10 m,
and every agent has far more than 16 neighbours in it. The filter guarded only its k nearest and
such crowds collided (0.33 m at k = 16); it now guards every neighbour within reach.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.safety.backup import TOLERANCE, backup_filter, backup_filter_indexed
from swarmfield.safety.coverage import reach_of
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense

C = 1.0


def crowd(side: int, speed: float, duration: float, geometry: str = "head_on", **cbf) -> dict:
    """Two (or four) side^3 lattices at 1.1 c spacing, at rest, told to cross at ``speed``."""
    spacing = 1.1 * C
    off = side * spacing / 2 + 0.6
    lat = {"shape": [side, side, side], "spacing": spacing}
    if geometry == "head_on":  # through each other, slightly offset so that no pair is exactly aligned
        centres = [[-off, 0, 0], [off, 0.3, 0.2]]
        targets = [[speed, 0, 0], [-speed, 0, 0]]
    else:  # four groups converging on the centre from the corners of a square
        centres = [[-off, -off, 0], [off, -off, 0.2], [off, off, 0], [-off, off, -0.2]]
        s = speed / np.sqrt(2.0)
        targets = [[s, s, 0], [-s, s, 0], [-s, -s, 0], [s, -s, 0]]
    return {
        "name": f"crowd{side}",
        "duration": duration,
        "dt": 0.05,
        "integrator": "rk4",
        "convergence_tolerance": 0.05,
        "swarm": {
            "formation": {"groups": [{"lattice": {**lat, "center": c}} for c in centres]},
            "mass": 1.0,
            "security_distance": C,
            "max_acceleration": 10.0,
        },
        "controller": {
            "law": "thesis",
            "k": 5.0,
            "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1},
            "safety": "cbf",
            "cbf": cbf,
        },
        "targets": [{"groups": targets}],
    }


def _safe(res) -> dict:
    s = summary(res)
    assert s.security_violation == 0, s.min_distance
    # the swept approach along the steps' chords too, less the tolerance kept beyond c
    assert s.min_distance >= C - TOLERANCE and s.swept_approach >= C - 2 * TOLERANCE
    return s.to_dict()


@pytest.mark.heavy
def test_two_dense_lattices_through_each_other_at_8_m_s_keep_apart():
    """The regression: 250 agents at rest, 1.1 m apart, sent through each other at 8 m/s. The
    k-nearest filter (k = 16, the default) let pairs collide here; every pair in reach is now guarded."""
    _safe(simulate(load_scenario(crowd(5, 8.0, 2.5))))


@pytest.mark.heavy
def test_four_dense_groups_converging_keep_apart():
    _safe(simulate(load_scenario(crowd(4, 8.0, 2.0, geometry="converge"))))


def test_a_small_k_hint_does_not_limit_the_guarantee():
    """``neighbours`` is a hint: at 1 the crowd still keeps apart (the pairs in reach are guarded)."""
    _safe(simulate(load_scenario(crowd(3, 8.0, 1.5, neighbours=1))))


@pytest.mark.heavy
def test_bounded_sensing_errors_behind_the_robust_form_keep_a_dense_crowd_apart():
    scn = crowd(3, 6.0, 1.5)
    scn["sensing"] = {"noise": "uniform", "position_noise": 0.02, "velocity_noise": 0.05}
    res = simulate(load_scenario(scn))
    _safe(res)


def test_a_crowd_beyond_the_tracking_capacity_brakes_and_is_counted():
    """More neighbours within reach than ``capacity``: the agents brake, the samples are counted,
    and the crowd still keeps apart (braking keeps every pair's share)."""
    res = simulate(load_scenario(crowd(3, 8.0, 1.0, capacity=6)))
    s = _safe(res)
    assert s["filter_shortfall_count"] and sum(s["filter_shortfall_count"]) > 0
    short = res.shortfall
    assert short is not None and short.any()
    # a shortfall agent's command is its backup: against its velocity (or zero at rest)
    n, i = np.argwhere(short[:-1])[-1]
    a, v = res.acceleration[n, i], res.velocities[n, i]
    assert np.dot(a, v) <= 1e-12


def test_a_sensing_range_short_of_the_reach_at_the_declared_speed_brakes_and_is_counted():
    """c + D(0) + D(8 m/s) is about 5.1 m: with 4 m of range no agent can ever see all it might
    need, so every agent brakes at every sample (at rest: it stays); with 30 m none falls short."""
    scn = crowd(2, 8.0, 1.0, max_speed=8.0)
    scn["swarm"]["sensing_range"] = 4.0
    res = simulate(load_scenario(scn))
    s = _safe(res)
    assert res.shortfall[:-1].all() and sum(s["filter_shortfall_count"]) == 16 * 20
    np.testing.assert_array_equal(res.positions[-1], res.positions[0])
    scn["swarm"]["sensing_range"] = 30.0
    s = _safe(simulate(load_scenario(scn)))
    assert sum(s["filter_shortfall_count"]) == 0


def test_without_a_shortfall_check_nothing_is_counted():
    s = summary(simulate(load_scenario(crowd(2, 4.0, 0.5))))
    assert sum(s.filter_shortfall_count) == 0


def _dense_state(rng, n=60, side=4.0):
    x = rng.uniform(-side, side, (1, n, 3))
    v = rng.normal(0.0, 3.0, (1, n, 3))
    return x, v


@pytest.mark.parametrize("k0", [1, 4, 16])
def test_guarded_pairs_are_the_k_nearest_and_every_pair_in_reach(k0):
    """The reference filter (a neighbourhood's arrays) and the in-place one (indices) guard the same
    pairs and give the same numbers, bit for bit; and guarding exactly that set by hand gives them too."""
    rng = np.random.default_rng(4)
    x, v = _dense_state(rng)
    B, N, _ = x.shape
    T = 0.05
    c = np.full((B, N), C)
    a = np.full((B, N), 10.0)
    b = np.ones((B, N))
    desired = rng.normal(0.0, 10.0, (B, N, 3))
    nb = sense(x, v, np.zeros((B, 1, 3)), N - 1, np.inf, c, b, a, np.zeros((0, 3)))
    ref, st_ref = backup_filter(desired, nb, T, guard_first=k0)
    ind, st_ind = backup_filter_indexed(desired, x, v, nb.index, c, a, b, np.zeros((0, 3)), T, guard_first=k0)
    np.testing.assert_array_equal(ref, ind)
    np.testing.assert_array_equal(st_ref, st_ind)
    # by hand: slot q guarded if q < k0 or |p| < c + tol + D(s_i) + D(s_j)
    D = reach_of(v, a, T)[0]
    d = np.linalg.norm(nb.p[0], axis=-1)
    j = nb.index[0]
    by_hand = (np.arange(N - 1)[None] < k0) | (d < C + TOLERANCE + D[:, None] + D[j])
    assert 0 < by_hand.sum() < by_hand.size  # some pairs out of reach, some beyond k0 in it
    index = np.where(by_hand, j, -1)[None]
    ind2, st2 = backup_filter_indexed(desired, x, v, index, c, a, b, np.zeros((0, 3)), T)
    np.testing.assert_array_equal(ind, ind2)
    np.testing.assert_array_equal(st_ind, st2)

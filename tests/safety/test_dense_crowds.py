"""Dense 3-D crowds behind the ``backup`` filter: the guarantee does not rest on a fixed k.

Two (or four) cubic lattices (c = 1 m, 1.02 to 1.5 c apart) start at rest, a run-up apart, and are
told to cross at 8 m/s, the declared bound: they meet at 7-8 m/s, where a pair's reach
(safety.coverage) is about 10 m and every agent has far more than 16 neighbours in it. The filter
that guarded only mutual k-nearest pairs let these crowds collide (measured on the code before it:
0.36 m for the two 5^3 lattices and for two 3^3, 0.10 m for the four converging 4^3 groups, at the
default k = 16; 0.02 m at k = 1 without a run-up); it now guards every neighbour within reach.
Every start here is checked to lie inside the filter's stated assumptions (safety.assumptions).
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.safety.assumptions import start_assumptions
from swarmfield.safety.backup import TOLERANCE, backup_filter
from swarmfield.safety.backup_indexed import backup_filter_indexed
from swarmfield.safety.coverage import reach_of
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense

C = 1.0
V_MAX = 8.0  # the declared bound on the agents' speed: the targets' speed


def crowd(
    side: int,
    speed: float,
    duration: float,
    geometry: str = "head_on",
    run_up: float = 0.0,
    spacing: float = 1.1,
    **cbf,
) -> dict:
    """Two (or four) side^3 lattices ``spacing`` c apart, at rest, ``run_up`` m farther from the
    centre than touching distance, told to cross at ``speed``."""
    spacing = spacing * C
    off = side * spacing / 2 + 0.6 + run_up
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


def _inside(scn) -> None:
    """The start is inside the filter's stated assumptions: a violation would be a real break."""
    sw = build_swarm(scn, np.random.default_rng(scn.seed))
    inside, why = start_assumptions(scn, sw.positions, sw.velocities)
    assert inside, why


def _safe(res, fast: float | None = 6.0) -> dict:
    s = summary(res)
    assert s.security_violation == 0, s.min_distance
    # the swept approach along the steps' chords too, less the tolerance kept beyond c
    assert s.min_distance >= C - TOLERANCE and s.swept_min_distance >= C - 2 * TOLERANCE
    if fast is not None:  # the crowd did get up to speed: the test is not won by standing still
        assert np.linalg.norm(res.velocities, axis=-1).max() >= fast
    return s.to_dict()


def _run(d: dict):
    scn = load_scenario(d)
    _inside(scn)
    return simulate(scn)


@pytest.mark.heavy
def test_two_dense_lattices_through_each_other_at_8_m_s_keep_apart():
    """The regression: 250 agents at rest, 1.1 c apart, meeting at 7-8 m/s (the k-nearest filter:
    0.36 m at the default k = 16)."""
    _safe(_run(crowd(5, V_MAX, 3.0, run_up=7.0)))


@pytest.mark.heavy
def test_four_dense_groups_converging_keep_apart():
    """256 agents in four groups converging (the k-nearest filter: 0.10 m)."""
    _safe(_run(crowd(4, V_MAX, 3.0, geometry="converge", run_up=7.0)))


@pytest.mark.parametrize("spacing", [1.02, 1.1, 1.5])
@pytest.mark.parametrize("geometry", ["head_on", pytest.param("converge", marks=pytest.mark.heavy)])
def test_dense_crowds_of_several_densities_at_the_declared_speed_keep_apart(spacing, geometry):
    """54 and 108 agents (the compiled blocks, which sense every other agent, and the step loop
    with its growing search), from 1.02 c to 1.5 c apart, at the declared 8 m/s."""
    _safe(_run(crowd(3, V_MAX, 3.0, geometry=geometry, run_up=7.0, spacing=spacing)))


@pytest.mark.parametrize("k", [1, 4])
def test_a_small_k_hint_does_not_limit_the_guarantee(k):
    """``neighbours`` is a hint: at 1 or 4 the crowd still keeps apart (the pairs in reach are
    guarded); the k-nearest filter at k = 1 came to 0.02 m on the crowd without a run-up."""
    _safe(simulate(load_scenario(crowd(3, V_MAX, 1.5, neighbours=k))), fast=None)
    _safe(_run(crowd(3, V_MAX, 3.0, run_up=7.0, neighbours=k)))


@pytest.mark.parametrize(
    "sensing",
    [
        {"noise": "uniform", "position_noise": 0.02, "velocity_noise": 0.05},
        {"noise": "uniform", "position_noise": 0.05, "velocity_noise": 0.1},
    ],
    ids=["small", "large"],
)
def test_bounded_sensing_errors_behind_the_robust_form_keep_a_dense_crowd_apart(sensing):
    """Bounded (uniform) position and velocity errors, declared: the robust form widens each pair's
    reach test and its braking check by them."""
    d = crowd(3, V_MAX, 3.0, run_up=7.0)
    d["sensing"] = sensing
    scn = load_scenario(d)
    assert scn.robust_filter
    _inside(scn)
    _safe(simulate(scn))


def test_a_crowd_beyond_the_tracking_capacity_brakes_and_is_counted():
    """More neighbours within reach than ``capacity``: at rest none is in reach (the lattice is
    1.1 c apart), so the agents set off; as their reach grows past 6 neighbours they fall short,
    brake, and the samples are counted; the crowd keeps apart (braking keeps every pair's share)."""
    d = crowd(3, V_MAX, 3.0, run_up=7.0, capacity=6)
    res = _run(d)
    s = _safe(res, fast=None)
    short = res.shortfall
    assert short is not None and short.any() and not short[0].any()  # detected in flight, not at rest
    assert sum(s["filter_shortfall_count"]) == int(short[:-1].sum()) > 0
    # a shortfall agent's command is its backup: against its velocity (or zero at rest)
    for n, i in np.argwhere(short[:-1])[:50]:
        a, v = res.acceleration[n, i], res.velocities[n, i]
        assert np.dot(a, v) <= 1e-12 * (1.0 + np.dot(v, v))
        assert np.linalg.norm(np.cross(a, v)) <= 1e-9 * (1.0 + np.linalg.norm(a) * np.linalg.norm(v))
    # with room for every neighbour in reach, none falls short
    d["controller"]["cbf"]["capacity"] = 200
    assert sum(_safe(_run(d))["filter_shortfall_count"]) == 0


def test_a_sensing_range_short_of_the_reach_at_the_declared_speed_brakes_and_is_counted():
    """c + D(0) + D(8 m/s) is about 5.1 m: with 4 m of range no agent can ever see all it might
    need, so every agent brakes at every sample (at rest: it stays); with 30 m none falls short."""
    scn = crowd(2, V_MAX, 1.0, max_speed=V_MAX)
    scn["swarm"]["sensing_range"] = 4.0
    res = simulate(load_scenario(scn))
    s = _safe(res, fast=None)
    assert res.shortfall[:-1].all() and sum(s["filter_shortfall_count"]) == 16 * 20
    np.testing.assert_array_equal(res.positions[-1], res.positions[0])
    scn["swarm"]["sensing_range"] = 30.0
    s = _safe(simulate(load_scenario(scn)), fast=None)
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
    assert 0 < by_hand.sum() < by_hand.size  # some pairs out of reach
    assert by_hand[:, k0:].any()  # and some beyond the k0 nearest in it: a fixed k would leave them out
    index = np.where(by_hand, j, -1)[None]
    ind2, st2 = backup_filter_indexed(desired, x, v, index, c, a, b, np.zeros((0, 3)), T)
    np.testing.assert_array_equal(ind, ind2)
    np.testing.assert_array_equal(st_ind, st2)


def test_an_agent_above_the_declared_speed_brakes_where_the_range_relies_on_it():
    """The range test counts on no neighbour being faster than ``max_speed``: with a finite range,
    an agent above it is in shortfall and brakes back under it; with an unlimited range the bound
    is not needed and nothing is counted."""
    d = crowd(2, V_MAX, 2.0, run_up=7.0, max_speed=4.0)
    d["swarm"]["sensing_range"] = 40.0  # beyond every reach at 4 m/s: only the speed trips it
    res = simulate(load_scenario(d))
    s = _safe(res, fast=None)
    speed = np.linalg.norm(res.velocities, axis=-1)
    assert (res.shortfall[:-1] == (speed[:-1] > 4.0)).all()
    assert sum(s["filter_shortfall_count"]) > 0
    assert speed.max() <= 4.0 + 10.0 * 0.05 + 1e-9  # at most one period's acceleration above it
    del d["swarm"]["sensing_range"]
    res = simulate(load_scenario(d))
    assert sum(_safe(res)["filter_shortfall_count"]) == 0  # and it flies at 7-8 m/s


def test_a_dense_crowd_in_compiled_blocks_step_by_step_and_on_the_reference_engine_is_the_same(monkeypatch):
    """54 agents meeting at 7-8 m/s: the compiled blocks (every other agent sensed, the reach test
    in the kernel), the compiled step loop (the search grown until it holds every pair in reach) and
    the reference engine (numpy law, the filter on the neighbourhood's arrays with its reach mask)
    guard the same pairs: the first two give the same numbers bit for bit, the reference the same
    to rounding (its law sums in another order)."""
    import swarmfield.engine.run as engine_run

    scn = load_scenario(crowd(3, V_MAX, 2.0, run_up=5.0))
    assert engine_run._in_blocks(engine_run._build(scn, None, None, None, None))
    blocks = simulate(scn)
    with monkeypatch.context() as m:
        m.setattr(engine_run, "_in_blocks", lambda run: False)
        steps = simulate(scn)
    for field in ("positions", "velocities", "acceleration", "filtered", "infeasible"):
        np.testing.assert_array_equal(getattr(blocks, field), getattr(steps, field), err_msg=field)
    d = crowd(3, V_MAX, 2.0, run_up=5.0)
    d["controller"]["engine"] = "reference"
    ref = simulate(load_scenario(d))
    np.testing.assert_allclose(ref.positions, blocks.positions, rtol=0, atol=1e-9)
    assert summary(ref).min_distance == pytest.approx(summary(blocks).min_distance, abs=1e-9)
    _safe(blocks)

"""The closest approach between samples, along each step's chord: exact for straight chords."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import random_state
from swarmfield.engine.run import simulate
from swarmfield.metrics import swept
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario

PASS = [
    "swarm.formation=null",
    "swarm.positions=[[-10, 0.25, 0], [10, -0.25, 0]]",
    "swarm.velocities=[[20, 0, 0], [-20, 0, 0]]",
    "swarm.max_acceleration=0.001",
    "dt=0.3",
    "duration=1.2",
    "integrator=euler",
]


def test_a_pass_between_samples_is_a_violation():
    """The issue's reproducer: 0.5 m apart between samples, c = 1 m; the samples see 4 m at best."""
    s = summary(simulate(load_scenario("case1", PASS)))
    assert s.min_distance > 4.0 and not s.security_violation
    assert s.swept_min_distance == pytest.approx(0.5, abs=1e-4)
    assert s.swept_min_distance_time == pytest.approx(0.5, abs=1e-4)
    assert s.swept_violation and s.swept_violating_pairs == [[0, 1]]


def test_on_the_fly_equals_the_whole_record():
    full = summary(simulate(load_scenario("case1", PASS)))
    part = summary(simulate(load_scenario("case1", [*PASS, "recording.every=3"])))
    for key in swept.SweptApproach.keys:
        assert getattr(full, key) == getattr(part, key), key


def test_the_chord_approach_of_two_segments():
    d, s = swept.chord_approach(
        np.array([[-2.0, 1.0, 0.0], [3.0, 0.0, 0.0]]), np.array([[2.0, 1.0, 0.0], [4.0, 0.0, 0.0]])
    )
    np.testing.assert_allclose(d, [1.0, 3.0])
    np.testing.assert_allclose(s, [0.5, 0.0])


def _all_pairs_equal_cells(res, monkeypatch):
    """The swept keys of ``res`` from all pairs and from the cell list (every size above 1) are the
    same; the summary, once."""
    monkeypatch.setattr(swept, "BRUTE_FORCE_UP_TO", 10**6)
    brute = summary(res)
    monkeypatch.setattr(swept, "BRUTE_FORCE_UP_TO", 1)
    cells = summary(res)
    for key in swept.SweptApproach.keys:
        assert getattr(cells, key) == getattr(brute, key), key
    return brute


@pytest.mark.parametrize("n", [12, 80])
def test_the_tree_path_equals_all_pairs_and_is_never_above_the_sampled_minimum(monkeypatch, n):
    rng = np.random.default_rng(n)
    x, v = random_state(rng, 1, n, spread=8.0)
    over = [
        "swarm.formation=null",
        f"swarm.positions={x[0].tolist()}",
        f"swarm.velocities={(3 * v[0]).tolist()}",
        "duration=0.6",
        "dt=0.02",
        "integrator=euler",
    ]
    res = simulate(load_scenario("case1", over))
    brute = _all_pairs_equal_cells(res, monkeypatch)
    assert brute.swept_min_distance <= brute.min_distance
    # and the exact all-pairs chord minimum, computed here independently
    X = res.positions
    r = X[:, :, None] - X[:, None]
    iu = np.triu_indices(n, 1)
    d, _ = swept.chord_approach(r[:-1][:, iu[0], iu[1]], r[1:][:, iu[0], iu[1]])
    assert brute.swept_min_distance == pytest.approx(d.min(), rel=1e-12)


@pytest.mark.filterwarnings("ignore::swarmfield.engine.start.StartWarning")  # inside c from the start, on purpose
def test_the_cell_path_on_a_lattice_of_ties_and_many_violations_equals_all_pairs(monkeypatch):
    """A 20 x 20 lattice 0.9 m apart (c = 1 m), flying as one: 760 violating pairs, and distances
    tied across the lattice at the start."""
    g = np.arange(20) * 0.9
    x = np.array([[a, b, 0.0] for a in g for b in g])
    over = [
        "swarm.formation=null",
        f"swarm.positions={x.tolist()}",
        f"swarm.velocities={np.tile([2.0, 0.0, 0.0], (400, 1)).tolist()}",
        "duration=0.1",
        "dt=0.02",
        "integrator=euler",
        "controller.repulsive=null",
    ]
    cells = _all_pairs_equal_cells(simulate(load_scenario("case1", over)), monkeypatch)
    assert len(cells.swept_violating_pairs) == 2 * 20 * 19
    # the start's least distance is tied between many pairs (the lattice's rows are alike)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(400, 1)]
    assert (d == d.min()).sum() > 1


def test_the_parallel_chord_scan_of_a_batch_is_the_serial_one(all_threads):
    """The swarms of a batch scanned on every thread give what one thread gives, a vanished agent included."""
    import numba

    from swarmfield.metrics.swept import _chord_scan_of_swarms

    rng = np.random.default_rng(7)
    S, B, N = 40, 6, 5
    x = np.cumsum(rng.normal(scale=0.3, size=(S + 1, B, N, 3)), axis=0)
    x[10:, 2, 3] = np.nan
    i, j = np.triu_indices(N, 1)
    thr = np.full((B, len(i)), 1.0)
    outs = []
    for threads in (all_threads, 1):
        numba.set_num_threads(threads)
        bad = np.zeros((B, len(i)), dtype=np.bool_)
        parts = [np.full(B, np.inf), np.full(B, -1), np.full(B, -1), np.zeros(B), np.full(B, np.inf)]
        _chord_scan_of_swarms(x, (i.astype(np.int64), j.astype(np.int64), thr, bad), *parts)
        outs.append((bad, *parts))
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)
    assert outs[0][0].any() and np.isfinite(outs[0][1]).all()


def test_pair_sets_keep_each_swarms_pairs_apart_and_in_order():
    from swarmfield.metrics.distances import PairSets

    sets = PairSets(4)
    sets.add(np.array([2, 0, 2]), np.array([7, 1, 3]))
    sets.add(np.array([2, 2]), np.array([3, 5]))
    assert sets.of(0).tolist() == [1] and sets.of(1).tolist() == [] and sets.of(2).tolist() == [3, 5, 7]

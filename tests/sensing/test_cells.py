"""The cell list returns exactly the brute-force neighbour, ties to the lowest index."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.cells import CellList, Index, NeighbourTracker
from swarmfield.sensing.neighbours import BruteForce


def _same(x):
    x = np.asarray(x, dtype=float)[None]
    np.testing.assert_array_equal(CellList().nearest(x), BruteForce().nearest(x))


def _cases():
    rng = np.random.default_rng(0)
    n = 1500
    yield "uniform", rng.uniform(0, 40, (n, 3))
    yield (
        "clustered",
        np.concatenate([rng.normal(0, 0.5, (700, 3)), rng.normal(50, 0.5, (700, 3)), rng.uniform(-1e3, 1e3, (100, 3))]),
    )
    yield "line", np.c_[rng.uniform(0, 100, n), np.zeros(n), np.zeros(n)]
    yield "plane", np.c_[rng.uniform(0, 100, (n, 2)), np.full(n, 3.0)]
    yield "tilted line", np.outer(rng.uniform(0, 50, n), [1.0, 2.0, -0.5])
    yield "huge spread", np.concatenate([rng.normal(0, 1, (500, 3)), rng.normal(1e9, 1, (500, 3)), [[-1e12, 3, 0]]])
    yield "many in one cell", np.concatenate([rng.uniform(0, 1e-3, (800, 3)), rng.uniform(0, 100, (50, 3))])
    yield "integer lattice (ties)", np.stack(np.meshgrid(*[np.arange(11.0)] * 3), -1).reshape(-1, 3)
    yield "N = 2", rng.uniform(0, 1, (2, 3))
    yield "N = 3 collinear ties", np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])


@pytest.mark.parametrize("name,x", list(_cases()), ids=[c[0] for c in _cases()])
def test_matches_brute_force(name, x):
    _same(x)


def test_single_agent_has_no_neighbour():
    assert CellList().nearest(np.zeros((1, 1, 3))).tolist() == [[-1]]


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(2, 60), st.just(3)),
        elements=st.sampled_from([-3.0, -1.0, 0.0, 0.5, 1.0, 2.0, 7.0, 1e6]),
    ),
    st.floats(0.01, 10.0),
)
def test_hypothesis_any_points_any_cell_size(x, h):
    """Any point set (coincident points and exact ties included), any cell side: brute force's answer."""
    expected = BruteForce().nearest(x[None])[0]
    np.testing.assert_array_equal(Index(x, h).nearest(x), expected)


def test_stale_index_is_exact_within_delta():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 30, (3000, 3))
    index = Index(x)
    moved = x + rng.uniform(-0.3, 0.3, x.shape)
    delta = float(np.linalg.norm(moved - x, axis=1).max())
    np.testing.assert_array_equal(index.nearest(moved, delta), BruteForce().nearest(moved[None])[0])


def test_tracker_reuses_work_and_stays_exact():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 60, (4000, 3))
    v = rng.normal(0, 5, x.shape)
    tracker = NeighbourTracker()
    for _ in range(8):
        np.testing.assert_array_equal(tracker.nearest(x), BruteForce().nearest(x[None])[0])
        x = x + 0.002 * v
    assert tracker.full_queries < 8  # it did reuse the index


def test_tracker_re_answers_fewer_agents_than_a_bound_on_the_neighbours_distance_would_and_stays_exact():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    x0 = rng.uniform(0, 40, (4000, 3))
    v = rng.normal(0, 1, x0.shape)
    tracker = NeighbourTracker()
    first = tracker.nearest(x0).copy()
    d, j = cKDTree(x0).query(x0, k=3)
    for tau in (0.002, 0.006, 0.02):
        x = x0 + tau * v
        before = tracker.requeried
        got = tracker.nearest(x)
        np.testing.assert_array_equal(got, BruteForce().nearest(x[None])[0])
        assert tracker.full_queries == 1
        assert np.any(got != first)  # neighbours did change without a full query
        # fewer re-answers than bounding j's distance by sqrt(d1) + D_i + D_j would need
        e = np.linalg.norm(tau * (v - v.mean(axis=0)), axis=1)
        bounded = np.count_nonzero(d[:, 2] - d[:, 1] <= 2 * e + e[j[:, 1]] + e.max())
        assert 0 < tracker.requeried - before < bounded


def test_cell_list_search_in_a_scenario_gives_the_reference_run():
    ref = simulate(load_scenario("case2", ["duration=2.5", "controller.engine=reference"]))
    cel = simulate(load_scenario("case2", ["duration=2.5", "controller.neighbour_search=cell_list"]))
    np.testing.assert_array_equal(ref.neighbour, cel.neighbour)
    np.testing.assert_array_equal(ref.positions, cel.positions)


def _brute_k_nearest(x: np.ndarray, K: int, radius: float) -> np.ndarray:
    """The all-pairs answer: sorted by distance, ties to the lowest index, -1 beyond the range."""
    n = len(x)
    r = x[:, None] - x[None]
    d2 = np.einsum("ijk,ijk->ij", r, r)
    d2[np.arange(n), np.arange(n)] = np.inf
    order = np.argsort(d2, axis=1, kind="stable")[:, :K]
    return np.where(np.take_along_axis(d2, order, axis=1) <= radius * radius, order, -1)


@pytest.mark.parametrize(
    "shape",
    ["volume", "plane", "line", "lattice", "clusters", "one_far_away"],
)
@pytest.mark.parametrize("K, radius", [(1, np.inf), (8, np.inf), (16, 3.0), (5, 1.0)])
def test_k_nearest_in_cells_equals_all_pairs_with_its_ties(shape, K, radius):
    from swarmfield.sensing.k_nearest import k_nearest_in_cells

    rng = np.random.default_rng(7)
    n = 900
    if shape == "volume":
        x = rng.uniform(0, 20, (n, 3))
    elif shape == "plane":
        x = np.column_stack([rng.uniform(0, 40, (n, 2)), np.zeros(n)])
    elif shape == "line":
        x = np.column_stack([rng.uniform(0, 300, n), np.zeros((n, 2))])
    elif shape == "lattice":  # every agent has 6 neighbours at exactly 1 m: ties everywhere
        g = np.arange(10, dtype=np.float64)
        x = np.stack(np.meshgrid(g, g, g[:9], indexing="ij"), axis=-1).reshape(-1, 3)
        x = x[rng.permutation(len(x))]
    elif shape == "clusters":
        centres = rng.uniform(0, 1000, (6, 3))
        x = centres[rng.integers(0, 6, n)] + rng.normal(0, 0.5, (n, 3))
    else:
        x = rng.uniform(0, 20, (n, 3))
        x[17] = [1e4, -3e3, 50.0]
    want = _brute_k_nearest(x, K, radius)
    np.testing.assert_array_equal(k_nearest_in_cells(x, K, radius), want)


def test_k_nearest_uses_the_cell_list_above_the_brute_force_size_with_the_same_ties():
    from swarmfield.sensing.neighbourhood import BRUTE_FORCE_UP_TO, k_nearest

    g = np.arange(9, dtype=np.float64)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)  # 729 > 512 agents
    assert len(lattice) > BRUTE_FORCE_UP_TO
    x = np.stack([lattice, lattice[::-1].copy()])
    x[1, 5] = np.nan  # a vanished agent: nobody's neighbour, and it has none
    got = k_nearest(x, 6, radius=1.0)
    np.testing.assert_array_equal(got[0], _brute_k_nearest(x[0], 6, 1.0))
    assert (got[1, 5] == -1).all() and not (got[1] == 5).any()
    alive = np.flatnonzero(np.isfinite(x[1]).all(axis=1))
    sub = _brute_k_nearest(x[1][alive], 6, 1.0)
    np.testing.assert_array_equal(got[1][alive], np.where(sub >= 0, alive[np.maximum(sub, 0)], -1))


@pytest.mark.parametrize("K, radius", [(16, np.inf), (8, 2.5), (1, np.inf)])
def test_the_k_nearest_tracker_stays_exact_as_a_swarm_moves_and_rebuilds(K, radius):
    from swarmfield.sensing.k_nearest import KNearestTracker

    rng = np.random.default_rng(11)
    n = 800
    x = rng.uniform(0, 18, (n, 3))
    v = rng.normal(0, 1.0, (n, 3)) + [5.0, 0.0, 0.0]  # a common drift: it costs no rebuild
    tracker = KNearestTracker(K, radius)
    for step in range(60):
        np.testing.assert_array_equal(tracker.nearest(x), _brute_k_nearest(x, K, radius), err_msg=f"step {step}")
        x = x + 0.05 * v
    assert 1 < tracker.builds < 60  # it re-used its lists, and rebuilt them when the agents had moved


def test_the_k_nearest_tracker_keeps_the_ties_of_a_moving_lattice():
    from swarmfield.sensing.k_nearest import KNearestTracker

    g = np.arange(9, dtype=np.float64)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    tracker = KNearestTracker(6, 1.0)
    for step in range(5):
        shifted = x + step * np.array([0.25, -0.5, 0.125])  # exact in binary: the ties stay ties
        np.testing.assert_array_equal(tracker.nearest(shifted), _brute_k_nearest(shifted, 6, 1.0))
    assert tracker.builds == 1


def test_the_k_nearest_trackers_candidates_come_nearest_first_ties_to_the_lowest_index():
    from swarmfield.sensing.k_nearest import KNearestTracker

    g = np.arange(6, dtype=np.float64)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)  # many exact ties
    rng = np.random.default_rng(5)
    for x in (lattice, rng.uniform(0, 12, (500, 3))):
        tracker = KNearestTracker(8)
        tracker.nearest(x)
        for i in range(len(x)):
            cand = tracker.lst[tracker.offsets[i] : tracker.offsets[i + 1]]
            d2 = ((x[cand] - x[i]) ** 2).sum(axis=1)
            expected = cand[np.lexsort((cand, d2))]  # by distance, then index
            np.testing.assert_array_equal(cand, expected, err_msg=f"agent {i}")

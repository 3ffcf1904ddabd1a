"""Figures cost O(S N) memory whatever N: Fig. 2.4 of a large swarm is a band of nearest distances."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.scenario.load import load_scenario  # noqa: E402
from swarmfield.view import plots  # noqa: E402


def test_the_band_is_the_least_median_and_greatest_nearest_distance():
    res = simulate(load_scenario("dense_random", ["duration=0.2"]))
    band = plots.nearest_distance_band(res, block=7)  # blocks that do not divide S
    x = res.positions
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1)
    d[:, np.arange(x.shape[1]), np.arange(x.shape[1])] = np.inf
    nearest = d.min(axis=2)
    np.testing.assert_allclose(band[:, 0], nearest.min(axis=1), rtol=1e-12)
    np.testing.assert_allclose(band[:, 1], np.median(nearest, axis=1), rtol=1e-12)
    np.testing.assert_allclose(band[:, 2], nearest.max(axis=1), rtol=1e-12)
    fig = plots.relative_distances(res)
    assert len(fig.axes) == 1  # one panel, not one per agent with N - 1 lines each


def test_a_small_swarm_keeps_the_thesis_figure_where_asked():
    res = simulate(load_scenario("case1", ["duration=0.1"]))
    fig = plots.relative_distances(res, every_pair=True)  # the reproduction's Fig. 2.4
    assert sum(ax.has_data() for ax in fig.axes) == 5
    fig = plots.relative_distances(res)  # otherwise one panel: each agent's nearest neighbour
    assert len(fig.axes) == 1 and len(fig.axes[0].get_lines()) == 5 + 1  # five agents and c

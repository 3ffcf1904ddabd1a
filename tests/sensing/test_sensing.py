"""swarm.sensing_range: a neighbour farther than the range is not sensed (V_r = 0), on every path."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.distances import pairwise_distances
from swarmfield.scenario.load import load_scenario


@pytest.mark.parametrize(
    "overrides",
    [["controller.engine=reference"], ["controller.engine=fused"], ["controller.neighbour_search=cell_list"]],
)
def test_no_repulsion_beyond_range(overrides):
    scn = load_scenario(
        "obstacles", ["obstacles=[]", "controller.obstacle=null", "swarm.sensing_range=5.0", "duration=1.5", *overrides]
    )
    res = simulate(scn)
    d = pairwise_distances(res)[:, 0, 1]
    far, near = d > 5.0, d <= 5.0
    assert far.any() and near.any()
    assert np.all(res.V_r[far] == 0) and np.all(res.neighbour[far] == -1)
    assert np.all(res.V_r[near] > 0) and np.all(res.neighbour[near] == [1, 0])


def test_range_changes_the_run_and_engines_agree():
    base = ["swarm.sensing_range=2.5", "duration=2.0"]
    ref = simulate(load_scenario("case1", [*base, "controller.engine=reference"]))
    fus = simulate(load_scenario("case1", [*base, "controller.engine=fused"]))
    unlimited = simulate(load_scenario("case1", ["duration=2.0"]))
    np.testing.assert_array_equal(ref.neighbour, fus.neighbour)
    assert np.abs(ref.positions - fus.positions).max() <= 1e-12 * np.abs(ref.positions).max()
    assert not np.array_equal(ref.positions, unlimited.positions)


def test_bad_range():
    from swarmfield.errors import ScenarioError

    for value in ("0", "-1", ".nan"):
        with pytest.raises(ScenarioError, match="swarm.sensing_range"):
            load_scenario("case1", [f"swarm.sensing_range={value}"])

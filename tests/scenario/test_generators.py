"""Formation generators: counts, separation, determinism under the seed, shapes, groups."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.errors import ScenarioError
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.cells import Index


def _swarm(formation: str, *extra):
    return build_swarm(load_scenario("case1", [f"swarm.formation={formation}", *extra]))


def test_random_count_box_and_min_separation():
    sw = _swarm(
        "{random: {count: 20000, size: [200, 200, 100], center: [10, 0, 50], min_separation: 1.5,"
        " velocity: [5, 0, 0], velocity_noise: 0.5}}"
    )
    assert sw.n == 20000
    x = sw.positions
    assert np.all(x.min(axis=0) >= [-90, -100, 0]) and np.all(x.max(axis=0) <= [110, 100, 100])
    _, d1, _ = Index(x).nearest_two(x)
    assert np.sqrt(d1.min()) >= 1.5
    assert abs(sw.velocities[:, 0].mean() - 5.0) < 0.02 and abs(sw.velocities[:, 1].std() - 0.5) < 0.02


def test_random_is_determined_by_the_seed():
    f = "{random: {count: 500, size: [50, 50, 0], min_separation: 1.0}}"
    a, b = _swarm(f), _swarm(f)
    np.testing.assert_array_equal(a.positions, b.positions)
    c = _swarm(f, "seed=1")
    assert not np.array_equal(a.positions, c.positions)
    assert np.all(a.positions[:, 2] == 0.0)  # a zero side gives a plane


def test_random_that_cannot_fit_is_an_error():
    with pytest.raises(ScenarioError, match="swarm.formation.random.min_separation: could not place"):
        _swarm("{random: {count: 1000, size: [10, 10, 10], min_separation: 3.0}}")


def test_lattice_shape_spacing_centre():
    sw = _swarm("{lattice: {shape: [4, 3], spacing: 2.0, center: [10, 20, 5], velocity: [1, 2]}}")
    assert sw.n == 12
    np.testing.assert_allclose(sw.positions.mean(axis=0), [10, 20, 5])
    d = np.linalg.norm(sw.positions[:, None] - sw.positions[None], axis=-1) + np.eye(12) * 99
    assert d.min() == pytest.approx(2.0)
    assert np.all(sw.velocities == [1, 2, 0])


def test_groups_concatenate_in_order_and_overlap_is_an_error():
    f = (
        "{groups: [{lattice: {shape: [10, 10], spacing: 4, center: [-100, 0], velocity: [5, 0]}},"
        " {lattice: {shape: [10, 10], spacing: 4, center: [0, -100], velocity: [0, 5]}}]}"
    )
    sw = _swarm(f)
    assert sw.n == 200
    assert np.all(sw.velocities[:100] == [5, 0, 0]) and np.all(sw.velocities[100:] == [0, 5, 0])
    with pytest.raises(ScenarioError, match="swarm.formation.groups: agents"):
        _swarm("{groups: [{lattice: {shape: [3, 3], spacing: 1}}, {lattice: {shape: [3, 3], spacing: 1}}]}")


def test_formation_needs_exactly_one_generator(capsys):
    with pytest.raises(ScenarioError, match="exactly one"):
        load_scenario("case1", ["swarm.formation.lattice={shape: [2, 2], spacing: 1}"])
    assert main(["validate", "case1", "--set", "swarm.formation={lattice: {shape: [2, 2], spacing: 0}}"]) == 2
    assert "swarm.formation.lattice.spacing" in capsys.readouterr().err


def test_crossing_groups_run():
    f = (
        "{groups: [{lattice: {shape: [6, 6], spacing: 4, center: [-40, 0], velocity: [5, 0]}},"
        " {lattice: {shape: [6, 6], spacing: 4, center: [0, -40], velocity: [0, 5]}}]}"
    )
    res = simulate(load_scenario("case1", [f"swarm.formation={f}", "duration=1.0", "targets=[{velocity: [2, 2]}]"]))
    assert res.positions.shape == (1001, 72, 3)

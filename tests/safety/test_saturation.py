"""Eq. 2.40 for any magnitude: the bound along the command's own direction, never zero by overflow."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.errors import DivergenceError
from swarmfield.metrics.summary import summary
from swarmfield.safety.saturation import direction, saturate_norm
from swarmfield.scenario.load import load_scenario


@pytest.mark.parametrize(
    "u",
    [
        [3e200, -4e200, 0.0],  # |u|^2 overflows
        [3e307, 4e307, 0.0],  # |u| itself overflows
        [np.inf, 1.0, 0.0],  # infinite: the limit of u/|u|
        [-np.inf, np.inf, 0.0],
    ],
)
def test_a_huge_command_is_the_bound_along_its_direction(u):
    a, active = saturate_norm(np.array([[u]]), np.array([[10.0]]))
    assert active[0, 0]
    assert np.linalg.norm(a[0, 0]) == pytest.approx(10.0, rel=1e-15)
    u = np.array(u)
    w = np.where(np.isinf(u), np.sign(u), 0.0) if np.isinf(u).any() else u / np.abs(u).max()
    np.testing.assert_allclose(a[0, 0], 10.0 * w / np.linalg.norm(w), rtol=1e-15)


def test_direction_is_a_unit_vector_and_nan_stays_nan():
    d = direction(np.array([[1e300, 1e300, 0.0], [0.0, 0.0, -np.inf], [np.nan, 0.0, 0.0]]))
    np.testing.assert_allclose(d[0], [2**-0.5, 2**-0.5, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(d[1], [0.0, 0.0, -1.0])
    assert np.isnan(d[2]).all()


def test_an_ordinary_command_is_untouched_bitwise():
    rng = np.random.default_rng(1)
    u = rng.normal(0, 30, (2, 50, 3))
    a, active = saturate_norm(u, np.full((2, 50), 40.0))
    np.testing.assert_array_equal(a[~active], u[~active])
    norm = np.sqrt(np.einsum("...k,...k->...", u, u))
    np.testing.assert_array_equal(a[active], u[active] * (40.0 / norm[active])[:, None])


@pytest.mark.parametrize("engine", ["reference", "fused"])
@pytest.mark.parametrize("over", [["controller.repulsive.p=90"], ["controller.k=1e300"]])
def test_an_overflowing_law_saturates_at_the_bound_not_at_zero(engine, over):
    # the reproducer: control effort was 0 for every agent, saturated_fraction 1
    scn = load_scenario("case1", [*over, "duration=0.1", f"controller.engine={engine}"])
    s = summary(simulate(scn))
    assert min(s.control_effort) > 0.5  # the bound (10 m/s^2) over most of 0.1 s
    assert all(e <= 10.0 * 0.1 + 1e-9 for e in s.control_effort)


def test_an_unbounded_command_that_is_not_finite_stops_the_run_with_the_agent_and_time():
    scn = load_scenario("case1", ["controller.repulsive.p=90", "swarm.max_acceleration=null", "duration=0.1"])
    with pytest.raises(DivergenceError, match=r"agent \d+ at t = [0-9.e-]+ s: the command is"):
        simulate(scn)


def test_the_cli_says_so_in_one_line(capsys):
    from swarmfield.cli import main

    rc = main(["run", "case1", "--json", "--set", "controller.repulsive.p=90", "--set", "swarm.max_acceleration=null"])
    captured = capsys.readouterr()
    assert rc == 2 and captured.out == ""
    assert len(captured.err.strip().splitlines()) == 1 and "the command is" in captured.err

"""The stages on their own: potentials, saturation, integrators, neighbour search."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield import load_scenario, simulate
from swarmfield.integrators import EULER, INTEGRATORS, RK4
from swarmfield.neighbours import BruteForce, nearest_point
from swarmfield.potentials import POTENTIALS, PotentialFamily, get_potential, register_potential
from swarmfield.saturation import saturate_norm


@pytest.mark.parametrize("name", ["gradient", "gaussian", "sinusoidal"])
@pytest.mark.parametrize("p", [1, 2, 3])
def test_family_derivative_is_the_derivative(name, p):
    """dV/dD against a central difference, 1e-7 relative; and the thesis's shape conditions 2.19-2.21."""
    fam = get_potential(name)
    D = np.linspace(0.05, 6.0, 400)
    h = 1e-6 * np.maximum(D, 1)
    fd = (fam.value(D + h, p) - fam.value(D - h, p)) / (2 * h)
    np.testing.assert_allclose(fam.derivative(D, p), fd, rtol=1e-6, atol=1e-10)
    assert np.all(fam.derivative(D, p) < 0)  # Eq. 2.20
    assert fam.value(np.array([1e6]), p)[0] < 1e-5  # Eq. 2.21


def test_bounded_families_peak_at_one():
    for name in ("gaussian", "sinusoidal"):
        assert get_potential(name).value(np.array([0.0]), 1)[0] == pytest.approx(1.0)  # Eq. 2.19


def test_user_family_from_a_scenario_file(tmp_path):
    @register_potential("test_rational")
    class Rational(PotentialFamily):
        def value(self, D, p):
            return 1.0 / (1.0 + D**p)

        def derivative(self, D, p):
            return -p * D ** (p - 1) / (1.0 + D**p) ** 2

    try:
        path = tmp_path / "s.yaml"
        text = (load_scenario("case1").model_dump_json())
        import json

        import yaml

        data = json.loads(text)
        data["controller"]["repulsive"]["type"] = "test_rational"
        data["duration"] = 1.0
        path.write_text(yaml.safe_dump(data))
        res = simulate(load_scenario(path))
        assert res.V_r.max() > 0.0
    finally:
        POTENTIALS.pop("test_rational")


def test_plugins_from_entry_points(monkeypatch):
    import swarmfield.potentials as pot

    class EP:
        name = "test_plugin_family"

        def load(self):
            class Flat(PotentialFamily):
                def value(self, D, p):
                    return np.exp(-D)

                def derivative(self, D, p):
                    return -np.exp(-D)

            return Flat

    import importlib.metadata as md

    monkeypatch.setattr(md, "entry_points", lambda group: [EP()] if group == "swarmfield.potentials" else [])
    monkeypatch.setattr(pot, "_plugins_loaded", False)
    try:
        scn = load_scenario("case1", ["controller.repulsive.type=test_plugin_family", "duration=0.2"])
        assert scn.controller.repulsive.type == "test_plugin_family"
    finally:
        POTENTIALS.pop("test_plugin_family", None)


def test_saturation_scales_the_whole_vector():
    """Eq. 2.40 (thesis-notes item 4): length u_max, direction kept; untouched below the bound."""
    u = np.array([[[30.0, -40.0, 0.0], [3.0, 4.0, 0.0], [1.0, 1.0, 1.0]]])
    bound = np.array([[10.0, 10.0, np.inf]])
    out, active = saturate_norm(u, bound)
    np.testing.assert_allclose(out[0, 0], [6.0, -8.0, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(out[0, 1:], u[0, 1:])
    np.testing.assert_array_equal(active, [[True, False, False]])


@pytest.mark.parametrize("method", list(INTEGRATORS.values()), ids=list(INTEGRATORS))
def test_butcher_tables(method):
    A, b, c = np.array(method.A), np.array(method.b), np.array(method.c)
    assert np.isclose(b.sum(), 1.0)
    np.testing.assert_allclose(A.sum(axis=1), c)
    assert np.all(np.triu(A) == 0)


@pytest.mark.parametrize("method,order", [(RK4, 4), (EULER, 1)])
def test_order_on_an_analytic_problem(method, order):
    """y' = [y1, -y0] (a rotation), y(1) against cos/sin: the error ratio for dt halving is 2^order (+-20%)."""

    def solve(h):
        y = np.array([1.0, 0.0])
        for n in range(round(1.0 / h)):
            y = method.step(lambda t, y: np.array([y[1], -y[0]]), n * h, y, h)
        return np.abs(y - [np.cos(1.0), -np.sin(1.0)]).max()

    ratio = solve(0.02) / solve(0.01)
    assert 0.8 * 2**order < ratio < 1.2 * 2**order


def test_rk4_scaled_error_against_exact_solution():
    """scipy-style check: |y - y_true| / (atol + rtol |y_true|) < 5 for y' = -2 y, dt = 1e-3."""
    y, h = np.array([1.0]), 1e-3
    for n in range(1000):
        y = RK4.step(lambda t, y: -2 * y, n * h, y, h)
    true = np.exp(-2.0)
    assert abs(y[0] - true) / (1e-14 + 1e-12 * true) < 5


def test_brute_force_ties_go_to_the_lowest_index():
    x = np.array([[[0.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]])
    nbr = BruteForce().nearest(x)
    assert nbr[0, 0] == 1  # agents 1, 2 and 3 are all at 1 m from agent 0
    assert nbr[0, 1] == 0 and nbr[0, 2] == 0


def test_single_agent_has_no_neighbour_and_no_repulsion():
    scn = load_scenario("case1", ["swarm.formation.ring.count=1", "duration=1.0"])
    res = simulate(scn)
    assert np.all(res.neighbour == -1) and np.all(res.V_r == 0)
    from swarmfield.metrics import min_distance, summary

    assert min_distance(res).distance is None
    assert summary(res).security_violation is False


def test_nearest_point_without_obstacles():
    assert np.all(nearest_point(np.zeros((2, 3, 3)), np.zeros((0, 3))) == -1)


def test_component_saturation_clips_each_component():
    from swarmfield.saturation import saturate_component

    u = np.array([[[30.0, -4.0, 12.0], [3.0, 4.0, 0.0]]])
    out, active = saturate_component(u, np.array([[10.0, 10.0]]))
    np.testing.assert_array_equal(out[0, 0], [10.0, -4.0, 10.0])
    np.testing.assert_array_equal(out[0, 1], u[0, 1])
    np.testing.assert_array_equal(active, [[True, False]])


def test_readings_run_on_the_reference_path_only():
    from swarmfield.errors import ScenarioError
    from swarmfield.simulator import fused_applies

    for option in ("controller.chain_rule=printed", "controller.saturation=component"):
        scn = load_scenario("case1", [option, "duration=0.3"])
        assert not fused_applies(scn)
        simulate(scn)
        with pytest.raises(ScenarioError, match="controller.engine"):
            simulate(load_scenario("case1", [option, "controller.engine=fused", "duration=0.1"]))
    with pytest.raises(ScenarioError, match="controller.saturation"):
        load_scenario("case1", ["controller.saturation=box"])

"""The stages on their own: potentials, saturation, integrators, neighbour search."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.dynamics.integrators import EULER, RK4
from swarmfield.engine.run import simulate
from swarmfield.laws.potentials import PotentialFamily
from swarmfield.registry import INTEGRATORS, POTENTIALS
from swarmfield.safety.saturation import saturate_norm
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbours import BruteForce, nearest_point


@pytest.mark.parametrize("name", ["gradient", "gaussian", "sinusoidal"])
@pytest.mark.parametrize("p", [1, 2, 3])
def test_family_derivative_is_the_derivative(name, p):
    """dV/dD against a central difference, 1e-7 relative; and the thesis's shape conditions 2.19-2.21."""
    fam = POTENTIALS.get(name)
    D = np.linspace(0.05, 6.0, 400)
    h = 1e-6 * np.maximum(D, 1)
    fd = (fam.value(D + h, p) - fam.value(D - h, p)) / (2 * h)
    np.testing.assert_allclose(fam.derivative(D, p), fd, rtol=1e-6, atol=1e-10)
    assert np.all(fam.derivative(D, p) < 0)  # Eq. 2.20
    assert fam.value(np.array([1e6]), p)[0] < 1e-5  # Eq. 2.21


def test_bounded_families_peak_at_one():
    for name in ("gaussian", "sinusoidal"):
        assert POTENTIALS.get(name).value(np.array([0.0]), 1)[0] == pytest.approx(1.0)  # Eq. 2.19


class Rational(PotentialFamily):
    """A user's family: V = 1 / (1 + D^p)."""

    def value(self, D, p):
        return 1.0 / (1.0 + D**p)

    def derivative(self, D, p):
        return -p * D ** (p - 1) / (1.0 + D**p) ** 2


@pytest.fixture
def rational_family():
    """``test_rational`` registered for one test, and removed after it whatever happens."""
    POTENTIALS.register("test_rational", Rational())
    yield
    POTENTIALS.unregister("test_rational")


def test_user_family_from_a_scenario_file(tmp_path, rational_family):
    """A registered family named in a file is the one the run uses: V_r = 1/(1 + D^p) at every sample."""
    import json

    import yaml

    data = json.loads(load_scenario("case1").model_dump_json())
    data["controller"]["repulsive"]["type"] = "test_rational"
    data["duration"] = 1.0
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    res = simulate(load_scenario(path))
    j = res.neighbour
    xj = np.take_along_axis(res.positions, j[..., None], axis=1)
    c = res.security_distance[None, :]
    D = (np.einsum("snk,snk->sn", res.positions - xj, res.positions - xj) - c**2) ** 2
    p = data["controller"]["repulsive"]["p"]
    np.testing.assert_allclose(res.V_r, 1.0 / (1.0 + D**p), rtol=1e-12)
    assert "test_rational" in POTENTIALS
    # a gaussian run differs: the family really was swapped
    other = simulate(load_scenario(path, ["controller.repulsive.type=gaussian"]))
    assert not np.allclose(other.V_r, res.V_r)


def test_plugins_from_entry_points(monkeypatch):
    """A family of another package, found through the ``swarmfield.potentials`` entry points."""
    from swarmfield import registry

    class EP:
        name = "test_plugin_family"

        def load(self):
            return Rational

    monkeypatch.setattr(registry, "entry_points", lambda group: [EP()] if group == "swarmfield.potentials" else [])
    monkeypatch.setattr(POTENTIALS, "_plugins_loaded", False)
    try:
        scn = load_scenario("case1", ["controller.repulsive.type=test_plugin_family", "duration=0.2"])
        assert scn.controller.repulsive.type == "test_plugin_family"
        assert isinstance(POTENTIALS.get("test_plugin_family"), Rational)
    finally:
        POTENTIALS.unregister("test_plugin_family")


def test_saturation_scales_the_whole_vector():
    """Eq. 2.40 (reading R4, docs/method.md): length u_max, direction kept; untouched below the bound."""
    u = np.array([[[30.0, -40.0, 0.0], [3.0, 4.0, 0.0], [1.0, 1.0, 1.0]]])
    bound = np.array([[10.0, 10.0, np.inf]])
    out, active = saturate_norm(u, bound)
    np.testing.assert_allclose(out[0, 0], [6.0, -8.0, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(out[0, 1:], u[0, 1:])
    np.testing.assert_array_equal(active, [[True, False, False]])


@pytest.mark.parametrize("method", [m for _, m in INTEGRATORS.items()], ids=INTEGRATORS.names())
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
    from swarmfield.metrics.distances import min_distance
    from swarmfield.metrics.summary import summary

    assert min_distance(res).distance is None
    assert summary(res).security_violation is False


def test_nearest_point_without_obstacles():
    assert np.all(nearest_point(np.zeros((2, 3, 3)), np.zeros((0, 3))) == -1)


def test_component_saturation_clips_each_component():
    from swarmfield.safety.saturation import saturate_component

    u = np.array([[[30.0, -4.0, 12.0], [3.0, 4.0, 0.0]]])
    out, active = saturate_component(u, np.array([[10.0, 10.0]]))
    np.testing.assert_array_equal(out[0, 0], [10.0, -4.0, 10.0])
    np.testing.assert_array_equal(out[0, 1], u[0, 1])
    np.testing.assert_array_equal(active, [[True, False]])


def test_readings_run_on_the_fused_path_and_a_user_saturation_on_the_reference():
    from swarmfield.engine.build import fused_applies
    from swarmfield.errors import ScenarioError
    from swarmfield.registry import SATURATIONS
    from swarmfield.safety.saturation import saturate_component

    for option in ("controller.chain_rule=printed", "controller.saturation=component"):
        scn = load_scenario("case1", [option, "duration=0.3"])
        assert fused_applies(scn)  # the numbers: tests/engine/test_fused.py, against the reference
        assert simulate(scn).scenario.controller.engine == "fused"
    SATURATIONS.register("test_box", lambda a, bound: saturate_component(a, bound))
    try:
        scn = load_scenario("case1", ["controller.saturation=test_box", "duration=0.1"])
        assert not fused_applies(scn)
        simulate(scn)
        with pytest.raises(ScenarioError, match="controller.engine"):
            simulate(
                load_scenario("case1", ["controller.saturation=test_box", "controller.engine=fused", "duration=0.1"])
            )
    finally:
        SATURATIONS.unregister("test_box")
    with pytest.raises(ScenarioError, match="controller.saturation"):
        load_scenario("case1", ["controller.saturation=box"])

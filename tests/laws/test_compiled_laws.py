"""The compiled neighbourhood laws (swarmfield.laws.kernels) against their numpy references, to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.loop import StepInput
from swarmfield.engine.run import simulate
from swarmfield.engine.sensed import SensingLoop
from swarmfield.laws.apf import GradientAPF
from swarmfield.laws.boids import Reynolds
from swarmfield.laws.flocking import OlfatiSaber
from swarmfield.laws.formation import FormationLaw
from swarmfield.laws.shapes import FormationPlan, FormationSchedule
from swarmfield.metrics.summary import summary
from swarmfield.registry import POTENTIALS
from swarmfield.scenario.load import load_scenario


def _apf(rep="sinusoidal", ob="gaussian", k_r=1.5, k_o=2.0, p=1, s=2):
    return GradientAPF(k=2.0, repulsive=POTENTIALS.get(rep), k_r=k_r, p=p, obstacle=POTENTIALS.get(ob), k_o=k_o, s=s)


LAWS = {
    "apf_sinusoidal": _apf(),
    "apf_gradient_p2": _apf("gradient", "gradient", p=2, s=1),
    "apf_gaussian_p3": _apf("gaussian", "sinusoidal", p=3),
    "apf_without_potentials": _apf("none", "none", k_r=0.0, k_o=0.0),
    "olfati_saber": OlfatiSaber(k=1.5, d=1.5),
    "olfati_saber_uneven": OlfatiSaber(k=0.5, d=2.5, ratio=1.5, epsilon=0.3, a=3.0, b=7.0, h=0.4, c2_alpha=0.7),
    "reynolds": Reynolds(k=1.0, separation=(20.0, 1.5), alignment=(1.0, 3.0), cohesion=(0.2, 2.5)),
    "formation": FormationLaw(base=_apf(), k_p=1.3, k_a=0.8, ratio=1.2),
}


def _state(B: int, N: int, seed: int):
    rng = np.random.default_rng(seed)
    side = 1.6 * N ** (1 / 3)  # about 1.6 m apart: inside every law's interaction ranges
    x = rng.uniform(0, side, (B, N, 3))
    x[0, 3] = x[0, 2] + [0.7, 0.7, 0.0]  # a pair on the security sphere of c = 0.7 sqrt(2) ... near it
    v = rng.normal(0, 2.0, (B, N, 3))
    return x, v


def _loop(law, N: int, compiled: bool, formation=None, obstacles=True):
    rng = np.random.default_rng(99)
    c = rng.uniform(0.5, 1.2, (1, N))
    return SensingLoop(
        law=law,
        neighbours=8,
        safety=None,
        security_distance=c,
        obstacle_clearance=np.full((1, N), 0.8),
        max_acceleration=np.full((1, N), 6.0),
        obstacles=np.array([[1.0, 2.0, 0.5], [4.0, 1.0, 3.0], [0.0, 0.0, 0.0]]) if obstacles else np.zeros((0, 3)),
        sensing_range=3.0,
        formation=formation,
        compiled=compiled,
    )


def _assert_close(got, want, rtol=1e-12):
    scale = max(float(np.abs(want).max()), 1.0)
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale)


@pytest.mark.parametrize("name", sorted(LAWS))
@pytest.mark.parametrize("N", [40, 700])  # all pairs, and the compiled cell list (above 512)
def test_each_compiled_law_equals_its_numpy_reference(name, N):
    law = LAWS[name]
    formation = None
    if isinstance(law, FormationLaw):
        rng = np.random.default_rng(3)
        slots = np.stack([rng.normal(0, 3.0, (N, 3)), np.full((N, 3), np.nan)])
        plan = FormationPlan(slots=slots, spacing=np.array([np.nan, 1.4]), tolerance=np.array([0.5, 0.5]))
        formation = FormationSchedule(plan)
    fast, ref = _loop(law, N, True, formation), _loop(law, N, False, formation)
    assert fast.kernel is not None and ref.kernel is None
    x, v = _state(1, N, N)
    for target_index in ([0], [1]) if formation is not None else ([0],):
        for vt in (np.array([[[1.0, -2.0, 0.5]]]), np.random.default_rng(5).normal(0, 1, (1, N, 3))):
            now = StepInput(t=0.0, v_target=vt, target_index=np.array(target_index))
            a, b = fast.evaluate(x, v, now), ref.evaluate(x, v, now)
            np.testing.assert_array_equal(a.neighbour, b.neighbour)
            np.testing.assert_array_equal(a.obstacle, b.obstacle)
            np.testing.assert_array_equal(a.active, b.active)
            _assert_close(a.law.acceleration, b.law.acceleration)
            _assert_close(a.applied, b.applied)


def test_a_user_family_has_no_compiled_form():
    from swarmfield.laws.potentials import Gaussian

    class Mine(Gaussian):
        pass

    POTENTIALS.register("test_compiled_mine", Mine())
    try:
        law = GradientAPF(k=1.0, repulsive=POTENTIALS.get("test_compiled_mine"), k_r=1.0, p=1,
                          obstacle=POTENTIALS.get("none"), k_o=0.0, s=1)  # fmt: skip
        assert law.compiled() is None and _loop(law, 10, True).kernel is None
    finally:
        POTENTIALS.unregister("test_compiled_mine")


@pytest.mark.parametrize(
    "scenario, law",
    [("dense_random", "reynolds"), ("dense_random", "olfati_saber"), ("dense_random", "gradient_apf"),
     ("formation_change", "formation")],
)  # fmt: skip
def test_runs_with_the_compiled_law_follow_the_reference(scenario, law):
    over = [f"controller.law={law}", "duration=0.3"]
    if scenario == "formation_change":
        over = [f"controller.law={law}", "duration=2.0"]
    fast = simulate(load_scenario(scenario, over))
    ref = simulate(load_scenario(scenario, [*over, "controller.engine=reference"]))
    np.testing.assert_array_equal(fast.neighbour, ref.neighbour)
    _assert_close(fast.positions, ref.positions, rtol=1e-10)
    _assert_close(fast.velocities, ref.velocities, rtol=1e-10)
    assert fast.scenario.controller.engine == "auto" and ref.scenario.controller.engine == "reference"


@pytest.mark.parametrize("law", ["gradient_apf", "reynolds"])
def test_a_large_swarm_kept_in_cell_order_follows_the_reference(law):
    over = [f"controller.law={law}", "swarm.formation.ring.count=1500", "swarm.formation.ring.radius=300",
            "duration=0.12", "controller.neighbours=6", "swarm.sensing_range=4.0"]  # fmt: skip
    scn = load_scenario("case1", over)
    fast, ref = simulate(scn), simulate(load_scenario("case1", [*over, "controller.engine=reference"]))
    np.testing.assert_array_equal(fast.neighbour, ref.neighbour)  # in agent order, whatever the internal one
    _assert_close(fast.positions, ref.positions, rtol=1e-10)
    _assert_close(fast.acceleration, ref.acceleration, rtol=1e-10)
    assert summary(fast).to_dict()["min_distance"] == pytest.approx(summary(ref).to_dict()["min_distance"], rel=1e-12)


def test_the_compiled_path_reorders_agents_and_says_so(monkeypatch):
    import swarmfield.engine.run as engine_run

    seen = []
    real = engine_run._reorder
    monkeypatch.setattr(engine_run, "_reorder", lambda run: (real(run), seen.append(run.ids is not None)))
    scn = load_scenario("case1", ["controller.law=reynolds", "swarm.formation.ring.count=1500",
                                  "swarm.formation.ring.radius=300", "duration=0.002"])  # fmt: skip
    simulate(scn)
    assert seen and all(seen)


@pytest.mark.parametrize(
    "law, form", [("thesis", "backup"), ("gradient_apf", "braking")]
)  # fmt: skip
def test_a_large_filtered_swarm_kept_in_cell_order_is_the_run_in_agent_order_bit_for_bit(monkeypatch, law, form):
    """Behind the in-place filter (and the jam rule's timers) the state is kept in cell order too;
    every recorded field and the summary are those of the same run kept in agent order (the agents'
    bounds and security distances differ, so that each must follow its agent)."""
    import swarmfield.engine.run as engine_run

    n = 1500
    own = {"swarm.security_distance": [1.0 + 0.2 * (i % 3) for i in range(n)],
           "swarm.max_acceleration": [10.0 - 2.0 * (i % 2) for i in range(n)]}  # fmt: skip

    over = [f"controller.law={law}", "controller.safety=cbf", f"controller.cbf.form={form}",
            "swarm.formation.random.count=1500", "swarm.formation.random.size=[110, 110, 0]",
            "duration=0.6", "controller.cbf.jam.after=0.1", "controller.cbf.jam.hold=0.2"]  # fmt: skip
    seen = []
    real = engine_run._reorder
    monkeypatch.setattr(engine_run, "_reorder", lambda run: (real(run), seen.append(run.ids is not None)))
    fast = simulate(load_scenario("dense_random", over, values=own))
    assert seen and all(seen)  # it was kept in cell order
    monkeypatch.setattr(engine_run, "_reorder", lambda run: None)
    plain = simulate(load_scenario("dense_random", over, values=own))
    for name in ("positions", "velocities", "acceleration", "neighbour", "filtered", "infeasible", "jammed"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(plain, name), err_msg=name)
    assert fast.filtered.any()  # the filter did act
    assert summary(fast).to_dict() == summary(plain).to_dict()


@pytest.mark.parametrize("safety", ["none", "cbf"])
def test_a_large_formation_kept_in_cell_order_is_the_run_in_agent_order_bit_for_bit(monkeypatch, safety):
    """The formation law's slots follow their agents into cell order (two slot shapes in turn)."""
    import swarmfield.engine.run as engine_run

    values = {
        "swarm.formation.random.count": 600,
        "swarm.formation.random.size": [300, 300, 0],
        "duration": 1.5,
        "controller.safety": safety,
        "commands": [  # two shapes, no waypoint (a waypoint's v* is per agent, kept in agent order)
            {"at": 0, "velocity": [3, 0, 0], "formation": {"lattice": {"shape": [30, 20], "spacing": 6.0},
                                                          "assign": "index", "tolerance": 0.5}},
            {"at": 0.7, "formation": {"ring": {"radius": 600.0}, "assign": "index", "tolerance": 0.5}},
        ],
    }  # fmt: skip
    seen = []
    real = engine_run._reorder
    monkeypatch.setattr(engine_run, "_reorder", lambda run: (real(run), seen.append(run.ids is not None)))
    fast = simulate(load_scenario("formation_change", values=values))
    assert seen and all(seen)
    monkeypatch.setattr(engine_run, "_reorder", lambda run: None)
    plain = simulate(load_scenario("formation_change", values=values))
    for name in ("positions", "velocities", "acceleration", "neighbour", "target_index"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(plain, name), err_msg=name)
    assert set(np.unique(fast.target_index)) == {0, 1}  # both shapes were flown
    assert summary(fast).to_dict() == summary(plain).to_dict()

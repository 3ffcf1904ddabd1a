"""The compiled path equals the reference path (numpy, brute force) to 1e-12 relative."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import batch_and_each_alone, random_state
from swarmfield.engine.build import make_law
from swarmfield.engine.fused import FusedThesisLoop
from swarmfield.engine.loop import ClosedLoop, StepInput
from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbours import BruteForce

RTOL = 1e-12


def _scenario(potential, obstacle, n_obstacles=3):
    obstacles = "[" + ", ".join(f"{{position: [{2 * i - 2}, {i % 2}, 0.5]}}" for i in range(n_obstacles)) + "]"
    return load_scenario(
        "case1",
        [
            f"controller.repulsive.type={potential}",
            "controller.repulsive.p=2",
            f"controller.obstacle={{type: {obstacle}, gain: 1.5, p: 1}}",
            f"obstacles={obstacles}",
        ],
    )


@pytest.mark.parametrize("n", [2, 5, 40, 300])
@pytest.mark.parametrize(
    "potential,obstacle",
    [("gradient", "sinusoidal"), ("gaussian", "gaussian"), ("sinusoidal", "gradient"), ("none", "sinusoidal")],
)
def test_one_evaluation_matches_reference(n, potential, obstacle):
    rng = np.random.default_rng(n)
    B = 3
    x, v = random_state(rng, B, n, spread=2.0 * n ** (1 / 3) + 3)
    c = rng.uniform(0.5, 1.4, (B, n))
    b = rng.uniform(0.5, 1.4, (B, n))
    bound = np.where(rng.random((B, n)) < 0.2, np.inf, rng.uniform(2, 20, (B, n)))
    scn = _scenario(potential, obstacle)
    obstacles = np.array([o.position for o in scn.obstacles])
    law = make_law(scn)
    ref = ClosedLoop(law, BruteForce(), c, b, bound, obstacles)
    fused = FusedThesisLoop(law, c, b, bound, obstacles)
    vt = rng.normal(0, 3, (B, 1, 3))
    now = StepInput(t=0.0, v_target=vt, target_index=np.zeros(B, dtype=np.int64))
    er, ef = ref.evaluate(x, v, now), fused.evaluate(x, v, now)
    np.testing.assert_array_equal(er.neighbour, ef.neighbour)
    np.testing.assert_array_equal(er.obstacle, ef.obstacle)
    np.testing.assert_array_equal(er.active, ef.active)
    scale = np.abs(er.applied).max()
    assert np.abs(er.applied - ef.applied).max() <= RTOL * scale
    for key in ("V", "V_r", "V_o", "dV_r", "dV_o"):
        a, f = getattr(er.law, key), getattr(ef.law, key)
        assert np.all(np.abs(a - f) <= RTOL * (np.abs(a) + 1e-300)), key


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_trajectories_match_reference(integrator):
    """Whole runs with obstacles and per-agent parameters, reference against fused."""
    rng = np.random.default_rng(11)
    x, v = random_state(rng, 1, 12, spread=6.0)
    overrides = [
        "swarm.formation=null",
        f"swarm.positions={x[0].tolist()}",
        f"swarm.velocities={v[0].tolist()}",
        f"swarm.security_distance={rng.uniform(0.7, 1.2, 12).tolist()}",
        f"swarm.obstacle_clearance={rng.uniform(0.5, 1.0, 12).tolist()}",
        f"swarm.max_acceleration={rng.uniform(5, 15, 12).tolist()}",
        "controller.obstacle={type: sinusoidal, gain: 2.0, p: 2}",
        "obstacles=[{position: [0, 0, 0]}, {position: [3, -2, 1]}]",
        "duration=2.0",
        f"integrator={integrator}",
    ]
    ref = simulate(load_scenario("case1", [*overrides, "controller.engine=reference"]))
    fus = simulate(load_scenario("case1", [*overrides, "controller.engine=fused"]))
    np.testing.assert_array_equal(ref.neighbour, fus.neighbour)
    scale = np.abs(ref.positions).max()
    assert np.abs(ref.positions - fus.positions).max() <= RTOL * scale
    assert np.abs(ref.velocities - fus.velocities).max() <= RTOL * np.abs(ref.velocities).max()


def test_auto_engine_falls_back_for_a_user_family():
    from swarmfield.engine.build import fused_applies
    from swarmfield.errors import ScenarioError
    from swarmfield.laws.potentials import PotentialFamily
    from swarmfield.registry import POTENTIALS

    class InverseSquare(PotentialFamily):
        def value(self, D, p):
            return 1.0 / (1.0 + D**p)

        def derivative(self, D, p):
            return -p * D ** (p - 1) / (1.0 + D**p) ** 2

    POTENTIALS.register("test_inverse_square", InverseSquare())
    try:
        scn = load_scenario("case1", ["controller.repulsive.type=test_inverse_square", "duration=0.5"])
        assert not fused_applies(scn)
        res = simulate(scn)  # runs on the reference path
        assert res.V_r.max() > 0
        with pytest.raises(ScenarioError, match="controller.engine"):
            simulate(
                load_scenario("case1", ["controller.repulsive.type=test_inverse_square", "controller.engine=fused"])
            )
    finally:
        POTENTIALS.unregister("test_inverse_square")


@pytest.mark.heavy
def test_large_swarm_path_matches_reference():
    """From 1,000 agents ``engine: auto`` uses the compiled law with cell-list neighbours: same run."""
    rng = np.random.default_rng(5)
    n = 1200
    x = rng.uniform(0, 9.0 * n ** (1 / 3), (n, 3))
    v = np.c_[np.full(n, 5.0), np.zeros(n), np.zeros(n)] + rng.normal(0, 1, (n, 3))
    overrides = [
        "swarm.formation=null",
        f"swarm.positions={x.tolist()}",
        f"swarm.velocities={v.tolist()}",
        "duration=0.05",
        "swarm.sensing_range=6.0",
        "obstacles=[{position: [10, 10, 10]}]",
        "controller.obstacle={type: gaussian, gain: 1.0, p: 1}",
        f"swarm.security_distance={rng.uniform(0.8, 1.5, n).tolist()}",
        f"swarm.obstacle_clearance={rng.uniform(0.5, 2.0, n).tolist()}",
        f"swarm.max_acceleration={rng.uniform(2.0, 12.0, n).tolist()}",
    ]
    from swarmfield.engine.build import make_loop
    from swarmfield.engine.fused import FusedCellLoop

    scn = load_scenario("case1", overrides)
    ones = np.ones((1, n))
    assert isinstance(
        make_loop(
            scn, security_distance=ones, obstacle_clearance=ones, max_acceleration=ones, obstacles=np.zeros((1, 3))
        ),
        FusedCellLoop,
    )
    fus = simulate(scn)
    ref = simulate(load_scenario("case1", [*overrides, "controller.engine=reference"]))
    np.testing.assert_array_equal(ref.neighbour, fus.neighbour)
    assert np.abs(ref.positions - fus.positions).max() <= RTOL * np.abs(ref.positions).max()
    assert np.abs(ref.V - fus.V).max() <= RTOL * np.abs(ref.V).max()


@pytest.mark.parametrize("integrator, per_agent", [("rk4", False), ("rk4", True), ("euler", False)])
def test_a_large_swarms_fused_stages_equal_the_stage_by_stage_step_bit_for_bit(integrator, per_agent):
    """The cell-list loop's step (each stage's law, its share of the step and the next stage's
    state in one pass) against the integrator's own stage-by-stage step over the same loop."""
    from swarmfield.engine.fused import FusedCellLoop
    from swarmfield.engine.loop import closed_loop_rhs
    from swarmfield.registry import INTEGRATORS

    rng = np.random.default_rng(11)
    B, n = 2, 1500
    x = rng.uniform(0, 4.0 * n ** (1 / 3), (B, n, 3))
    v = np.array([5.0, 0.0, 0.0]) + rng.normal(0, 1, (B, n, 3))
    scn = load_scenario("case1", ["controller.obstacle={type: gaussian, gain: 1.0, p: 1}"])
    loop = FusedCellLoop(
        make_law(scn), rng.uniform(0.8, 1.5, (B, n)), np.ones((B, n)), rng.uniform(2.0, 12.0, (B, n)),
        np.array([[10.0, 10.0, 10.0]]), sensing_range=6.0,
    )  # fmt: skip
    vt = rng.normal(0, 1, (B, n, 3)) if per_agent else np.array([[[-5.0, -1.0, 0.0]]] * B)
    now = StepInput(t=0.0, v_target=vt, target_index=np.zeros(B, dtype=np.int64))
    method = INTEGRATORS.get(integrator, "integrator")
    y = np.stack([x, v])
    for _ in range(3):
        applied = loop.evaluate(y[0], y[1], now).applied
        fused = loop.advance(method, y, 1e-3, now, applied)
        staged = method.step(closed_loop_rhs(loop, now), 0.0, y, 1e-3, f0=np.stack([y[1], applied]))
        np.testing.assert_array_equal(fused, staged)
        y = fused


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("case1", ["duration=1.3"]),
        ("obstacles", ["duration=0.7"]),
        ("case1", ["duration=0.4", "integrator=euler", "controller.repulsive.type=gradient"]),
        ("case1", ["duration=0.3", "swarm.max_acceleration=1e300", "controller.repulsive.type=gaussian"]),
    ],
)
def test_blocks_of_compiled_steps_equal_step_by_step_bit_for_bit(monkeypatch, name, overrides):
    import swarmfield.engine.run as engine_run

    scn = load_scenario(name, overrides)
    blocks = simulate(scn)
    assert engine_run._in_blocks(engine_run._build(scn, None, None, None, None))
    monkeypatch.setattr(engine_run, "_in_blocks", lambda run: False)
    steps = simulate(scn)
    for field in ("positions", "velocities", "acceleration", "desired_acceleration", "V", "neighbour", "saturated"):
        np.testing.assert_array_equal(getattr(blocks, field), getattr(steps, field), err_msg=field)
    assert summary(blocks).to_dict() == summary(steps).to_dict()


def test_a_batch_in_blocks_equals_each_swarm_alone():
    scn = load_scenario("case1", ["duration=2.0"])
    batch, online, alones = batch_and_each_alone(scn, np.random.default_rng(4).uniform(0.7, 1.3, 5))
    for b, alone in enumerate(alones):
        np.testing.assert_array_equal(batch[b].positions, alone.positions)
        np.testing.assert_array_equal(batch[b].acceleration, alone.acceleration)
        # on the fly the same metrics, up to the order of their sums
        whole, fly = summary(alone).to_dict(), online[b].online.to_dict()
        assert fly["min_distance"] == whole["min_distance"] and fly["convergence_time"] == whole["convergence_time"]
        np.testing.assert_allclose(fly["control_effort"], whole["control_effort"], rtol=1e-12)


@pytest.mark.parametrize("search", ["brute_force", "cell_list"])
def test_per_group_targets_run_fused_and_equal_the_reference(search):
    over = ["duration=0.2", f"controller.neighbour_search={search}"]
    fus = simulate(load_scenario("head_on", over))
    ref = simulate(load_scenario("head_on", [*over, "controller.engine=reference"]))
    assert fus.scenario.controller.engine == "fused"
    np.testing.assert_array_equal(fus.neighbour, ref.neighbour)
    scale = float(np.abs(ref.acceleration).max())
    np.testing.assert_allclose(fus.acceleration, ref.acceleration, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(fus.positions, ref.positions, rtol=1e-12, atol=1e-12)
    assert summary(fus).to_dict()["convergence_time"] == summary(ref).to_dict()["convergence_time"]


@pytest.mark.parametrize(
    "overrides",
    [
        ["controller.chain_rule=printed"],
        ["controller.saturation=component"],
        ["controller.chain_rule=printed", "controller.saturation=component", "controller.repulsive.type=gradient"],
    ],
)
def test_the_readings_of_the_text_run_fused_and_equal_the_reference(overrides):
    over = ["duration=2.0", "swarm.formation.ring.radius=6.5", *overrides]  # close enough to enter the sphere
    fus = simulate(load_scenario("case1", over))
    ref = simulate(load_scenario("case1", [*over, "controller.engine=reference"]))
    assert fus.scenario.controller.engine == "fused"
    np.testing.assert_array_equal(fus.neighbour, ref.neighbour)
    np.testing.assert_array_equal(fus.saturated, ref.saturated)
    scale = float(np.abs(ref.acceleration).max())
    np.testing.assert_allclose(fus.acceleration, ref.acceleration, rtol=1e-12, atol=1e-11 * scale)
    np.testing.assert_allclose(fus.positions, ref.positions, rtol=1e-12, atol=1e-11)

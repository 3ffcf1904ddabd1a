"""The compiled ORCA (laws.orca_kernels) held to RVO2 itself: pyrvo in 2-D, rvo23d (RVO2-3D) in 3-D.

Both libraries compute in single precision; the kernels run in the precision of their arrays, so
with float32 arrays they must give RVO2's own answers. Tolerance: 1e-9 of the agent's new speed
(max(|v_ref|, 1e-6)), for every agent of every scene; in practice the answers are identical.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.engine.run import simulate
from swarmfield.laws.orca import ORCA, ORCAParams, new_velocities
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario, parse_scenario
from swarmfield.sensing.neighbourhood import k_nearest

TOLERANCE = 1e-9

#: (name, half-width of the box the agents start in, m): sparse scenes, and dense ones where agents
#: overlap and the program is infeasible for many (the fallback's velocity).
SCENES = [("sparse", 20.0), ("crowded", 5.0), ("dense", 2.0)]


def _f32(a):
    """Values a float32 holds exactly: both sides then start from the same numbers."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def _scene(seed: int, half: float, dim: int):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(20, 70))
    vmax = float(_f32(rng.uniform(0.5, 3.0)))
    x = np.zeros((1, N, 3))
    v = np.zeros((1, N, 3))
    p = np.zeros((1, N, 3))
    x[0, :, :dim] = rng.uniform(-half, half, (N, dim))
    v[0, :, :dim] = rng.uniform(-vmax, vmax, (N, dim))
    p[0, :, :dim] = rng.uniform(-2 * vmax, 2 * vmax, (N, dim))
    r = rng.uniform(0.3, 1.0, (1, N))
    K = int(rng.integers(1, 12))
    P = ORCAParams(
        time_horizon=float(_f32(rng.uniform(0.5, 5.0))),
        neighbour_distance=float(_f32(rng.uniform(2.0, 15.0))),
        max_speed=vmax,
        tau=float(_f32(0.1)),
    )
    return _f32(x), _f32(v), _f32(p), _f32(r), K, P


def _ours(x, v, p, r, K, P, dim):
    # the law's neighbours: the k nearest (the cell list's answers), filtered by neighbour_distance in the kernel
    idx = k_nearest(x, K)
    new, fell = new_velocities(x, v, p, idx, r, r, np.zeros((0, 3)), P, dim, dtype=np.float32, fallback=True)
    return new[0].astype(np.float64), fell[0]


def _assert_same(ours, want):
    scale = np.maximum(np.linalg.norm(want, axis=1), 1e-6)
    err = np.max(np.abs(ours - want), axis=1) / scale
    assert err.max() <= TOLERANCE, f"agent {int(np.argmax(err))}: relative error {err.max():.3g}"


@pytest.mark.parametrize("kind,half", SCENES)
def test_2d_new_velocities_are_pyrvos(kind, half):
    pyrvo = pytest.importorskip("pyrvo")
    fallbacks = 0
    for seed in range(12):
        x, v, p, r, K, P = _scene(seed, half, 2)
        N = x.shape[1]
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(P.tau)
        for i in range(N):
            sim.add_agent(
                (x[0, i, 0], x[0, i, 1]), P.neighbour_distance, K, P.time_horizon, P.time_horizon_obstacles,
                r[0, i], P.max_speed,
            )  # fmt: skip
            sim.set_agent_velocity(i, (v[0, i, 0], v[0, i, 1]))
            sim.set_agent_pref_velocity(i, (p[0, i, 0], p[0, i, 1]))
        sim.do_step()
        want = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(N)])
        ours, fell = _ours(x, v, p, r, K, P, 2)
        assert np.all(ours[:, 2] == 0.0)
        _assert_same(ours[:, :2], want)
        fallbacks += int(fell.sum())
    if kind == "dense":  # the scenes reach the fallback program (linearProgram3)
        assert fallbacks > 20


@pytest.mark.parametrize("kind,half", SCENES)
def test_3d_new_velocities_are_rvo23ds(kind, half):
    rvo23d = pytest.importorskip("rvo23d")
    fallbacks = 0
    for seed in range(12):
        x, v, p, r, K, P = _scene(seed, half, 3)
        N = x.shape[1]
        sim = rvo23d.PyRVOSimulator(P.tau, P.neighbour_distance, K, P.time_horizon, 0.5, P.max_speed)
        for i in range(N):
            sim.addAgent(
                tuple(x[0, i]), P.neighbour_distance, K, P.time_horizon, float(r[0, i]), P.max_speed, tuple(v[0, i])
            )
            sim.setAgentPrefVelocity(i, tuple(p[0, i]))
        sim.doStep()
        want = np.array([sim.getAgentVelocity(i) for i in range(N)])
        ours, fell = _ours(x, v, p, r, K, P, 3)
        _assert_same(ours, want)
        fallbacks += int(fell.sum())
    if kind == "dense":  # the scenes reach the fallback program (linearProgram4)
        assert fallbacks > 20


def test_double_precision_agrees_with_single_on_sparse_scenes():
    # the law runs the same arithmetic in float64: away from the programs' branch points the two
    # precisions agree to float32's rounding
    x, v, p, r, K, P = _scene(3, 20.0, 2)
    idx = k_nearest(x, K)
    none = np.zeros((0, 3))
    single = new_velocities(x, v, p, idx, r, r, none, P, 2, dtype=np.float32).astype(np.float64)
    double = new_velocities(x, v, p, idx, r, r, none, P, 2)
    np.testing.assert_allclose(double, single, rtol=0, atol=1e-5 * P.max_speed)


HEAD_ON_3D = {f"swarm.formation.groups.{g}.lattice.shape": [5, 5, 4] for g in (0, 1)}


@pytest.mark.parametrize("safety", ["none", "cbf"])
def test_a_three_dimensional_scenario_runs_with_orca(safety):
    values = {**HEAD_ON_3D, "controller.law": "orca", "controller.safety": safety}
    res = simulate(load_scenario("head_on", values=values))
    s = summary(res)
    assert np.isfinite(res.positions).all()
    assert np.ptp(res.positions[-1, :, 2]) > 9.0  # still in 3-D: the lattices' 9 m of height and more
    if safety == "none":
        assert s.min_distance > 0.8  # c = 1 m: the law alone (a lag tau behind its plan) keeps 0.84 m
        # every agent crossed: group 0 started at x = -40 m, group 1 at +40 m
        assert np.all(res.positions[-1, :100, 0] > 0.0) and np.all(res.positions[-1, 100:, 0] < 0.0)
    else:
        assert not s.security_violation  # the filter keeps c


def _count_solves(monkeypatch, overrides):
    calls = []
    orig = ORCA._accelerations

    def counted(self, *a):
        calls.append(1)
        return orig(self, *a)

    monkeypatch.setattr(ORCA, "_accelerations", counted)
    simulate(load_scenario("head_on", ["controller.law=orca", "duration=0.1", *overrides]))
    return len(calls)


def test_orca_solves_once_per_step_unless_told_to_resolve_per_stage(monkeypatch):
    # head_on: RK4, dt = 0.01 s, 10 steps; one more evaluation samples the end state
    assert _count_solves(monkeypatch, []) == 11
    assert _count_solves(monkeypatch, ["controller.params={hold_velocity: false}"]) == 10 * 4 + 1


def test_compiled_orca_and_pyrvo_runs_agree():
    pytest.importorskip("pyrvo")
    runs = [
        simulate(load_scenario("head_on", [f"controller.law={law}", "duration=8.0"])) for law in ("orca", "orca_pyrvo")
    ]
    a, b = (summary(r) for r in runs)
    # the same programs, in double against single precision
    assert a.min_distance == pytest.approx(b.min_distance, rel=1e-4)
    np.testing.assert_allclose(runs[0].positions[-1], runs[1].positions[-1], atol=1e-3)


@pytest.mark.parametrize("z", [0.0, 2.0])
def test_orca_steers_round_a_point_obstacle(z):
    # one agent flying straight at a point obstacle (b = 2 m), in the plane and off it (3-D)
    data = {
        "name": "one",
        "duration": 8.0,
        "dt": 0.01,
        "integrator": "euler",
        "swarm": {
            "formation": {"groups": [{"lattice": {"shape": [1, 1], "spacing": 1.0, "center": [-10, 0, z]}}]},
            "obstacle_clearance": 2.0,
            "max_acceleration": 50.0,
        },
        "controller": {"law": "orca", "k": 1.0, "params": {"max_speed": 3.0}},
        "obstacles": [{"position": [0.0, 0.05, z]}],
        "targets": [{"velocity": [2.0, 0.0, 0.0]}],
    }
    res = simulate(parse_scenario(data))
    d = np.linalg.norm(res.positions[:, 0] - np.array([0.0, 0.05, z]), axis=1)
    assert d.min() > 2.0 * 0.97  # kept its clearance, to the lag of tau
    assert res.positions[-1, 0, 0] > 2.0  # and went past it


def test_orca_needs_no_pyrvo(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyrvo", None)  # as if not installed
    res = simulate(load_scenario("head_on", ["controller.law=orca", "duration=0.2"]))
    assert np.isfinite(res.positions).all() and res.positions.shape[1] == 200

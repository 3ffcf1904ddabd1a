"""Fuzz: the compiled ORCA's one-step velocities are RVO2's (pyrvo, 2-D) and RVO2-3D's (rvo23d, 3-D).

Scenes drawn over swarm size, box size (sparse to overlapping), speeds, radii, horizons, the
neighbour count and range; in float32 both sides compute the same arithmetic, held to 1e-9 of each
agent's new speed (tests/laws/test_orca_compiled.py says why).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmfield.laws.orca import ORCAParams, new_velocities
from swarmfield.sensing.neighbourhood import k_nearest

scenes = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**32 - 1),
        "n": st.integers(2, 40),
        "half": st.floats(0.5, 30.0),
        "vmax": st.floats(0.1, 10.0),
        "radius": st.floats(0.05, 2.0),
        "horizon": st.floats(0.1, 10.0),
        "time_step": st.floats(0.01, 0.5),
        "k": st.integers(1, 12),
        "range": st.floats(0.5, 40.0),
    }
)


def _draw(s: dict, dim: int):
    rng = np.random.default_rng(s["seed"])
    f32 = lambda a: np.asarray(a, dtype=np.float32).astype(np.float64)  # noqa: E731
    N, vmax = s["n"], float(f32(s["vmax"]))
    x, v, p = (np.zeros((1, N, 3)) for _ in range(3))
    x[0, :, :dim] = rng.uniform(-s["half"], s["half"], (N, dim))
    v[0, :, :dim] = rng.uniform(-vmax, vmax, (N, dim))
    p[0, :, :dim] = rng.uniform(-2 * vmax, 2 * vmax, (N, dim))
    r = rng.uniform(0.2, 1.0, (1, N)) * s["radius"]
    P = ORCAParams(
        time_horizon=float(f32(s["horizon"])),
        neighbour_distance=float(f32(s["range"])),
        max_speed=vmax,
        tau=float(f32(s["time_step"])),
    )
    return f32(x), f32(v), f32(p), f32(r), P


def _check(ours, want):
    scale = np.maximum(np.linalg.norm(want, axis=1), 1e-6)
    err = np.max(np.abs(ours - want), axis=1) / scale
    assert err.max() <= 1e-9, f"agent {int(np.argmax(err))}: relative error {err.max():.3g}"


@given(scenes)
def test_fuzz_2d_is_pyrvo(s):
    pyrvo = pytest.importorskip("pyrvo")
    x, v, p, r, P = _draw(s, 2)
    N, K = x.shape[1], s["k"]
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(P.tau)
    for i in range(N):
        sim.add_agent((x[0, i, 0], x[0, i, 1]), P.neighbour_distance, K, P.time_horizon, 1.0, r[0, i], P.max_speed)
        sim.set_agent_velocity(i, (v[0, i, 0], v[0, i, 1]))
        sim.set_agent_pref_velocity(i, (p[0, i, 0], p[0, i, 1]))
    sim.do_step()
    want = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(N)])
    ours = new_velocities(x, v, p, k_nearest(x, K), r, r, np.zeros((0, 3)), P, 2, dtype=np.float32)[0, :, :2]
    _check(ours.astype(np.float64), want)


@given(scenes)
def test_fuzz_3d_is_rvo23d(s):
    rvo23d = pytest.importorskip("rvo23d")
    x, v, p, r, P = _draw(s, 3)
    N, K = x.shape[1], s["k"]
    sim = rvo23d.PyRVOSimulator(P.tau, P.neighbour_distance, K, P.time_horizon, 0.5, P.max_speed)
    for i in range(N):
        sim.addAgent(
            tuple(x[0, i]), P.neighbour_distance, K, P.time_horizon, float(r[0, i]), P.max_speed, tuple(v[0, i])
        )
        sim.setAgentPrefVelocity(i, tuple(p[0, i]))
    sim.doStep()
    want = np.array([sim.getAgentVelocity(i) for i in range(N)])
    ours = new_velocities(x, v, p, k_nearest(x, K), r, r, np.zeros((0, 3)), P, 3, dtype=np.float32)[0]
    _check(ours.astype(np.float64), want)

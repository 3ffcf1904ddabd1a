"""The geometry of docs/method.md's readings study (benchmarks/readings_study.py): under Eq. 2.40
each agent keeps to its ray in the frame moving at v*, and braking at u_max/m along the rays from
t = 0 is what the simulator does with a law that stays saturated."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from readings_study import braking_distance  # noqa: E402

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.metrics.distances import min_distance  # noqa: E402
from swarmfield.reproduction.chapter2 import case1_scenario  # noqa: E402


@pytest.mark.parametrize("r", [7.4, 8.0])
def test_braking_along_the_rays_is_the_saturated_law(r):
    """Q-guidance at k = 1000 s^-1 is saturated until within 0.01 m/s of v*: its least distance is
    the braking model's, to the model's time grid and that last 0.01 m/s (2 mm)."""
    res = simulate(case1_scenario("none", {"controller.k": 1000.0, "swarm.formation.ring.radius": r}))
    assert min_distance(res).distance == pytest.approx(braking_distance(r), abs=2e-3)


def test_under_eq_2_40_every_agent_keeps_to_its_ray_and_component_wise_it_does_not():
    for saturation, most in (("norm", 1e-9), ("component", None)):
        res = simulate(case1_scenario("gaussian", {"controller.saturation": saturation, "duration": 2.0}))
        vstar = np.array([-5.0, -1.0, 0.0])
        y = res.positions - vstar * res.t[:, None, None]
        u = res.velocities[0] - vstar
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rel = y - y[0]
        off = np.linalg.norm(rel - np.einsum("snk,nk->sn", rel, u)[..., None] * u, axis=-1).max()
        assert off < most if most else off > 0.5, (saturation, off)

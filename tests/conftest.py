"""Shared helpers for the tests."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield import load_scenario, simulate


@pytest.fixture(scope="session")
def case1_runs():
    """Case I at r = 8 m for the three potentials, RK4, dt = 1 ms (shared: they are slow-ish)."""
    return {
        pot: simulate(load_scenario("case1", [f"controller.repulsive.type={pot}"]))
        for pot in ("gradient", "gaussian", "sinusoidal")
    }


def random_state(rng: np.random.Generator, B: int, N: int, spread: float = 10.0):
    """Random positions (B, N, 3) with all pairs at least 1.5 m apart, and velocities."""
    x = np.empty((B, N, 3))
    for b in range(B):
        pts: list[np.ndarray] = []
        while len(pts) < N:
            p = rng.uniform(-spread, spread, 3)
            if all(np.linalg.norm(p - q) > 1.5 for q in pts):
                pts.append(p)
        x[b] = pts
    v = rng.normal(0.0, 5.0, (B, N, 3))
    return x, v

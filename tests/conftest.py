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

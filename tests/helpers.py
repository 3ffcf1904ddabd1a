"""Helpers shared by the tests (import as ``from helpers import ...``)."""

from __future__ import annotations

import numpy as np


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

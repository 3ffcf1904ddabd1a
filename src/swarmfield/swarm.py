"""Turn a scenario's swarm section into arrays: initial state and parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario import Ring, Scenario

__all__ = ["SwarmArrays", "build_swarm", "ring_formation"]


@dataclass(frozen=True)
class SwarmArrays:
    """Initial state and per-agent parameters of one swarm of N agents.

    Attributes
    ----------
    positions, velocities : (N, 3) float64, m and m/s
    mass : (N,) kg
    security_distance : (N,) c_i, m
    obstacle_clearance : (N,) b_i, m
    max_acceleration : (N,) u_max/m_i, m/s^2; ``inf`` where unbounded
    """

    positions: np.ndarray
    velocities: np.ndarray
    mass: np.ndarray
    security_distance: np.ndarray
    obstacle_clearance: np.ndarray
    max_acceleration: np.ndarray

    @property
    def n(self) -> int:
        return len(self.positions)


def ring_formation(ring: Ring) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the thesis's ring (Sec. 2.4).

    x_i = r cos(i theta), y_i = r sin(i theta), z_i = 0, theta = 2 pi / N,
    i = 1..N; each agent flies at ``speed`` toward the centre.
    Returns two (N, 3) arrays.
    """
    i = np.arange(1, ring.count + 1)
    angle = 2.0 * np.pi * i / ring.count
    unit = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    return ring.radius * unit, -ring.speed * unit


def _per_agent(value, n: int, default: float | None = None) -> np.ndarray:
    if value is None:
        value = default
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()


def build_swarm(scn: Scenario) -> SwarmArrays:
    """The arrays of ``scn.swarm`` (see :class:`SwarmArrays`)."""
    sw = scn.swarm
    if sw.formation is not None:
        positions, velocities = ring_formation(sw.formation.ring)
    else:
        positions = np.array(sw.positions, dtype=np.float64).reshape(-1, 3)
        velocities = np.array(sw.velocities, dtype=np.float64).reshape(-1, 3)
    n = len(positions)
    c = _per_agent(sw.security_distance, n)
    return SwarmArrays(
        positions=positions,
        velocities=velocities,
        mass=_per_agent(sw.mass, n),
        security_distance=c,
        obstacle_clearance=c.copy() if sw.obstacle_clearance is None else _per_agent(sw.obstacle_clearance, n),
        max_acceleration=_per_agent(sw.max_acceleration, n, default=np.inf),
    )

"""Wind: a constant field plus seeded gusts, carrying every vehicle.

``wind: {velocity: [wx, wy, wz], gusts: {intensity: [su, sv, sw], time_constant: [tu, tv, tw]}}``

A vehicle's ground velocity is its air velocity plus the wind at it,
w = w0 + g. Each agent has its own gust g (3,), each axis a first-order
Gauss-Markov process, the shaping filter of Dryden's longitudinal spectrum
(time constant L / V for a turbulence scale L flown through at air speed
V), of standard deviation sigma and time constant tau:

    dg = -g / tau dt + sigma sqrt(2 / tau) dW,

sampled exactly at the steps, g_{n+1} = phi g_n + sigma sqrt(1 - phi^2) xi_n
with phi = exp(-dt / tau) and xi_n standard normal from the run's one
generator, g_0 from the stationary law N(0, sigma^2). Gusts are constant
within a step; their change at a step boundary is added to the ground
velocity (the air mass carries the vehicle; the vehicle's own dynamics then
respond, :mod:`swarmfield.dynamics.vehicles`). Agents' gusts are independent (no
spatial correlation: the hardest case for separation). "Dryden-like", not
Dryden: the lateral and vertical Dryden filters are of second order.

What a constant wind does depends on the vehicle: a point mass without drag
and a multirotor whose velocity loop tracks ground speed do not feel it; a
fixed wing's air speed, turn and climb limits apply to v - w, so its ground
track drifts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WindField", "make_wind"]


@dataclass
class WindField:
    """The wind now, and its step. ``gust`` (B, N, 3) is None without gusts."""

    constant: np.ndarray
    sigma: np.ndarray
    phi: np.ndarray
    gust: np.ndarray | None
    #: Where the agents are kept in another order, the agent at each place (None: agent order).
    #: The draws are made in agent order and follow the agents, so the order changes no number.
    ids: np.ndarray | None = None

    def permute(self, perm: np.ndarray) -> None:
        """Reorder like the state: new place k holds the agent of old place perm[k]."""
        if self.gust is not None:
            self.gust = np.ascontiguousarray(self.gust[:, perm])
        self.ids = perm if self.ids is None else self.ids[perm]

    def now(self) -> np.ndarray:
        """w at every agent, m/s: (3,) without gusts, else (B, N, 3)."""
        return self.constant if self.gust is None else self.constant + self.gust

    def step(self, rng: np.random.Generator) -> np.ndarray | None:
        """Advance the gusts by one step; return their change (B, N, 3), or None without gusts."""
        if self.gust is None:
            return None
        xi = rng.standard_normal(self.gust.shape)
        if self.ids is not None:
            xi = xi[:, self.ids]
        new = self.phi * self.gust + self.sigma * np.sqrt(1.0 - self.phi**2) * xi
        change = new - self.gust
        self.gust = new
        return change


def make_wind(spec, B: int, N: int, dt: float, rng: np.random.Generator) -> WindField:
    """The field of a ``wind`` spec for B swarms of N agents (gusts drawn from ``rng``)."""
    constant = np.asarray(spec.velocity, dtype=np.float64)
    if spec.gusts is None:
        return WindField(constant, np.zeros(3), np.ones(3), None)
    sigma = np.asarray(spec.gusts.intensity, dtype=np.float64)
    phi = np.exp(-dt / np.asarray(spec.gusts.time_constant, dtype=np.float64))
    return WindField(constant, sigma, phi, sigma * rng.standard_normal((B, N, 3)))

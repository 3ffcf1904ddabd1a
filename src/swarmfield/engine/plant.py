"""Vehicle models and wind around the loop (:mod:`swarmfield.dynamics.vehicles`, :mod:`swarmfield.dynamics.wind`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmfield.dynamics.vehicles.base import (
    VehicleArrays,
    build_vehicles,
    project_envelope,
    vehicle_rates,
)
from swarmfield.dynamics.wind import make_wind
from swarmfield.errors import ScenarioError

__all__ = ["Plant"]


@dataclass
class Plant:
    """The vehicles and the wind of a run; the state is (3, B, N, 3): positions, velocities, setpoints.

    ``bodies`` holds the state of each stateful model's agents (model index -> its bodies: a rigid
    body's attitude, body rates and rotor speeds), stepped at each step's end under the held command.
    """

    vehicles: VehicleArrays
    wind: object
    bodies: dict = field(default_factory=dict)
    dt: float = 0.0

    @classmethod
    def of(cls, scn, B: int, N: int, dt: float, rng: np.random.Generator, v0: np.ndarray) -> Plant:
        """The plant of ``scn``; a start some vehicle cannot fly is a :class:`ScenarioError`."""
        veh = build_vehicles(scn.swarm.vehicles, scn.group_sizes)
        wind = make_wind(scn.wind, B, N, dt, rng) if scn.wind is not None else None
        w0 = np.zeros(3) if scn.wind is None else np.asarray(scn.wind.velocity)
        for k, model in enumerate(veh.models):
            m = veh.mask(k)
            problem = model.start_problem(v0[:, m], w0, veh.columns[k])
            if problem is not None:
                i = int(np.flatnonzero(m)[problem[0]])
                where = "swarm.velocities" if scn.swarm.velocities is not None else "swarm.formation"
                raise ScenarioError(where, f"agent {i}, {problem[1]}")
        bodies = {k: model.start(B, veh.columns[k]) for k, model in enumerate(veh.models) if model.stateful}
        return cls(veh, wind, bodies, dt)

    @property
    def stateful(self) -> bool:
        """Whether some agents are stateful vehicles (their step is their own, under a held command)."""
        return bool(self.bodies)

    def body_state(self, B: int, N: int) -> tuple[np.ndarray, np.ndarray]:
        """Every agent's attitude quaternion (B, N, 4) [x, y, z, w] and rotor speeds (B, N, 4), rad/s:
        NaN for the agents of a model without them."""
        q = np.full((B, N, 4), np.nan)
        rotor = np.full((B, N, 4), np.nan)
        for k, body in self.bodies.items():
            m = self.vehicles.mask(k)
            q[:, m], rotor[:, m] = body.q, body.rotor
        return q, rotor

    def permute(self, perm: np.ndarray) -> None:
        """Reorder like the state (the simulator keeps a compiled law's agents in cell order): the
        vehicles' parameters and the gusts follow their agents."""
        old = self.vehicles
        self.vehicles = old.permuted(perm)
        for k, body in self.bodies.items():  # each model's bodies follow their agents, as its columns do
            rank = np.cumsum(old.index == k) - 1  # each agent's place among its model's
            self.bodies[k] = body.permuted(rank[perm[self.vehicles.index == k]])
        if self.wind is not None:
            self.wind.permute(perm)

    def _wind_now(self) -> np.ndarray:
        return np.zeros(3) if self.wind is None else self.wind.now()

    def rates(self, state: np.ndarray, a: np.ndarray, with_limited: bool = False):
        """The state's rate under commands ``a``; with ``with_limited``, also the vehicle-limit flags."""
        v_dot, s_dot, limited = vehicle_rates(a, state[1], state[2], self._wind_now(), self.vehicles)
        for k, body in self.bodies.items():  # a body is limited while a rotor command is out of range
            limited[:, self.vehicles.mask(k)] |= body.limited
        rate = np.stack([state[1], v_dot, s_dot])
        return (rate, limited) if with_limited else rate

    def after_step(self, y: np.ndarray, rng: np.random.Generator, before=None, held=None) -> None:
        """At the step boundary (in place): the stateful vehicles' own step from ``before`` (the state
        at the step's start) under the ``held`` command, vehicles back inside their envelope (a step
        can overshoot it by a_max dt), then the gusts' change, which carries every vehicle."""
        if self.bodies:
            wind = np.broadcast_to(self._wind_now(), y[1].shape)
            for k, body in self.bodies.items():
                m = self.vehicles.mask(k)
                y[0][:, m], y[1][:, m] = body.advance(
                    before[0][:, m], before[1][:, m], before[2][:, m], held[:, m], wind[:, m], self.dt
                )
        y[1] = project_envelope(y[1], self._wind_now(), self.vehicles)
        if self.wind is not None:
            change = self.wind.step(rng)
            if change is not None:
                y[1] += change

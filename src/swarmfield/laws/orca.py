"""``orca``: Optimal Reciprocal Collision Avoidance through the optional ``pyrvo`` package.

ORCA (van den Berg, Guy, Lin and Manocha, "Reciprocal n-body collision
avoidance", ISRR 2009; the RVO2 library) chooses, for every agent, the
velocity nearest its preferred one inside the half-planes that keep each
pair collision-free for ``time_horizon`` seconds, each agent taking half of
the avoidance. We call RVO2's own implementation, as wrapped by ``pyrvo``
(the ``orca`` extra), and map its velocity to an
acceleration:

    a_i = (v_i^ORCA - v_i) / tau,   then the bound u_max/m_i (Eq. 2.40).

What this supports, plainly:

- **2-D only.** RVO2 is planar: every position, velocity, target and
  obstacle must have z = 0 (checked; an error otherwise).
- **Velocity-controlled agents.** ORCA plans velocities for agents that
  can change velocity within one time step; ours cannot (bounded
  acceleration), so the first-order lag tau and the bound stand between
  the plan and the motion, and ORCA's guarantee does not carry over.
- Preferred velocity: the target v*. Radius of agent i: c_i/2 times
  ``radius_scale``, so that two agents touch at (c_i + c_j)/2 (= c for equal c).
- Point obstacles become regular octagons whose inscribed circle has
  radius b_i - c_i/2 (at least 1 mm); pyrvo's obstacles are polygons.
- RVO2 computes in single precision (float); its answers are rounded to
  about 1e-7 relative.
- Per evaluation, every agent's state is handed to pyrvo one call at a time
  (the binding has no array interface): a Python loop over agents, the one
  place in swarmfield with one, and the reason this law is the slowest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
from pydantic import Field

from swarmfield.config.types import StrictModel
from swarmfield.errors import ScenarioError
from swarmfield.extras import install_hint
from swarmfield.laws.base import Law
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["ORCA", "available"]


def available() -> bool:
    """Whether ``pyrvo`` can be imported."""
    try:
        import pyrvo  # noqa: F401  (optional dependency: swarmfield[orca])
    except ImportError:
        return False
    return True


class ORCAParams(StrictModel):
    """``controller.params`` of ``orca``."""

    time_horizon: Annotated[float, Field(gt=0)] = 2.0
    time_horizon_obstacles: Annotated[float, Field(gt=0)] = 2.0
    neighbour_distance: Annotated[float, Field(gt=0)] = 15.0
    max_speed: Annotated[float, Field(gt=0)] = 20.0
    tau: Annotated[float, Field(gt=0)] = 0.1
    radius_scale: Annotated[float, Field(ge=1)] = 1.0


@dataclass
class ORCA(Law):
    """The law of the module docstring. Holds pyrvo simulators (one per swarm) as a cache only:
    every call overwrites every agent's state, so the output is a function of the input."""

    params: ORCAParams
    max_neighbours: int
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    _sims: dict = field(default_factory=dict, repr=False)

    Params = ORCAParams
    senses = "neighbourhood"
    dims = (2,)  # RVO2 is planar

    @classmethod
    def unavailable(cls) -> str | None:
        return None if available() else f"pyrvo is not installed ({install_hint('orca')})"

    @classmethod
    def check(cls, scn) -> None:
        if any(o.shape != "point" for o in scn.obstacles):
            raise ScenarioError("obstacles", "orca takes point obstacles only")
        if any(o.position[2] != 0 for o in scn.obstacles):
            raise ScenarioError("obstacles", "orca is 2-D: every obstacle needs z = 0")

    @classmethod
    def from_scenario(cls, scn, params: ORCAParams | None = None) -> ORCA:
        """Build from the scenario; fails with a clear message without ``pyrvo``."""
        if not available():
            raise ScenarioError("controller.law", f"orca needs pyrvo, from the orca extra: {install_hint('orca')}")
        obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
        return cls(params=params or ORCAParams(), max_neighbours=scn.controller.neighbours or 10, obstacles=obstacles)

    def _simulator(self, b: int, nb: Neighbourhood):
        import pyrvo  # optional dependency: swarmfield[orca]

        sim = self._sims.get(b)
        if sim is not None:
            return sim
        P = self.params
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(P.tau)
        N = nb.x.shape[1]
        c = np.asarray(nb.c[b], dtype=float)
        for i in range(N):
            sim.add_agent(
                (float(nb.x[b, i, 0]), float(nb.x[b, i, 1])),
                P.neighbour_distance,
                self.max_neighbours,
                P.time_horizon,
                P.time_horizon_obstacles,
                0.5 * float(c[i]) * P.radius_scale,
                P.max_speed,
            )
        if len(self.obstacles):
            inner = max(float(np.max(nb.b[b] - 0.5 * nb.c[b])), 1e-3)
            R = inner / np.cos(np.pi / 8)
            for o in self.obstacles:
                ang = 2 * np.pi * np.arange(8) / 8 + np.pi / 8
                # counter-clockwise vertices, as RVO2 wants for a solid obstacle
                sim.add_obstacle([(float(o[0] + R * np.cos(t)), float(o[1] + R * np.sin(t))) for t in ang])
            sim.process_obstacles()
        self._sims[b] = sim
        return sim

    def __call__(self, nb: Neighbourhood) -> np.ndarray:
        """Desired u_i/m_i, (B, N, 3) m/s^2."""
        if np.any(nb.x[..., 2] != 0) or np.any(nb.v[..., 2] != 0) or np.any(nb.v_target[..., 2] != 0):
            raise ScenarioError("controller.law", "orca is 2-D: every position, velocity and target needs z = 0")
        B, N, _ = nb.x.shape
        out = np.zeros((B, N, 3))
        vt = np.broadcast_to(nb.v_target, nb.x.shape)
        for b in range(B):
            sim = self._simulator(b, nb)
            x, v, pref = nb.x[b].tolist(), nb.v[b].tolist(), vt[b].tolist()
            for i in range(N):  # pyrvo has no array interface (module docstring)
                sim.set_agent_position(i, (x[i][0], x[i][1]))
                sim.set_agent_velocity(i, (v[i][0], v[i][1]))
                sim.set_agent_pref_velocity(i, (pref[i][0], pref[i][1]))
            sim.do_step()
            new = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(N)], dtype=np.float64)
            out[b, :, :2] = (new - nb.v[b, :, :2]) / self.params.tau
        return out

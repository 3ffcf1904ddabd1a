"""``orca``: Optimal Reciprocal Collision Avoidance, compiled, in 2-D and 3-D; ``orca_pyrvo``: the
same through the optional ``pyrvo`` package, kept as a cross-check.

ORCA (van den Berg, Guy, Lin and Manocha, "Reciprocal n-body collision avoidance", ISRR 2009)
chooses, for every agent, the velocity nearest its preferred one inside the half-planes (in 3-D
half-spaces) that keep each pair collision-free for ``time_horizon`` seconds, each agent taking half
of the avoidance, and within the speed ``max_speed``; where no velocity meets them all, the one
that least violates them. :mod:`swarmfield.laws.orca_kernels` runs RVO2's programs (2-D, every
position, velocity and target with z = 0) and RVO2-3D's (otherwise), per agent on the neighbours
the cell list finds, and the law maps the velocity to an acceleration:

    a_i = (v_i^ORCA - v_i) / tau,   then the bound u_max/m_i (Eq. 2.40).

RVO2's parameters: ``neighbour_distance`` (neighborDist), ``controller.neighbours`` (maxNeighbors),
``time_horizon``, ``time_horizon_obstacles``, ``max_speed``, ``tau`` (its time step), the radius
c_i/2 times ``radius_scale`` (two agents touch at (c_i + c_j)/2) and the preferred velocity v*.

What this supports, plainly:

- **One solve per step.** RVO2 computes one new velocity per time step and moves with it: by
  default (``hold_velocity``) the command is computed at the start of each step and held through
  it, whatever the integrator; ``hold_velocity: false`` re-solves at every integrator stage
  (four solves a step under RK4).
- **Velocity-controlled agents.** ORCA plans velocities for agents that can change velocity within
  one time step; ours cannot (bounded acceleration), so the lag tau and the bound stand between the
  plan and the motion, and ORCA's guarantee does not carry over.
- **Point obstacles** are static discs (balls) of combined radius b_i - c_i/2 + r_i (b_i at
  ``radius_scale`` 1) that the agent alone avoids over ``time_horizon_obstacles``; ``orca_pyrvo``
  makes them octagons (pyrvo's obstacles are polygons). RVO2-3D has no obstacles.
- ``orca_pyrvo`` is 2-D only, computes in single precision, and hands every agent's state to pyrvo
  one call at a time (the binding has no array interface): a Python loop over agents.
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
from swarmfield.laws.orca_kernels import STATE_COLUMNS, orca_2d, orca_3d
from swarmfield.runtime import threads_for
from swarmfield.sensing.k_nearest import k_nearest_in_cells
from swarmfield.sensing.neighbourhood import Neighbourhood, k_nearest

__all__ = ["ORCA", "ORCAPyRVO", "ORCAParams", "available", "new_velocities", "planar"]

#: RVO2's RVO_EPSILON (and RVO2-3D's RVO3D_EPSILON): where two constraints count as parallel.
EPSILON = 1e-5


def available() -> bool:
    """Whether ``pyrvo`` can be imported (``orca_pyrvo`` only; ``orca`` needs nothing)."""
    try:
        import pyrvo  # noqa: F401  (optional dependency: swarmfield[orca])
    except ImportError:
        return False
    return True


class ORCAParams(StrictModel):
    """``controller.params`` of ``orca`` and ``orca_pyrvo``."""

    time_horizon: Annotated[float, Field(gt=0)] = 2.0
    time_horizon_obstacles: Annotated[float, Field(gt=0)] = 2.0
    neighbour_distance: Annotated[float, Field(gt=0)] = 15.0
    max_speed: Annotated[float, Field(gt=0)] = 20.0
    tau: Annotated[float, Field(gt=0)] = 0.1
    radius_scale: Annotated[float, Field(ge=1)] = 1.0
    hold_velocity: bool = True


def planar(*arrays: np.ndarray) -> bool:
    """Whether every (..., 3) array has z = 0: ORCA then runs RVO2's 2-D program, else RVO2-3D's."""
    return all(not np.any(np.asarray(a)[..., 2]) for a in arrays)


def new_velocities(
    x,
    v,
    pref,
    index,
    radius,
    obstacle_radius,
    obstacles,
    params: ORCAParams,
    dim: int,
    dtype=np.float64,
    fallback: bool = False,
):
    """ORCA's new velocity of every agent (B, N, 3), by the compiled 2-D (``dim`` 2) or 3-D program.

    ``x``, ``v``, ``pref``: (B, N, 3) (pref broadcastable); ``index`` (B, N, K): the neighbours,
    nearest first, -1 unused; ``radius``, ``obstacle_radius``: (B, N) broadcastable (the agent's,
    and its combined radius with an obstacle); ``obstacles`` (M, 3). ``dtype`` float32 runs RVO2's
    single-precision arithmetic (the tests' comparison with pyrvo and rvo23d), float64 the same in
    double. With ``fallback``, also (B, N) bool: where the program was infeasible and the
    fallback (the least violation) chose the velocity.
    """
    x = np.asarray(x)
    B, N, _ = x.shape
    state = np.empty((B, N, STATE_COLUMNS), dtype=dtype)
    state[..., 0:3] = x
    state[..., 3:6] = v
    state[..., 6:9] = np.broadcast_to(pref, x.shape)
    state[..., 9] = np.broadcast_to(radius, (B, N))
    state[..., 10] = np.broadcast_to(obstacle_radius, (B, N))
    P = params
    prm = np.array(
        [P.time_horizon, P.time_horizon_obstacles, P.tau, P.max_speed, P.neighbour_distance, 0.5, 1.0, EPSILON],
        dtype=dtype,
    )
    index = np.ascontiguousarray(index, dtype=np.int64)
    obst = np.ascontiguousarray(np.asarray(obstacles, dtype=dtype).reshape(-1, 3))
    out = np.empty((B, N, 4), dtype=dtype)
    lines = 2 * max(index.shape[2] + obst.shape[0], 1)
    with threads_for(B * N * max(index.shape[2], 1)):
        import numba

        T = max(1, min(numba.get_num_threads(), B * N))
        work = np.empty((T, lines, 4 if dim == 2 else 6), dtype=dtype)
        (orca_2d if dim == 2 else orca_3d)(state, index, obst, prm, work, out)
    return (out[..., :3], out[..., 3] != 0) if fallback else out[..., :3]


class _ORCABase(Law):
    Params = ORCAParams
    senses = "neighbourhood"

    @classmethod
    def check(cls, scn) -> None:
        if any(o.shape != "point" for o in scn.obstacles):
            raise ScenarioError("obstacles", f"{cls.name} takes point obstacles only")

    @classmethod
    def holds_command(cls, params: ORCAParams | None) -> bool:
        """RVO2 solves once per step and moves with that velocity (``hold_velocity``, module doc)."""
        return (params or ORCAParams()).hold_velocity


@dataclass
class ORCA(_ORCABase):
    """The law of the module docstring, compiled (:mod:`swarmfield.laws.orca_kernels`): a function
    of the neighbourhood alone."""

    params: ORCAParams
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    name = "orca"

    @classmethod
    def from_scenario(cls, scn, params: ORCAParams | None = None) -> ORCA:
        obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
        return cls(params=params or ORCAParams(), obstacles=obstacles)

    def __call__(self, nb: Neighbourhood) -> np.ndarray:
        """Desired u_i/m_i, (B, N, 3) m/s^2."""
        return self._accelerations(nb.x, nb.v, nb.v_target, nb.index, nb.c, nb.b)

    def direct(self, x, v, v_target, c, b, k: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired u_i/m_i (B, N, 3) and the neighbours (B, N, K) from the state alone: the k nearest
        within ``radius`` from the cell list (:func:`~swarmfield.sensing.k_nearest.k_nearest_in_cells`,
        the same answers as the loop's search), for a loop with nothing else to sense."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        B, N, _ = x.shape
        if N < 2 or not np.isfinite(x).all():
            index = k_nearest(x, k, radius)
        else:
            K = max(1, min(k, N - 1))
            index = np.empty((B, N, K), dtype=np.int64)
            with threads_for(B * N * K):  # the cell list's binning too: threads cost more than they give on few agents
                for s in range(B):
                    index[s] = k_nearest_in_cells(x[s], K, radius)
        return self._accelerations(x, v, v_target, index, c, b), index

    def _accelerations(self, x, v, v_target, index, c, b) -> np.ndarray:
        P = self.params
        dim = 2 if planar(x, v, v_target, self.obstacles) else 3
        c = np.broadcast_to(c, x.shape[:2])
        radius = 0.5 * c * P.radius_scale
        # the obstacle's disc: the agent's centre stays b_i - c_i/2 + r_i from it (at least 1 mm beyond r_i)
        obstacle_radius = radius + np.maximum(np.broadcast_to(b, c.shape) - 0.5 * c, 1e-3)
        new = new_velocities(x, v, v_target, index, radius, obstacle_radius, self.obstacles, P, dim)
        return (new - v) / P.tau


@dataclass
class ORCAPyRVO(_ORCABase):
    """ORCA through pyrvo (2-D only): the cross-check of :class:`ORCA`. Holds pyrvo simulators (one
    per swarm) as a cache only: every call overwrites every agent's state, so the output is a
    function of the input."""

    params: ORCAParams
    max_neighbours: int
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    _sims: dict = field(default_factory=dict, repr=False)

    name = "orca_pyrvo"
    dims = (2,)  # pyrvo's RVO2 is planar

    @classmethod
    def unavailable(cls) -> str | None:
        return None if available() else f"pyrvo is not installed ({install_hint('orca')})"

    @classmethod
    def check(cls, scn) -> None:
        super().check(scn)
        if any(o.position[2] != 0 for o in scn.obstacles):
            raise ScenarioError("obstacles", "orca_pyrvo is 2-D: every obstacle needs z = 0")

    @classmethod
    def from_scenario(cls, scn, params: ORCAParams | None = None) -> ORCAPyRVO:
        """Build from the scenario; fails with a clear message without ``pyrvo``."""
        if not available():
            raise ScenarioError(
                "controller.law", f"orca_pyrvo needs pyrvo, from the orca extra: {install_hint('orca')}"
            )
        obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
        return cls(
            params=params or ORCAParams(), max_neighbours=scn.controller.neighbours or 8, obstacles=obstacles
        )  # the loop's default k

    def _simulator(self, b: int, nb: Neighbourhood):
        import pyrvo  # optional dependency: swarmfield[orca]

        sim = self._sims.get(b)
        if sim is not None:
            return sim
        P = self.params
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(P.tau)
        N = nb.x.shape[1]
        c = np.broadcast_to(np.asarray(nb.c[b], dtype=float), (N,))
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
        if not planar(nb.x, nb.v, nb.v_target):
            raise ScenarioError("controller.law", "orca_pyrvo is 2-D: every position, velocity and target needs z = 0")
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

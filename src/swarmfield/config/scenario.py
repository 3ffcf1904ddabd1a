"""The whole scenario file: :class:`Scenario`, and what a run keeps (``recording``)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, StrictInt

from swarmfield.config.conditions import Fault, Sensing, Wind
from swarmfield.config.controller import Controller
from swarmfield.config.mission import Command, Obstacle, Target
from swarmfield.config.swarm import Swarm, generator_count
from swarmfield.config.types import PositiveFloat, StrictModel
from swarmfield.registry import VEHICLES

__all__ = ["Recording", "Scenario"]


class Recording(StrictModel):
    """What a run keeps (see :mod:`swarmfield.engine.recording`); metrics still see every step."""

    every: Annotated[StrictInt, Field(ge=1)] = 1
    agents: list[Annotated[StrictInt, Field(ge=0)]] | None = None
    chunk_samples: Annotated[StrictInt, Field(ge=1)] = 256


class Scenario(StrictModel):
    """A whole scenario file. See ``docs/scenario.md``."""

    name: str = "scenario"
    description: str = ""
    seed: Annotated[StrictInt, Field(ge=0)] = 0
    duration: PositiveFloat
    dt: PositiveFloat
    integrator: str = "rk4"
    convergence_tolerance: PositiveFloat = 0.05
    swarm: Swarm
    controller: Controller
    targets: list[Target] = []
    commands: list[Command] = []
    obstacles: list[Obstacle] = []
    wind: Wind | None = None
    sensing: Sensing | None = None
    faults: list[Fault] = []
    recording: Recording = Recording()

    @property
    def point_masses_in_still_air(self) -> bool:
        """Every agent's model the identity (its acceleration the command, ``VehicleModel.identity``:
        ``point_mass``) and no wind: the thesis's plant (the fast paths need it)."""
        return all(VEHICLES.get(v.type, "swarm.vehicle").identity for v in self.swarm.vehicles) and self.wind is None

    @property
    def robust_filter(self) -> bool:
        """The safety filter runs its robust form (:mod:`swarmfield.safety.robust`):
        ``controller.cbf.robust``, or unset, whenever the backup form meets imperfect sensing."""
        ctl = self.controller
        if ctl.safety == "none" or self.sensing is None:
            return False
        if ctl.cbf.robust is None:
            return self.sensing.imperfect and ctl.cbf.form == "backup"
        return ctl.cbf.robust

    @property
    def per_agent_targets(self) -> bool:
        """Whether some target gives each formation group its own velocity, or is a waypoint."""
        return any(t.groups is not None or t.waypoint is not None for t in self.targets)

    @property
    def shaped_obstacles(self) -> bool:
        """Some obstacle is a sphere or a cylinder (the compiled fast path takes points only)."""
        return any(o.shape != "point" for o in self.obstacles)

    @property
    def has_waypoints(self) -> bool:
        """Some target is a waypoint (v* depends on the positions)."""
        return any(t.waypoint is not None for t in self.targets)

    @property
    def group_sizes(self) -> list[int]:
        """Agents per formation group (one entry for the whole swarm without groups)."""
        fm = self.swarm.formation
        if fm is not None and fm.groups:
            return [generator_count(g) for g in fm.groups]
        return [self.n_agents]

    @property
    def n_agents(self) -> int:
        """How many agents the scenario flies."""
        sw = self.swarm
        if sw.formation is not None:
            gens = sw.formation.groups or [sw.formation]
            return sum(generator_count(g) for g in gens)
        if sw._start is not None:  # a start file, read when the scenario was checked
            return len(sw._start[0])
        return len(sw.positions or [])

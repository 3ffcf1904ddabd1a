"""What the swarm is asked to do and where: targets, the command timeline, formation shapes, obstacles."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, StrictInt

from swarmfield.config.types import (
    AfterTrigger,
    AtTrigger,
    PositiveFloat,
    StrictModel,
    Vector,
)

__all__ = ["SlotLattice", "SlotRing", "Shape", "Waypoint", "Target", "Command", "Obstacle"]


class SlotLattice(StrictModel):
    """Slots on a cubic lattice of shape [nx, ny(, nz)] with the given spacing (m), one per agent."""

    shape: Annotated[list[Annotated[StrictInt, Field(ge=1)]], Field(min_length=2, max_length=3)]
    spacing: PositiveFloat


class SlotRing(StrictModel):
    """Slots evenly on a horizontal circle of the given radius (m), one per agent."""

    radius: PositiveFloat


class Shape(StrictModel):
    """The shape the ``formation`` law holds (:mod:`swarmfield.laws.formation`): exactly one of
    ``offsets`` (one desired position per agent, relative), ``lattice`` or ``ring`` (slots
    generated for every agent), or ``spacing`` (a lattice spacing: every neighbour within
    ``ratio`` x spacing at the spacing)."""

    offsets: Annotated[list[Vector], Field(min_length=1)] | None = None
    lattice: SlotLattice | None = None
    ring: SlotRing | None = None
    spacing: PositiveFloat | None = None
    assign: Literal["index", "optimal"] = "index"
    tolerance: PositiveFloat = 0.5


class Waypoint(StrictModel):
    """Migration to a point: each agent's v* = speed (p - x_i) / max(|p - x_i|, slow_radius)
    (:mod:`swarmfield.scenario.targets`)."""

    position: Vector
    speed: PositiveFloat
    slow_radius: PositiveFloat = 10.0


class Target(StrictModel):
    """A target velocity v* for the whole swarm (``velocity``), one per formation group (``groups``),
    or a waypoint to migrate to (``waypoint``)."""

    velocity: Vector | None = None
    groups: Annotated[list[Vector], Field(min_length=1)] | None = None
    waypoint: Waypoint | None = None
    formation: Shape | None = None
    after: AfterTrigger = None


class Command(StrictModel):
    """One operator command of the ``commands`` timeline (:mod:`swarmfield.scenario.targets`)."""

    at: AtTrigger = 0.0
    velocity: Vector | None = None
    groups: Annotated[list[Vector], Field(min_length=1)] | None = None
    waypoint: Waypoint | None = None
    formation: Shape | None = None


class Obstacle(StrictModel):
    """A static obstacle (:mod:`swarmfield.sensing.obstacles`): a point, a sphere, or a vertical cylinder."""

    position: Vector
    shape: Literal["point", "sphere", "cylinder"] = "point"
    radius: PositiveFloat | None = None
    height: PositiveFloat | None = None

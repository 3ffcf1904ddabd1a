"""The ``swarm`` section: generators of the start, the vehicle, per-agent parameters."""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import BeforeValidator, ConfigDict, Field, PrivateAttr, StrictInt, StrictStr, field_validator

from swarmfield.config.types import (
    NonNegativeFloat,
    PerAgentBound,
    PerAgentPositive,
    PositiveFloat,
    StrictModel,
    Vector,
)

__all__ = ["Ring", "RandomBox", "Lattice", "Generator", "Formation", "VehicleSpec", "Swarm", "generator_count"]


class Ring(StrictModel):
    """Agents on a circle of radius r in the z = 0 plane, flying to its centre.

    x_i = r cos(2 pi i / N), y_i = r sin(2 pi i / N), z_i = 0, i = 1..N
    (thesis Sec. 2.4), each with speed ``speed`` toward the centre; the
    whole ring is shifted by ``center`` (for use in ``groups``).
    """

    count: Annotated[StrictInt, Field(ge=1)]
    radius: PositiveFloat
    speed: NonNegativeFloat = 0.0
    center: Vector = [0.0, 0.0, 0.0]


class RandomBox(StrictModel):
    """N agents uniform in an axis-aligned box, no two closer than ``min_separation`` (seeded).

    A zero side gives a plane or a line. Velocities: ``velocity`` plus
    Gaussian noise of standard deviation ``velocity_noise`` per axis.
    """

    count: Annotated[StrictInt, Field(ge=1)]
    size: Vector
    center: Vector = [0.0, 0.0, 0.0]
    min_separation: NonNegativeFloat = 0.0
    velocity: Vector = [0.0, 0.0, 0.0]
    velocity_noise: NonNegativeFloat = 0.0


class Lattice(StrictModel):
    """A cubic lattice of shape [nx, ny, nz] (nz = 1 for a plane) with the given spacing, centred."""

    shape: Annotated[list[Annotated[StrictInt, Field(ge=1)]], Field(min_length=2, max_length=3)]
    spacing: PositiveFloat
    center: Vector = [0.0, 0.0, 0.0]
    velocity: Vector = [0.0, 0.0, 0.0]


class Generator(StrictModel):
    """One generator (exactly one key): ``ring``, ``random`` or ``lattice``."""

    ring: Ring | None = None
    random: RandomBox | None = None
    lattice: Lattice | None = None


class Formation(Generator):
    """A generator of initial positions and velocities (exactly one key).

    ``groups`` is a list of generators, concatenated in order (agent indices
    follow the list), e.g. two lattices crossing head-on.
    """

    groups: Annotated[list[Generator], Field(min_length=1)] | None = None


def _bare_name(value: Any) -> Any:
    """``vehicle: multirotor`` is ``vehicle: {type: multirotor}``."""
    return {"type": value} if isinstance(value, str) else value


class VehicleSpec(StrictModel):
    """A vehicle model by its registered ``type`` (:data:`swarmfield.registry.VEHICLES`) and its
    parameters, which the model's own ``Params`` validates (:mod:`swarmfield.scenario.checks`)."""

    model_config = ConfigDict(extra="allow")
    type: StrictStr

    @property
    def params(self) -> dict:
        """The parameters given beside ``type``."""
        return dict(self.model_extra or {})


Vehicle = Annotated[VehicleSpec, BeforeValidator(_bare_name)]


class Swarm(StrictModel):
    """Who flies: the start (a ``formation`` generator, or explicit ``positions`` and ``velocities``),
    the vehicle (one, or one per formation group) and the per-agent parameters."""

    vehicle: Vehicle | Annotated[list[Vehicle], Field(min_length=1)] = VehicleSpec(type="point_mass")
    formation: Formation | None = None
    positions: list[Vector] | None = None
    velocities: list[Vector] | None = None
    #: A start file (.npz, .npy, .parquet; :mod:`swarmfield.scenario.start_file`) instead of
    #: ``formation`` or explicit lists: for swarms too large to list in YAML.
    start: StrictStr | None = None
    _start: tuple | None = PrivateAttr(default=None)  # its (positions, velocities), read when checked

    @field_validator("positions", "velocities", mode="before")
    @classmethod
    def _one_dimension(cls, value: Any) -> Any:
        """A list of vectors is all 2-D or all 3-D: a mix is a typo, not a plane and a space."""
        if isinstance(value, list):
            lengths = [len(v) for v in value if isinstance(v, (list, tuple))]
            if lengths and len(set(lengths)) > 1:
                k = next(i for i, v in enumerate(value) if isinstance(v, (list, tuple)) and len(v) != lengths[0])
                raise ValueError(f"mixes {lengths[0]}-D and {len(value[k])}-D vectors (entry {k} is {len(value[k])}-D)")
        return value

    mass: PerAgentPositive = 1.0
    security_distance: PerAgentPositive = 1.0
    obstacle_clearance: PerAgentBound = None
    max_acceleration: PerAgentBound = None
    sensing_range: PositiveFloat | None = None
    #: Each agent's own id (default: its index). Keyed noise is drawn by id
    #: (:mod:`swarmfield.sensing.keyed_noise`), so a relabelled swarm with its ids relabelled
    #: flies the same run, relabelled; a vehicle's system id is the natural choice.
    ids: list[Annotated[StrictInt, Field(ge=0)]] | None = None

    @property
    def vehicles(self) -> list[VehicleSpec]:
        """The vehicle specs as a list (one for the swarm, or one per group)."""
        return self.vehicle if isinstance(self.vehicle, list) else [self.vehicle]


def generator_count(g: Generator) -> int:
    """How many agents a generator makes."""
    if g.ring is not None:
        return g.ring.count
    if g.random is not None:
        return g.random.count
    if g.lattice is not None:
        return int(np.prod(g.lattice.shape))
    return 0

"""``point_mass``, the thesis's vehicle: the commanded acceleration is the acceleration (x' = v, v' = a_c)."""

from __future__ import annotations

from swarmfield.config.types import StrictModel
from swarmfield.dynamics.vehicles.base import VehicleModel

__all__ = ["PointMass"]


class PointMassParams(StrictModel):
    """A point mass has no parameters of its own (mass and bound are per-agent ``swarm`` keys)."""


class PointMass(VehicleModel):
    """x' = v, v' = a_c."""

    Params = PointMassParams
    identity = True
    kernel_code = 0

"""``fixed_wing``: kinematic, in the air frame (see :mod:`swarmfield.dynamics.vehicles`).

With horizontal air speed V_h, heading unit e_h, its left normal n_h and climb rate v_az:
along track V_h' = clip(a_c.e_h, +-a_max) within [v_min, v_max]; turn psi' = clip(a_c.n_h / V_h,
+-g tan(phi_max) / V_h); climb v_az' = clip(a_c.z, +-a_max) with |v_az| <= climb rate.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from swarmfield.config.types import PositiveFloat, StrictModel
from swarmfield.dynamics.vehicles.base import VehicleModel, clip_flagged
from swarmfield.errors import ScenarioError

__all__ = ["FixedWing", "FixedWingParams", "GRAVITY"]

#: m/s^2, for the bank-angle limit of a coordinated turn.
GRAVITY = 9.80665


class FixedWingParams(StrictModel):
    """Kinematic fixed wing; defaults: a small UAV."""

    min_airspeed: PositiveFloat = 12.0
    max_airspeed: PositiveFloat = 25.0
    max_bank_angle: Annotated[float, Field(gt=0, lt=90)] = 30.0
    max_climb_rate: PositiveFloat = 3.0
    max_acceleration: PositiveFloat = 3.0


class FixedWing(VehicleModel):
    """The model of the module docstring."""

    Params = FixedWingParams
    kernel_code = 2  # swarmfield.dynamics.vehicles.kernels.FIXED_WING

    @classmethod
    def check(cls, params: FixedWingParams, where: str) -> None:
        if params.min_airspeed >= params.max_airspeed:
            raise ScenarioError(f"{where}.min_airspeed", "must be below max_airspeed")
        if params.max_climb_rate >= params.min_airspeed:
            raise ScenarioError(f"{where}.max_climb_rate", "must be below min_airspeed (the model flies forward)")

    @classmethod
    def columns(cls, params: FixedWingParams) -> dict[str, float]:
        return {
            "v_min": params.min_airspeed,
            "v_max": params.max_airspeed,
            "turn": GRAVITY * np.tan(np.radians(params.max_bank_angle)),
            "climb_max": params.max_climb_rate,
            "a_max": params.max_acceleration,
        }

    @classmethod
    def start_problem(cls, v, wind, veh):
        """The first agent (index among the model's) that starts outside its envelope, with the problem."""
        air = v - wind
        speed = np.linalg.norm(air, axis=-1)
        bad = (
            (speed < veh["v_min"] - 1e-9)
            | (speed > veh["v_max"] + 1e-9)
            | (np.abs(air[..., 2]) > veh["climb_max"] + 1e-9)
        )
        if not bad.any():
            return None
        b, k = np.argwhere(bad)[0]
        return int(k), (
            f"a fixed wing, starts at air speed {speed[b, k]:.4g} m/s and climb rate "
            f"{air[b, k, 2] + 0.0:.4g} m/s: outside [{veh['v_min'][k]:g}, {veh['v_max'][k]:g}] m/s "
            f"and |climb| <= {veh['climb_max'][k]:g} m/s (air speed is the velocity less the wind)"
        )

    @classmethod
    def rates(cls, a, v, s, wind, veh):
        """(v', 0, limited) in the air frame, (B, n, 3) and (B, n)."""
        v_air = v - wind
        vh = v_air[..., :2]
        Vh = np.maximum(np.sqrt(np.einsum("bnk,bnk->bn", vh, vh)), 1e-9)
        e = vh / Vh[..., None]
        n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
        V = np.sqrt(Vh * Vh + v_air[..., 2] ** 2)
        a_t, lim_t = clip_flagged(np.einsum("bnk,bnk->bn", a[..., :2], e), veh["a_max"])
        slow = (V <= veh["v_min"]) & (a_t < 0)
        fast = (V >= veh["v_max"]) & (a_t > 0)
        a_t = np.where(slow | fast, 0.0, a_t)
        lat, lim_n = clip_flagged(np.einsum("bnk,bnk->bn", a[..., :2], n), veh["turn"])
        a_z, lim_z = clip_flagged(a[..., 2], veh["a_max"])
        climb = ((v_air[..., 2] >= veh["climb_max"]) & (a_z > 0)) | ((v_air[..., 2] <= -veh["climb_max"]) & (a_z < 0))
        a_z = np.where(climb, 0.0, a_z)
        v_dot = np.concatenate([a_t[..., None] * e + lat[..., None] * n, a_z[..., None]], axis=-1)
        return v_dot, np.zeros_like(v_dot), lim_t | slow | fast | lim_n | lim_z | climb

    @classmethod
    def project(cls, v, wind, veh):
        """|v_az| <= climb rate, then the horizontal air speed scaled so that v_min <= |v_a| <= v_max."""
        va = v - wind
        vz = np.clip(va[..., 2], -veh["climb_max"], veh["climb_max"])
        vh = va[..., :2]
        Vh = np.sqrt(np.einsum("bnk,bnk->bn", vh, vh))
        lo = np.sqrt(np.maximum(veh["v_min"] ** 2 - vz**2, 0.0))
        hi = np.sqrt(veh["v_max"] ** 2 - vz**2)
        target = np.clip(Vh, lo, hi)
        scale = np.where(Vh > 0, target / np.maximum(Vh, 1e-300), 1.0)
        return np.concatenate([vh * scale[..., None], vz[..., None]], axis=-1) + wind

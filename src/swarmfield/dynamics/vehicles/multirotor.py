"""``multirotor``: an autopilot that tracks a velocity setpoint (see :mod:`swarmfield.dynamics.vehicles`).

s' = a_c   (no growth of |s_h| beyond v_h,max, nor |s_z| beyond v_z,max)
v' = (s - v) / tau,  the horizontal part scaled to |v'_h| <= a_h,max,
     the vertical part clipped to |v'_z| <= a_z,max.
"""

from __future__ import annotations

import numpy as np

from swarmfield.config.types import PositiveFloat, StrictModel
from swarmfield.dynamics.vehicles.base import VehicleModel, clip_flagged

__all__ = ["Multirotor", "MultirotorParams"]


class MultirotorParams(StrictModel):
    """First-order tracking of a velocity setpoint; defaults: a small quadrotor."""

    tau: PositiveFloat = 0.3
    max_horizontal_speed: PositiveFloat = 15.0
    max_vertical_speed: PositiveFloat = 5.0
    max_horizontal_acceleration: PositiveFloat = 8.0
    max_vertical_acceleration: PositiveFloat = 5.0


class Multirotor(VehicleModel):
    """The model of the module docstring."""

    Params = MultirotorParams
    kernel_code = 1  # swarmfield.dynamics.vehicles.kernels.MULTIROTOR
    tracks_setpoint = True

    @classmethod
    def vertical_loop(cls, params: MultirotorParams) -> tuple[float, float]:
        return params.tau, params.max_vertical_acceleration

    @classmethod
    def limits(cls, params: MultirotorParams) -> tuple[float, float]:
        return (
            float(np.hypot(params.max_horizontal_speed, params.max_vertical_speed)),
            float(np.hypot(params.max_horizontal_acceleration, params.max_vertical_acceleration)),
        )

    @classmethod
    def columns(cls, params: MultirotorParams) -> dict[str, float]:
        return {
            "tau": params.tau,
            "vh_max": params.max_horizontal_speed,
            "vz_max": params.max_vertical_speed,
            "ah_max": params.max_horizontal_acceleration,
            "az_max": params.max_vertical_acceleration,
        }

    @classmethod
    def rates(cls, a, v, s, wind, veh):
        """(v', s', limited), (B, n, 3) and (B, n)."""
        s_dot = a.copy()
        limited = np.zeros(a.shape[:2], dtype=bool)
        # Anti-windup: the setpoint does not grow past the speed limits.
        sh = s[..., :2]
        sh_norm = np.sqrt(np.einsum("bnk,bnk->bn", sh, sh))
        radial = np.einsum("bnk,bnk->bn", a[..., :2], sh) / np.maximum(sh_norm, 1e-300)
        out_h = (sh_norm >= veh["vh_max"]) & (radial > 0)
        s_dot[..., :2] -= np.where(
            out_h[..., None], radial[..., None] * sh / np.maximum(sh_norm, 1e-300)[..., None], 0.0
        )
        out_z = ((s[..., 2] >= veh["vz_max"]) & (a[..., 2] > 0)) | ((s[..., 2] <= -veh["vz_max"]) & (a[..., 2] < 0))
        s_dot[..., 2] = np.where(out_z, 0.0, s_dot[..., 2])
        limited |= out_h | out_z
        # The setpoint as the autopilot takes it (clipped), then first-order tracking.
        scale_h = np.minimum(1.0, veh["vh_max"] / np.maximum(sh_norm, 1e-300))
        s_used = np.concatenate(
            [sh * scale_h[..., None], np.clip(s[..., 2:], -veh["vz_max"][..., None], veh["vz_max"][..., None])], axis=-1
        )
        v_dot = (s_used - v) / veh["tau"][..., None]
        ah = np.sqrt(np.einsum("bnk,bnk->bn", v_dot[..., :2], v_dot[..., :2]))
        over_h = ah > veh["ah_max"]
        v_dot[..., :2] *= np.where(over_h, veh["ah_max"] / np.maximum(ah, 1e-300), 1.0)[..., None]
        v_dot[..., 2], over_z = clip_flagged(v_dot[..., 2], veh["az_max"])
        limited |= over_h | over_z | (scale_h < 1.0)
        return v_dot, s_dot, limited

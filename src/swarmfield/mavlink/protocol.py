"""The subset of MAVLink the bridge and the simulated vehicles speak, and the frame conversion.

Frames. swarmfield's frame is the scenario's: right-handed, z up; the bridge reads it as East,
North, Up (x east, y north). MAVLink's local frame is North, East, Down. A declared common origin
``origin`` (the point of the vehicles' local NED frame that is the scenario's origin, m) ties the
two: ned = (y, x, -z) + origin, and back. Every vehicle must report LOCAL_POSITION_NED in the same
local frame (one EKF origin for the fleet, e.g. PX4's ``EKF2`` origin or ArduPilot's
``SET_GPS_GLOBAL_ORIGIN``); docs/vehicles.md says how.

Messages (MAVLink 2). HEARTBEAT (both ways, 1 Hz); LOCAL_POSITION_NED or ODOMETRY (vehicle to
bridge; ODOMETRY's velocity in a NED or body frame, turned into NED by its attitude);
SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with :data:`VELOCITY_ONLY` (bridge to
vehicle); COMMAND_LONG with MAV_CMD_DO_SET_MODE and MAV_CMD_COMPONENT_ARM_DISARM, answered by
COMMAND_ACK; MAV_CMD_NAV_LAND for the ``land`` failsafe.

Modes. PX4 OFFBOARD is custom main mode 6, sub mode 0. A HEARTBEAT packs the two into
custom_mode (main mode in bits 16-23, sub mode in bits 24-31: PX4-Autopilot's
``src/modules/commander/px4_custom_mode.h``), but MAV_CMD_DO_SET_MODE carries them unpacked:
param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode (PX4's
``src/modules/commander/Commander.cpp`` reads ``(uint8_t)cmd.param2`` as the main mode, and
``src/modules/mavlink/mavlink_receiver.cpp`` turns SET_MODE into exactly this command), as
pymavlink's ``set_mode`` and MAVSDK send it (:func:`set_mode_params`). PX4 accepts OFFBOARD only
while setpoints are streaming (more than 2 Hz), so the bridge streams first, then switches, then
arms. ArduPilot Copter GUIDED is custom mode 4, in param2 of the same command (ArduPilot's
``libraries/GCS_MAVLink/GCS_Common.cpp``); it is set, then the vehicle armed.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = [
    "VELOCITY_ONLY",
    "PX4_OFFBOARD",
    "ARDUPILOT_GUIDED",
    "CUSTOM_MODE_ENABLED",
    "SAFETY_ARMED",
    "to_ned",
    "from_ned",
    "odometry_velocity_ned",
    "offboard_mode",
    "set_mode_params",
    "PX4_MAIN_OFFBOARD",
    "is_offboard",
    "connection",
    "AUTOPILOTS",
]

#: SET_POSITION_TARGET_LOCAL_NED type mask: ignore position (1|2|4), acceleration (64|128|256),
#: yaw (1024) and yaw rate (2048); use the velocity.
VELOCITY_ONLY = 1 | 2 | 4 | 64 | 128 | 256 | 1024 | 2048

#: PX4's custom_mode for OFFBOARD (main mode 6 in the high half-word's low byte).
PX4_OFFBOARD = 6 << 16

#: PX4's main mode OFFBOARD, unpacked (MAV_CMD_DO_SET_MODE's param2).
PX4_MAIN_OFFBOARD = 6

#: ArduPilot Copter's custom_mode for GUIDED.
ARDUPILOT_GUIDED = 4

#: HEARTBEAT base_mode flags.
CUSTOM_MODE_ENABLED = 1
SAFETY_ARMED = 128

#: The autopilots whose mode protocol the bridge follows, by name: MAV_AUTOPILOT values.
AUTOPILOTS = {"px4": 12, "ardupilot": 3}


def to_ned(p: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Scenario (east, north, up) vectors (..., 3) to local NED; ``origin`` (3,) NED, m (None for velocities)."""
    p = np.asarray(p, dtype=np.float64)
    ned = np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)
    return ned if origin is None else ned + np.asarray(origin, dtype=np.float64)


def from_ned(ned: np.ndarray, origin: np.ndarray | None) -> np.ndarray:
    """Local NED vectors (..., 3) to the scenario's frame; ``origin`` as in :func:`to_ned` (None: velocities)."""
    q = np.asarray(ned, dtype=np.float64)
    if origin is not None:
        q = q - np.asarray(origin, dtype=np.float64)
    return np.stack([q[..., 1], q[..., 0], -q[..., 2]], axis=-1)


#: MAV_FRAME values of an ODOMETRY's velocity (its ``child_frame_id``) that are NED already:
#: LOCAL_NED, LOCAL_OFFSET_NED and BODY_NED (NED axes whose origin moves with the vehicle).
NED_VELOCITY_FRAMES = frozenset({1, 7, 8})

#: ... and those on the vehicle's own axes (forward, right, down), turned to NED by the message's
#: attitude q: BODY_FRD (what PX4 sends) and BODY_OFFSET_NED (body FRD for velocities).
BODY_VELOCITY_FRAMES = frozenset({12, 9})


def odometry_velocity_ned(vx: float, vy: float, vz: float, q, child_frame_id: int) -> np.ndarray | None:
    """An ODOMETRY message's velocity in local NED (3,), m/s, or None when its frame is one the
    bridge cannot turn into NED (an earth-fixed FRD or FLU frame has an arbitrary heading).

    ``q`` (w, x, y, z) is the rotation from the body frame to the pose's frame (MAVLink's ODOMETRY,
    ROS REP 147): a body-frame velocity is rotated by it; an ENU one has its axes swapped.
    """
    v = np.array([vx, vy, vz], dtype=np.float64)
    if child_frame_id in NED_VELOCITY_FRAMES:
        return v
    if child_frame_id in BODY_VELOCITY_FRAMES:
        w, x, y, z = (float(c) for c in q)
        n = np.sqrt(w * w + x * x + y * y + z * z)
        if not np.isfinite(n) or n == 0.0:
            return None  # no attitude: a body velocity cannot be placed
        w, x, y, z = w / n, x / n, y / n, z / n
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        return rot @ v
    if child_frame_id == 4:  # LOCAL_ENU: east, north, up
        return np.array([v[1], v[0], -v[2]])
    return None


def connection(address: str, dialect: str, **kwargs):
    """A pymavlink connection to ``address`` speaking MAVLink 2 in ``dialect``.

    MAVLink 2, as PX4 and ArduPilot speak it: ODOMETRY (message 331) exists only there, and a
    MAVLink 2 parser reads MAVLink 1 frames too. pymavlink picks the wire protocol from the
    ``MAVLINK20`` variable when it loads a dialect, so it is set first.
    """
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    return mavutil.mavlink_connection(address, dialect=dialect, **kwargs)


def offboard_mode(autopilot: str) -> int:
    """The HEARTBEAT custom_mode of the mode the bridge flies in: PX4 OFFBOARD (packed) or ArduPilot GUIDED."""
    return PX4_OFFBOARD if autopilot == "px4" else ARDUPILOT_GUIDED


def set_mode_params(autopilot: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1-3 that ask for PX4 OFFBOARD or ArduPilot GUIDED (module docstring).

    param1 is MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; PX4 takes its main mode (6) in param2 and its sub
    mode (0) in param3, ArduPilot its custom mode (GUIDED, 4) in param2.
    """
    if autopilot == "px4":
        return float(CUSTOM_MODE_ENABLED), float(PX4_MAIN_OFFBOARD), 0.0
    return float(CUSTOM_MODE_ENABLED), float(ARDUPILOT_GUIDED), 0.0


def is_offboard(autopilot: str, base_mode: int, custom_mode: int) -> bool:
    """Whether a HEARTBEAT says the vehicle is in the mode the bridge flies it in."""
    if not base_mode & CUSTOM_MODE_ENABLED:
        return False
    if autopilot == "px4":
        return (custom_mode >> 16) & 0xFF == 6
    return custom_mode == ARDUPILOT_GUIDED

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

Modes. A HEARTBEAT's custom_mode and a mode request are encoded differently on PX4:

- PX4 (``px4_custom_mode.h``): HEARTBEAT custom_mode = main << 16 | sub << 24 (OFFBOARD: main 6,
  so 6 << 16; Hold: AUTO main 4, sub LOITER 3). A mode *request*, MAV_CMD_DO_SET_MODE, carries
  param1 = base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode
  (the commander casts each to a byte); the SET_MODE message carries the HEARTBEAT encoding, which
  PX4's receiver splits into the same three. OFFBOARD is entered only while setpoints arrive
  (the last one younger than COM_OF_LOSS_T), so the bridge streams first, then switches, then arms.
- ArduPilot (``GCS_Common.cpp``): custom_mode is the mode number in both (Copter GUIDED = 4):
  DO_SET_MODE param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = 4; it is set, then the vehicle
  armed.

:func:`mode_request` gives the DO_SET_MODE parameters for the bridge's mode, :func:`is_offboard`
reads a HEARTBEAT.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = [
    "VELOCITY_ONLY",
    "VELOCITY_ACCELERATION",
    "PX4_OFFBOARD",
    "ARDUPILOT_GUIDED",
    "CUSTOM_MODE_ENABLED",
    "SAFETY_ARMED",
    "to_ned",
    "from_ned",
    "odometry_velocity_ned",
    "NED_POSE_FRAMES",
    "offboard_mode",
    "mode_request",
    "px4_custom_mode",
    "px4_main_sub",
    "is_offboard",
    "is_landing",
    "connection",
    "AUTOPILOTS",
    "HOLD_STAMP_MS",
]

#: SET_POSITION_TARGET_LOCAL_NED type mask: ignore position (1|2|4), acceleration (64|128|256),
#: yaw (1024) and yaw rate (2048); use the velocity.
VELOCITY_ONLY = 1 | 2 | 4 | 64 | 128 | 256 | 1024 | 2048
#: ... and the acceleration too, as a feed-forward (PX4's offboard takes velocity and acceleration together).
VELOCITY_ACCELERATION = 1 | 2 | 4 | 1024 | 2048

#: The ``time_boot_ms`` of the setpoints streamed before the flight's clock starts (the hold that
#: PX4 wants before OFFBOARD): no tick of the flight, whose setpoints are stamped k T from 0. A
#: lockstep vehicle would otherwise take a hold that was sent while the last arming was acked, and
#: arrived after its clock started, as tick 0's setpoint. Autopilots do not read the field.
HOLD_STAMP_MS = 2**32 - 1

#: PX4's main modes and AUTO sub modes (PX4-Autopilot src/modules/commander/px4_custom_mode.h).
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {
    "READY": 1,
    "TAKEOFF": 2,
    "LOITER": 3,
    "MISSION": 4,
    "RTL": 5,
    "LAND": 6,
    "FOLLOW_TARGET": 8,
    "PRECLAND": 9,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode: the main mode in bits 16-23, the sub mode in bits 24-31."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """The (main, sub) modes of a PX4 HEARTBEAT custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


#: PX4's HEARTBEAT custom_mode for OFFBOARD (main mode 6, no sub mode).
PX4_OFFBOARD = px4_custom_mode(6)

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


#: MAV_FRAME values of an ODOMETRY's pose (its ``frame_id``) that the bridge reads as local NED:
#: MAV_FRAME_LOCAL_NED only. The spec allows LOCAL_NED and LOCAL_FRD there (mavlink/mavlink
#: message_definitions/v1.0/common.xml, ODOMETRY); LOCAL_FRD's x points along an arbitrary
#: heading (the vehicle's at start), and LOCAL_ENU and the rest are not NED: such a pose is
#: unusable, not converted by a guess.
NED_POSE_FRAMES = frozenset({1})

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
    """The HEARTBEAT custom_mode of the mode the bridge flies in: PX4 OFFBOARD or ArduPilot GUIDED."""
    return PX4_OFFBOARD if autopilot == "px4" else ARDUPILOT_GUIDED


def mode_request(autopilot: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1-param3 asking for that mode, as the autopilot decodes them.

    PX4: (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main mode 6, sub mode 0). ArduPilot: (the same flag,
    mode number 4, 0). The HEARTBEAT encoding (6 << 16) in param2 names no mode on PX4.
    """
    if autopilot == "px4":
        return float(CUSTOM_MODE_ENABLED), float(PX4_MAIN["OFFBOARD"]), 0.0
    return float(CUSTOM_MODE_ENABLED), float(ARDUPILOT_GUIDED), 0.0


def is_landing(autopilot: str, base_mode: int, custom_mode: int) -> bool:
    """Whether a HEARTBEAT says the vehicle lands: PX4 AUTO.LAND or AUTO.PRECLAND, ArduPilot LAND (9)."""
    if not base_mode & CUSTOM_MODE_ENABLED:
        return False
    if autopilot == "px4":
        main, sub = px4_main_sub(custom_mode)
        return main == PX4_MAIN["AUTO"] and sub in (PX4_AUTO_SUB["LAND"], PX4_AUTO_SUB["PRECLAND"])
    return custom_mode == 9


def is_offboard(autopilot: str, base_mode: int, custom_mode: int) -> bool:
    """Whether a HEARTBEAT says the vehicle is in the mode the bridge flies it in."""
    if not base_mode & CUSTOM_MODE_ENABLED:
        return False
    if autopilot == "px4":
        return (custom_mode >> 16) & 0xFF == 6
    return custom_mode == ARDUPILOT_GUIDED

"""What ``swarmfield fly`` knows of each vehicle it flies, and the limits it judges them by.

:class:`FlownVehicle` is one agent's vehicle as the bridge sees it (its last state, its link's
health, why it left the command stream); :func:`check_telemetry` is the telemetry envelope.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FlownVehicle",
    "FAILSAFES",
    "IGNORED",
    "RETRIES",
    "POSITION_LIMIT",
    "SPEED_LIMIT",
    "MAX_LAG",
    "STAMP_BACK",
    "STAMP_JUMP",
    "check_telemetry",
]

#: What the bridge does to a vehicle whose link went silent or whose telemetry is a fault.
FAILSAFES = ("hold", "brake", "land")

#: Frames the bridge reads but takes as no vehicle's state or ack, by reason (the report's ``ignored``):
#: before the vehicle's first autopilot HEARTBEAT, from another component of its system (any but
#: that heartbeat's), and
#: (lockstep) a state stamped ahead of the next tick or behind the last one taken.
IGNORED = ("before_heartbeat", "other_component", "stamp")

#: Tries of a command a vehicle refuses, before it is reported and left out.
RETRIES = 3
TAKEOVER_BEATS = 3  # heartbeats in a row that say another mode or disarmed: a take-over
TAKEOVER_WINDOW = 0.5  # s: or two of them this far apart
MAV_RESULT_IN_PROGRESS = 5  # mavlink/mavlink message_definitions/v1.0/common.xml, MAV_RESULT
IN_PROGRESS_TIMEOUT = 3.0  # s an IN_PROGRESS command's final ACK is waited for, from its first IN_PROGRESS

#: The telemetry envelope: a position component beyond this many metres from the local frame's
#: origin, or a velocity component beyond this many m/s, is a fault of the vehicle, not a state.
POSITION_LIMIT = 1.0e6
SPEED_LIMIT = 1.0e3

#: Real time: a state stamped more than this many s behind the vehicle's last one is a reboot of
#: its autopilot (a fault); less far behind, a datagram out of order (not taken, ``ignored.stamp``).
STAMP_BACK = 0.25
#: Real time: a state whose stamp advanced this many s more than the wall clock did since the
#: last one is a fault (a clock jump): no datagram is delayed that long on a live link.
STAMP_JUMP = 1.0

#: Real time: a tick that begins more than this late (wall s) slips the schedule instead of being
#: caught up by a burst of ticks (``clock_slips`` in the report), as ``sim-vehicle``'s clock does.
MAX_LAG = 0.1

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_LAND = 21
POSITION_ONLY = 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048  # hold: use the position


def check_telemetry(position_ned, velocity_ned) -> str | None:
    """Why a reported state is a fault (not finite, or outside the envelope), or None when it is a state."""
    p = np.asarray(position_ned, dtype=np.float64)
    v = np.asarray(velocity_ned, dtype=np.float64)
    if not (np.isfinite(p).all() and np.isfinite(v).all()):
        return "position or velocity not finite"
    if np.abs(p).max() > POSITION_LIMIT:
        return f"position beyond {POSITION_LIMIT:g} m"
    if np.abs(v).max() > SPEED_LIMIT:
        return f"velocity beyond {SPEED_LIMIT:g} m/s"
    return None


@dataclass
class FlownVehicle:
    index: int
    link: int
    sysid: int | None
    x: np.ndarray | None = None
    v: np.ndarray | None = None
    stamp_ms: int = -1
    heard: float = -np.inf  # wall time of the last message from it
    lost_at: float | None = None
    fault: str | None = None  # why its telemetry or its setpoint is not usable
    fault_at: float | None = None
    refused: str | None = None
    autopilot: str | None = None
    beat: bool = False  # a HEARTBEAT was heard
    unusable: str | None = None  # why its last ODOMETRY could not be read, if it could not
    stale: bool = False  # lockstep: it missed a tick and is flown on its last state
    compid: int | None = None  # the component of its autopilot: the first HEARTBEAT's (normally 1)
    armed_ack: float | None = None  # wall time its arming was accepted
    confirmed: bool = False  # a HEARTBEAT since then said armed and in the bridge's mode
    left: str | None = None  # why it left the bridge's mode (disarmed, another mode): no longer commanded
    left_at: float | None = None
    doubts: int = 0  # heartbeats in a row saying disarmed or another mode
    doubt_since: float | None = None  # wall time of the first of them
    clocks: dict = field(default_factory=dict)  # real time: message type -> (last stamp ms, wall time taken)

    @property
    def out(self) -> bool:
        """Out of the command stream: sent its failsafe instead."""
        return self.lost_at is not None or self.fault is not None or self.left is not None

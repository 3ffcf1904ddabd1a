"""What a simulated vehicle tells its ground station, and how often (``swarmfield sim-vehicle``).

Streams (MAVLink common.xml; default intervals, wall-clock s): HEARTBEAT 1, SYS_STATUS 0.5,
EXTENDED_SYS_STATE 1, ATTITUDE 0.05, GLOBAL_POSITION_INT 0.2, BATTERY_STATUS 1, HOME_POSITION 2,
and the state message (LOCAL_POSITION_NED, or ODOMETRY with ``--telemetry odometry``) at every
control tick, stamped with the tick's time (what ``fly --lockstep`` waits for). A ground station
changes an interval with MAV_CMD_SET_MESSAGE_INTERVAL (param2: interval in us, 0 the default, -1
off; an interval under :data:`MIN_INTERVAL`, 1 ms, is set to it) and asks for any of them, or AUTOPILOT_VERSION, once
with MAV_CMD_REQUEST_MESSAGE. In lockstep the state message stays on every tick (the bridge
waits for it), and a request to change it is DENIED.

The global position is the local one about the declared home (``--home``: the local NED frame's
origin), on a spherical Earth of radius :data:`EARTH_RADIUS` (flat within a swarm's extent).
"""

from __future__ import annotations

import math
import time

import numpy as np

from swarmfield.mavlink.protocol import AUTOPILOTS, CUSTOM_MODE_ENABLED, SAFETY_ARMED
from swarmfield.version import __version__

__all__ = ["STREAMS", "TICK_MESSAGES", "EARTH_RADIUS", "Streams", "send_message", "global_of"]

#: Message id: (name, default interval s; None: only on request).
STREAMS = {
    0: ("HEARTBEAT", 1.0),
    1: ("SYS_STATUS", 0.5),
    245: ("EXTENDED_SYS_STATE", 1.0),
    30: ("ATTITUDE", 0.05),
    33: ("GLOBAL_POSITION_INT", 0.2),
    147: ("BATTERY_STATUS", 1.0),
    242: ("HOME_POSITION", 2.0),
    148: ("AUTOPILOT_VERSION", None),
}

#: The state messages sent each control tick: LOCAL_POSITION_NED, ODOMETRY.
TICK_MESSAGES = {32: "local_position_ned", 331: "odometry"}

EARTH_RADIUS = 6378137.0  # m, WGS-84 equatorial

#: The fastest stream, s: a shorter interval asked for is set to this (and acknowledged), for every
#: stream, the state message included. The vehicle's loop runs at about 1 kHz.
MIN_INTERVAL = 0.001

#: The longest interval, us: MESSAGE_INTERVAL's interval_us is an int32.
MAX_INTERVAL_US = 2**31 - 1

#: SYS_STATUS sensors: 3-D gyro, accelerometer, magnetometer, absolute pressure, GPS.
SENSORS = 1 | 2 | 4 | 8 | 32
PREARM_CHECK = 268435456  # MAV_SYS_STATUS_PREARM_CHECK: "armable" for MAVSDK's health
#: MAV_SYS_STATUS_GEOFENCE. ArduPilot sets its health bit whenever the fence has not failed, present
#: and enabled or not (ArduPilot libraries/GCS_MAVLink/GCS.cpp, ``GCS::update_sensor_status_flags``,
#: sent by GCS_Common.cpp's SYS_STATUS); MAVProxy's fence module says "fence breach" when it is clear
#: (ArduPilot/MAVProxy MAVProxy/modules/mavproxy_fence.py, ``handle_sys_status``).
GEOFENCE = 1 << 20

#: MAV_PROTOCOL_CAPABILITY: MAVLINK2, SET_POSITION_TARGET_LOCAL_NED, COMMAND_INT, PARAM_FLOAT.
CAPABILITIES = 8192 | 128 | 8 | 2
PARAM_ENCODING = {"px4": 16, "ardupilot": 131072}  # PARAM_ENCODE_BYTEWISE, PARAM_ENCODE_C_CAST


class Streams:
    """One vehicle's stream intervals (s; None off) and when each was last sent (wall clock)."""

    def __init__(self):
        self.interval = {k: v for k, (_, v) in STREAMS.items()}
        self.sent = dict.fromkeys(STREAMS, -np.inf)
        self.tick_interval: float | None = 0.0  # 0: every tick; > 0: wall-clock; None: off

    def set(self, msgid: int, interval_us: float, tick_msgid: int, lockstep: bool) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL; the MAV_RESULT."""
        if not (math.isfinite(interval_us) and -1 <= interval_us <= MAX_INTERVAL_US):
            return 2  # DENIED: MESSAGE_INTERVAL could not even say it
        if -1 < interval_us < 0:
            return 2  # DENIED: -1 is off, 0 the default; nothing between means anything
        if msgid == tick_msgid:
            if lockstep:
                return 2  # the bridge waits for it every tick
            # the floor holds for the state message as for every stream
            every = None if interval_us < 0 else (0.0 if interval_us == 0 else max(MIN_INTERVAL, interval_us * 1e-6))
            self.tick_interval = every
            return 0
        if msgid not in STREAMS:
            return 3  # UNSUPPORTED: a message this vehicle does not send
        if interval_us < 0:
            self.interval[msgid] = None
        elif interval_us == 0:
            self.interval[msgid] = STREAMS[msgid][1]
        else:
            self.interval[msgid] = max(MIN_INTERVAL, interval_us * 1e-6)
        return 0

    def get_us(self, msgid: int, tick_msgid: int, period: float) -> int:
        """MESSAGE_INTERVAL's interval_us: -1 off, 0 not available."""
        if msgid == tick_msgid:
            value = self.tick_interval if self.tick_interval != 0.0 else period
        elif msgid in STREAMS:
            value = self.interval[msgid]
        else:
            return 0
        return -1 if value is None else int(round(value * 1e6))

    def due(self, now: float) -> list[int]:
        """The streams due at wall time ``now`` (marked sent)."""
        out = []
        for msgid, every in self.interval.items():
            if every is not None and now - self.sent[msgid] >= every:
                # On the stream's own grid, so that a due time found a poll late does not lower the
                # rate (50 Hz polled at 1 kHz came out 48 Hz); more than an interval late (a stall,
                # the first send), the grid restarts now rather than sending a burst.
                late = now - self.sent[msgid] >= 2 * every
                self.sent[msgid] = now if late else self.sent[msgid] + every
                out.append(msgid)
        return out


def global_of(ned: np.ndarray, home: tuple[float, float, float]) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a local NED point about ``home`` (lat, lon, alt)."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(ned[0] / EARTH_RADIUS)
    lon = lon0 + math.degrees(ned[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - ned[2]


def send_message(fleet, veh, msgid: int) -> bool:
    """Send message ``msgid`` of vehicle ``veh`` of ``fleet`` now; False if it is none this vehicle sends."""
    mav = veh.link.mav
    i = veh.index
    ms = int(round(fleet.t * 1000)) & 0xFFFFFFFF
    x, v = fleet.ned_state(i)
    roll, pitch, yaw = fleet.attitude(i)
    if msgid == 0:
        base = CUSTOM_MODE_ENABLED | (SAFETY_ARMED if veh.armed else 0) | fleet.mode_flags(veh)
        state = 4 if veh.armed else 3  # MAV_STATE_ACTIVE / STANDBY
        mav.heartbeat_send(2, AUTOPILOTS[fleet.autopilot], base, veh.custom_mode, state)  # MAV_TYPE_QUADROTOR
    elif msgid == 1:
        health = SENSORS | (0 if veh.refuse_arm else PREARM_CHECK) | (GEOFENCE if fleet.autopilot == "ardupilot" else 0)
        pct = fleet.battery(i)
        mav.sys_status_send(
            SENSORS | PREARM_CHECK, SENSORS | PREARM_CHECK, health, 0, int(fleet.voltage(pct) * 1000), -1, int(pct),
            0, 0, 0, 0, 0, 0,
        )  # fmt: skip
    elif msgid == 245:
        mav.extended_sys_state_send(0, fleet.landed_state(veh))  # MAV_VTOL_STATE_UNDEFINED
    elif msgid == 30:
        mav.attitude_send(ms, roll, pitch, yaw, 0.0, 0.0, 0.0)
    elif msgid == 33:
        lat, lon, alt = global_of(x, fleet.home)
        hdg = int(round(math.degrees(yaw) % 360 * 100)) % 36000
        mav.global_position_int_send(
            ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), int(round(-x[2] * 1000)),
            *(int(round(c * 100)) for c in v), hdg,
        )  # fmt: skip
    elif msgid == 147:
        pct = fleet.battery(i)
        cells = [int(fleet.voltage(pct) * 1000)] + [65535] * 9
        mav.battery_status_send(0, 1, 1, 32767, cells, -1, -1, -1, int(pct), 0, 1)  # all, LIPO, charge OK
    elif msgid == 242:
        lat, lon, alt = fleet.home
        mav.home_position_send(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, int(time.time() * 1e6),
        )  # fmt: skip
    elif msgid == 148:
        parts = [int(p) if p.isdigit() else 0 for p in (__version__.split(".") + ["0", "0", "0"])[:3]]
        version = parts[0] << 24 | parts[1] << 16 | parts[2] << 8 | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        mav.autopilot_version_send(
            CAPABILITIES | PARAM_ENCODING[fleet.autopilot], version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            veh.index + 1,
        )  # fmt: skip
    elif msgid in TICK_MESSAGES:
        fleet.send_state(veh)
    else:
        return False
    return True

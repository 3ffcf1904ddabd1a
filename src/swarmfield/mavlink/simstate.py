"""A simulated vehicle's state (:class:`SimVehicle`) and the constants of ``swarmfield sim-vehicle``'s autopilots.

Shared by the mode machine (:mod:`swarmfield.mavlink.simmodes`), the flight physics
(:mod:`swarmfield.mavlink.simflight`) and the fleet (:mod:`swarmfield.mavlink.simvehicle`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmfield.mavlink.simlink import VehicleLink
from swarmfield.mavlink.simtelemetry import Streams

__all__ = ["SimVehicle", "MAX_LAG", "DEFAULT_HOME", "TELEMETRY", "IGNORED", "GROUND", "EVENTS_PER_KIND"]

#: Real time: a tick more than this late (wall s) is not caught up by racing through the owed
#: ticks; the clock slips instead (counted in the report as ``clock_slips``).
MAX_LAG = 0.1

#: The home (lat deg, lon deg, alt m AMSL) when none is declared: PX4 SITL's default home.
DEFAULT_HOME = (47.397742, 8.545594, 488.0)

#: What a simulated vehicle reports of its state each tick (``--telemetry``).
TELEMETRY = ("local_position_ned", "odometry")

GRAVITY = 9.80665  # m/s^2
FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight
EVENTS_PER_KIND = 100  # events of one kind listed in the report; the rest are counted (events_left_out)
TOUCHDOWN_SPEED = 0.1  # m/s: a descent faster than this into the ground is a touchdown
GROUND = 0.0  # scenario z of the ground (the home's altitude), m
ARDUPILOT_LAND_DETECT = 1.0  # s on the ground before ArduCopter's LAND mode disarms
HOLD_CAPTURE = 0.05  # m/s: a hold holds the point where the vehicle's speed fell below this
HOLD_GAIN = 1.0  # 1/s: with the multirotor's tau = 0.3 s, a damping ratio of about 0.9
HOLD_SPEED = 1.0  # m/s
#: A takeoff is over within this many metres below its altitude (then Hold, or GUIDED's hold).
TAKEOFF_REACHED = 0.05
#: m/s^2: the deceleration of a takeoff's climb into its altitude (simflight's _climb).
TAKEOFF_ACCEL = 1.0

#: A commanded takeoff altitude more than this many metres above (or below) home is DENIED:
#: neither autopilot bounds param7, and no multirotor here climbs a kilometre (docs/vehicles.md).
TAKEOFF_LIMIT = 500.0

# MAV_CMD values.
DO_SET_MODE, ARM_DISARM, NAV_LAND, NAV_TAKEOFF = 176, 400, 21, 22
GET_MESSAGE_INTERVAL, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_CAPABILITIES = 510, 511, 512, 520

#: The parameters (0-based: param1 is 0) each command's handling reads, all of which must be
#: finite (or NaN where :data:`NAN_DEFAULT` allows), or the command is DENIED: DO_SET_MODE base,
#: main and sub mode; ARM_DISARM the action and param2 (21196 forces a disarm); the interval commands the message id (and the interval);
#: NAV_TAKEOFF the altitude (param7), where NaN means the default (PX4: MIS_TAKEOFF_ALT).
USED_PARAMS = {
    DO_SET_MODE: (0, 1, 2),
    ARM_DISARM: (0, 1),
    SET_MESSAGE_INTERVAL: (0, 1),
    GET_MESSAGE_INTERVAL: (0,),
    REQUEST_MESSAGE: (0,),
    NAV_TAKEOFF: (6,),
}
#: Used parameters where NaN means "not given" (infinity never does): a takeoff's altitude (PX4:
#: MIS_TAKEOFF_ALT), and arming's param2, which MAVSDK sends as NaN and PX4 reads as no force code.
NAN_DEFAULT = {NAV_TAKEOFF: (6,), ARM_DISARM: (1,)}

#: MAV_MISSION_RESULT values.
MISSION_ACCEPTED, MISSION_NO_SPACE = 0, 4

#: The largest message id (MAVLink 2's are 24 bits).
MAX_MSGID = 2**24 - 1

# MAV_LANDED_STATE values.
ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4

#: Why a setpoint is ignored (or a part of it not flown), the report's keys.
IGNORED = (
    "non_finite", "no_velocity", "frame", "position_not_flown", "acceleration_not_flown", "yaw_rate_not_flown",
    "before_flight",
)  # fmt: skip


@dataclass
class SimVehicle:
    index: int
    link: VehicleLink
    custom_mode: int
    params: dict
    armed: bool = False
    airborne: bool = False  # flying (not on the ground or its pad)
    falling: bool = False  # motors stopped in the air
    setpoint: np.ndarray | None = None  # scenario frame, m/s
    #: the acceleration feed-forward sent with the setpoint (scenario frame, m/s^2), where the model flies one
    feedforward: np.ndarray | None = None
    #: the vehicle's model takes an acceleration feed-forward (RotorPy's SE3Control: its a_ff)
    flies_acceleration: bool = False
    yaw: float = 0.0  # rad, NED
    setpoint_time: float = -np.inf  # own clock, s
    setpoint_stamp_ms: int = -1
    setpoint_wall: float = -np.inf  # wall clock, s
    stopped: bool = False  # ArduPilot GUIDED: stopped after GUID_TIMEOUT
    takeoff_alt: float = 0.0  # scenario z the takeoff climbs to, m
    hold_point: np.ndarray | None = None  # scenario frame, m: where a hold holds (once it has stopped)
    touchdown: float | None = None  # own clock at touchdown, s
    armed_time: float = 0.0  # s armed on the clock (the battery)
    silent_from: float = np.inf
    refuse_arm: bool = False
    streams: Streams = field(default_factory=Streams)
    ignored: dict = field(default_factory=lambda: dict.fromkeys(IGNORED, 0))
    denied: int = 0  # commands refused for non-finite parameters
    malformed: int = 0  # well-formed frames whose fields could not be used

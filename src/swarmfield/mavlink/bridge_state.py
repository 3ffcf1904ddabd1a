"""What ``swarmfield fly`` knows of each vehicle it flies, and the limits it judges them by.

:class:`FlownVehicle` is one agent's vehicle as the bridge sees it (its last state, its link's
health, why it left the command stream); :func:`check_telemetry` is the telemetry envelope.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmfield.scenario.checks import vehicle_params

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
    "STAMP_WRAP",
    "STATE_LAG",
    "check_telemetry",
    "check_motion",
    "drift",
    "envelope",
    "Track",
]

#: What the bridge does to a vehicle whose link went silent or whose telemetry is a fault.
FAILSAFES = ("hold", "brake", "land")

#: Frames the bridge reads but takes as no vehicle's state or ack, by reason (the report's ``ignored``):
#: before the vehicle's first autopilot HEARTBEAT, from another component of its system (any but
#: that heartbeat's), and
#: a state stamped ahead of the next tick or behind the last one taken (lockstep), or (real time)
#: out of order or repeating the last stamp, and an ODOMETRY whose pose or velocity frame has no
#: NED form (``frame``), and a COMMAND_ACK addressed to another ground station (``ack_not_ours``).
IGNORED = ("before_heartbeat", "other_component", "stamp", "frame", "ack_not_ours")

#: The bridge's own system and component ids (a ground station's, MAV_COMP_ID_MISSIONPLANNER).
GCS_SYSID, GCS_COMPID = 255, 190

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
#: LOCAL_POSITION_NED's time_boot_ms is a uint32: it wraps to 0 after this many ms (49.7 days).
STAMP_WRAP = 1 << 32
#: Real time: a vehicle's telemetry is judged by its age. Each message type's stamps, against the
#: wall time each state is taken, give the vehicle's clock offset; its best (least) value is the
#: link's own latency, a constant offset of the clocks included. A state taken more than STATE_LAG s
#: (plus one control period: states are read once a tick) later than that best offset says, on
#: every state for LAG_HOLD s, is a fault of the vehicle: its link queues (a flood ahead of its
#: datagrams, a buffering radio), and a law flown on it would chase where the vehicle was. The best
#: offset creeps up LAG_LEAK s a second, so that a clock slower than the wall's (a crystal's 10^-4)
#: or a simulated vehicle whose clock slipped on a busy machine is forgiven, not a lag; a latency
#: that builds faster than that is caught once it is STATE_LAG.
STATE_LAG = 0.25
LAG_HOLD = 0.1
LAG_LEAK = 0.01

#: Real time: a tick that begins more than this late (wall s) slips the schedule instead of being
#: caught up by a burst of ticks (``clock_slips`` in the report), as ``sim-vehicle``'s clock does.
MAX_LAG = 0.1

#: The ``land`` failsafe: MAV_CMD_NAV_LAND is sent again every LAND_RETRY s until it is accepted,
#: at most LAND_TRIES times, and velocity 0 streamed until the vehicle says it lands (a HEARTBEAT
#: in its land mode, or EXTENDED_SYS_STATE landed_state LANDING or ON_GROUND). After the flight's
#: last tick the bridge waits at most LAND_WAIT s for that.
LAND_RETRY = 0.5
LAND_TRIES = 6
LAND_WAIT = 3.0
#: The end of a flight: velocity 0 is streamed to every vehicle still flown until it reports a
#: speed below HOLD_SPEED (it holds), for at most BRAKE_TIME s.
BRAKE_TIME = 2.0
HOLD_SPEED = 0.3  # m/s

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_LAND = 21
POSITION_ONLY = 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048  # hold: use the position


#: The plausibility envelope of a reported state (:func:`envelope`, :func:`check_motion`): the
#: scenario's declared vehicle limits times this margin, plus the slack below (an EKF reset moves a
#: reported position by a few metres; gusts and estimator noise add to the velocity).
ENVELOPE_MARGIN = 2.0
SPEED_SLACK = 2.0  # m/s
JUMP_SLACK = 5.0  # m
VELOCITY_STEP_SLACK = 2.0  # m/s
#: How fast (s) the position's departure from its integrated velocity is forgiven (:func:`drift`):
#: one estimator reset of up to JUMP_SLACK is taken, a second one within a few of these s is not,
#: and a position running away from its velocity by more than JUMP_SLACK / DRIFT_TAU m/s is a fault.
DRIFT_TAU = 5.0


def envelope(scn) -> tuple[float, float]:
    """The fastest speed (m/s) and acceleration (m/s^2) a reported state may show for ``scn``'s vehicles.

    The vehicles' declared limits (``VehicleModel.limits``: the largest over the scenario's vehicles,
    horizontal and vertical together) times :data:`ENVELOPE_MARGIN`, plus the slack; when a vehicle
    declares none, only the telemetry envelope's :data:`SPEED_LIMIT`.
    """
    speeds, accels = [], []
    for spec in scn.swarm.vehicles:
        model, params = vehicle_params(spec, "swarm.vehicle")
        limits = model.limits(params)
        if limits is None:
            return SPEED_LIMIT, np.inf
        speeds.append(limits[0])
        accels.append(limits[1])
    return ENVELOPE_MARGIN * max(speeds) + SPEED_SLACK, ENVELOPE_MARGIN * max(accels)


def check_motion(x_was, v_was, x, v, dt: float, speed: float, accel: float) -> str | None:
    """Why a state cannot follow the last one ``dt`` s earlier for a vehicle of that envelope (None: it can)."""
    s = float(np.linalg.norm(v))
    if s > speed:
        return f"speed {s:.3g} m/s beyond the vehicle's envelope ({speed:.3g} m/s)"
    if x_was is None or v_was is None:
        return None
    jump = float(np.linalg.norm(np.asarray(x) - x_was))
    reach = max(s, float(np.linalg.norm(v_was)), speed) * dt + JUMP_SLACK
    if jump > reach:
        return f"position jumped {jump:.3g} m in {dt:.3g} s (at most {reach:.3g} m for the vehicle's envelope)"
    step = float(np.linalg.norm(np.asarray(v) - v_was))
    if np.isfinite(accel) and step > accel * dt + VELOCITY_STEP_SLACK:
        return f"velocity changed {step:.3g} m/s in {dt:.3g} s (beyond the vehicle's {accel:.3g} m/s^2)"
    return None


def drift(d_was, x_was, v_was, x, v, dt: float, accel: float) -> np.ndarray:
    """How far (m, a vector) a vehicle's reported positions ran from what its reported velocities integrate.

    Each step adds the part of ``x - x_was - (v_was + v) dt / 2`` (the trapezoid's residual) beyond
    what the envelope's acceleration ``accel`` allows a true trajectory (``accel dt^2 / 2``), and
    the sum is forgiven with time constant :data:`DRIFT_TAU`: a reset of a few metres (a step of
    the residual) is forgiven within seconds, whereas a slack granted afresh at each state would
    let a position run away by that slack at every state. A vehicle with no declared acceleration
    limit cannot be judged so (zero).
    """
    if not np.isfinite(accel):
        return np.zeros(3)
    r = np.asarray(x, dtype=np.float64) - x_was - 0.5 * (np.asarray(v, dtype=np.float64) + v_was) * dt
    n = float(np.linalg.norm(r))
    allow = 0.5 * accel * dt * dt
    r = r * (max(n - allow, 0.0) / n) if n > 0.0 else r
    return np.asarray(d_was, dtype=np.float64) * float(np.exp(-dt / DRIFT_TAU)) + r


@dataclass
class Track:
    """The last state taken from one message type of a vehicle (stamps compare within one type)."""

    x: np.ndarray
    v: np.ndarray
    stamp_ms: int
    wall: float  # monotonic time it was taken
    drift: np.ndarray  # :func:`drift` so far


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
    land: str | None = None  # the land failsafe: sent, accepted, landing (confirmed), refused, no answer
    land_tries: int = 0
    land_sent: float = -np.inf  # wall time of its last MAV_CMD_NAV_LAND
    land_result: int | None = None  # the last COMMAND_ACK result for it
    state_kind: str | None = None  # the message its last state came in
    tracks: dict = field(default_factory=dict)  # message type -> Track: its last state of that type
    frozen: bool = False  # real time: its last state repeated the stamp before it (a clock standing still)
    clocks: dict = field(default_factory=dict)  # real time: message type -> (last stamp ms, wall time taken)
    lags: dict = field(default_factory=dict)  # real time: message type -> its telemetry age's bookkeeping (_lag)

    @property
    def out(self) -> bool:
        """Out of the command stream: sent its failsafe instead."""
        return self.lost_at is not None or self.fault is not None or self.left is not None

"""Simulated MAVLink vehicles (``swarmfield sim-vehicle``): swarmfield's vehicle model behind a UDP link each.

Vehicle i (0-based) listens on 127.0.0.1:``port`` + i as system id i + 1, component 1
(:mod:`swarmfield.mavlink.simlink`), and behaves as the autopilot named by ``--autopilot`` does
(the sources are cited in docs/vehicles.md):

- **Modes.** Requests are decoded as the autopilot decodes them (:mod:`swarmfield.mavlink.autopilot`).
  A PX4 vehicle accepts OFFBOARD only while setpoints arrive (the last one younger than
  COM_OF_LOSS_T, ``setpoint_timeout``); an ArduPilot one accepts GUIDED at once.
- **Setpoints.** SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (or LOCAL_OFFSET_NED, the
  same axes for a velocity) with the three velocity components used; ignored fields are never read.
  The velocity is the model's setpoint; a position, acceleration or yaw rate also given is not
  flown (the model tracks a velocity) and is counted; a yaw is taken at once. A setpoint with a
  non-finite velocity, none, or another frame is ignored and counted.
- **Offboard loss.** PX4: past COM_OF_LOSS_T without a setpoint the vehicle leaves OFFBOARD for
  COM_OBL_RC_ACT's mode (5 Hold, the default here; 4 Land) and the heartbeat says so; later
  setpoints do not bring it back, a new mode request does. ArduPilot: past GUID_TIMEOUT the vehicle
  stops in GUIDED, and flies on when setpoints come again (ArduCopter mode_guided.cpp).
- **Arming.** MAV_CMD_COMPONENT_ARM_DISARM. A disarm on the ground stops the motors; in the air it
  is refused (PX4 TEMPORARILY_REJECTED, ArduPilot FAILED) unless forced (param2 = 21196): the
  motors stop and the vehicle falls.
- **Takeoff and land.** MAV_CMD_NAV_TAKEOFF climbs at MPC_TKO_SPEED to param7 (PX4: AMSL, NaN
  for MIS_TAKEOFF_ALT above home; ArduPilot: m above home, in GUIDED only), then holds. MAV_CMD_NAV_LAND
  (or the LAND mode) descends at MPC_LAND_SPEED to the ground (scenario z = 0, the home's
  altitude), where the landed state becomes ON_GROUND and the motors stop COM_DISARM_LAND s later
  (ArduPilot: 1 s, its land detector).
- **Telemetry**, parameters and the rest of the ground station's protocol:
  :mod:`swarmfield.mavlink.simtelemetry`, :meth:`SimFleet._handle`.

Physics: the scenario's vehicle model (``swarm.vehicle``, which must track a velocity setpoint:
``multirotor``), integrated as a run integrates it; the setpoint is held until the next one. The
simulated clock starts, at 0, when every vehicle that can be armed is armed and flying under a
command (OFFBOARD/GUIDED, a takeoff or a landing): the swarm then flies the scenario from its start
positions and velocities, and the comparison with ``swarmfield run`` starts from the same state.
Before that the vehicles wait where they start. With ``lockstep`` the clock advances a tick only
once every vehicle flying on setpoints with a live link has its setpoint for the tick (wall-clock
bound ``lockstep_wait``): deterministic, and as fast as the two processes go; without it, the
clock runs at ``speed`` times real time from the instant it starts (a tick more than
:data:`MAX_LAG` late slips the clock rather than racing through the owed ticks).

``silence`` cuts a vehicle's link both ways from a given time, to test link loss.
"""

from __future__ import annotations

import json
import math
import os
import struct
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.plant import Plant
from swarmfield.engine.stepper import sampled
from swarmfield.errors import ScenarioError
from swarmfield.mavlink.autopilot import (
    ACCEPTED,
    DENIED,
    FAILED,
    PARAM_CHECKS,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    ardupilot_mode_for,
    decode_mode_request,
    decode_param,
    encode_param,
    initial_mode,
    mode_name,
    nav_of,
    parameters,
    px4_mode_for,
)
from swarmfield.mavlink.protocol import AUTOPILOTS, from_ned, px4_main_sub, to_ned
from swarmfield.mavlink.simlink import VehicleLink
from swarmfield.mavlink.simtelemetry import STREAMS, Streams, send_message
from swarmfield.registry import INTEGRATORS, VEHICLES
from swarmfield.runtime import stop_requested
from swarmfield.scenario.generators import build_swarm

__all__ = ["SimFleet", "check_vehicle_model", "MAX_LAG", "DEFAULT_HOME", "TELEMETRY"]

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
IGNORED = ("non_finite", "no_velocity", "frame", "position_not_flown", "acceleration_not_flown", "yaw_rate_not_flown")


def _write_json(path: Path, value) -> None:
    """``value`` as JSON at ``path``, whole or not at all: through a temporary file of a unique name in
    the same folder, created exclusively (nothing planted there is written through), then renamed."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(value))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def check_vehicle_model(scn: Scenario) -> None:
    """A simulated MAVLink vehicle tracks velocity setpoints: every model of the scenario must
    (``VehicleModel.tracks_setpoint``: ``multirotor``)."""
    kinds = {v.type for v in scn.swarm.vehicles}
    if not all(VEHICLES.get(k, "swarm.vehicle").tracks_setpoint for k in kinds):
        able = ", ".join(repr(n) for n, cls in VEHICLES.items() if cls.tracks_setpoint)
        raise ScenarioError(
            "swarm.vehicle", f"a MAVLink vehicle tracks velocity setpoints: use {able} (got {sorted(kinds)})"
        )


@dataclass
class _Vehicle:
    index: int
    link: VehicleLink
    custom_mode: int
    params: dict
    armed: bool = False
    airborne: bool = False  # flying (not on the ground or its pad)
    falling: bool = False  # motors stopped in the air
    setpoint: np.ndarray | None = None  # scenario frame, m/s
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


def _body_rotation(i: int):
    """Vehicle i's fixed attitude with ``--telemetry odometry`` (scipy's rotations, not the bridge's own)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", [0.7 * (i + 1), -0.2, 0.1])  # yaw, pitch, roll


class SimFleet:
    """N simulated vehicles (module docstring).

    Parameters
    ----------
    scn : the scenario (its swarm, vehicle model, dt and duration; its control period is the tick).
    port : vehicle i listens on 127.0.0.1:port + i.
    autopilot : ``"px4"`` or ``"ardupilot"``.
    lockstep, speed : the clock (module docstring).
    silence : {agent: time}: the link goes silent both ways from that time (s).
    refuse_arm : agents that deny arming (their health says not armable).
    setpoint_timeout : the offboard-loss timeout, s (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT).
    telemetry : ``"local_position_ned"`` or ``"odometry"``. With odometry vehicle i's attitude is
        fixed: yaw 0.7 (i + 1) rad, pitch -0.2 rad, roll 0.1 rad, so that every axis of the
        rotation is exercised; its velocity is sent on its body axes (FRD), as PX4 sends it.
    home : (lat deg, lon deg, alt m AMSL) of the local frame's origin.
    """

    def __init__(
        self,
        scn: Scenario,
        port: int,
        autopilot: str = "px4",
        lockstep: bool = False,
        speed: float = 1.0,
        silence: dict[int, float] | None = None,
        refuse_arm: tuple[int, ...] = (),
        setpoint_timeout: float = 0.5,
        lockstep_wait: float = 5.0,
        telemetry: str = "local_position_ned",
        home: tuple[float, float, float] = DEFAULT_HOME,
    ):
        check_vehicle_model(scn)
        if autopilot not in AUTOPILOTS:
            raise ScenarioError("--autopilot", f"expected one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        if telemetry not in TELEMETRY:
            raise ScenarioError("--telemetry", f"expected one of {', '.join(TELEMETRY)}, got {telemetry!r}")
        lat, lon, alt = (float(h) for h in home)
        if not (all(map(math.isfinite, (lat, lon, alt))) and abs(lat) < 89.0 and abs(lon) <= 180.0):
            raise ScenarioError("--home", f"expected LAT,LON,ALT with |LAT| < 89 and |LON| <= 180, got {home}")
        self.home = (lat, lon, alt)
        self.scn = sampled(scn)
        self.autopilot = autopilot
        self.telemetry = telemetry
        self.tick_msgid = 32 if telemetry == "local_position_ned" else 331
        self.lockstep = lockstep
        self.speed = float(speed)
        self.setpoint_timeout = float(setpoint_timeout)
        self.lockstep_wait = float(lockstep_wait)
        arrays = build_swarm(self.scn, np.random.default_rng(self.scn.seed))
        self.n = arrays.n
        for i in list(silence or {}) + list(refuse_arm):
            if not 0 <= i < self.n:
                raise ScenarioError("--silence/--refuse-arm", f"agent {i} is not in 0..{self.n - 1}")
        x0, v0 = arrays.positions[None], arrays.velocities[None]
        self.rng = np.random.default_rng(self.scn.seed)
        self.plant = Plant.of(self.scn, 1, self.n, self.scn.dt, self.rng, v0)
        self.y = np.stack([x0, v0, v0])  # positions, velocities, setpoints: the run's state
        self.method = INTEGRATORS.get(self.scn.integrator, "integrator")
        self.hold = int(round(self.scn.controller.sample_period / self.scn.dt))
        self.period = self.hold * self.scn.dt
        self.t = 0.0
        self.started = False
        self.events: list[dict] = []
        self._event_counts: Counter = Counter()  # events listed, by kind
        self.events_left_out: Counter = Counter()  # events past EVENTS_PER_KIND of their kind: counted only
        self.clock_slips = 0
        self._stop = False
        self.vehicles: list[_Vehicle] = []
        try:
            for i in range(self.n):
                self.vehicles.append(
                    _Vehicle(
                        i,
                        VehicleLink(port + i, i + 1),
                        initial_mode(autopilot),
                        parameters(autopilot, setpoint_timeout, i + 1),
                        silent_from=(silence or {}).get(i, np.inf),
                        refuse_arm=i in refuse_arm,
                    )
                )
        except ScenarioError:
            self.close()
            raise
        self._warm_up()

    def _warm_up(self) -> None:
        """One step of a copy of the plant, so that the vehicle models compile before the clock starts
        (a first step that compiles takes seconds, which a real-time clock would owe)."""
        import copy

        plant = copy.deepcopy(self.plant)
        zero = np.zeros((1, self.n, 3))
        y = self.method.step(lambda _t, st: plant.rates(st, zero), 0.0, self.y.copy(), self.scn.dt)
        plant.after_step(y, np.random.default_rng(0))

    # -- state, as the telemetry reads it ----------------------------------------------------------

    origin = np.zeros(3)

    def ned_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle i's local NED position and velocity."""
        return to_ned(self.y[0, 0, i], self.origin), to_ned(self.y[1, 0, i], None)

    def attitude(self, i: int) -> tuple[float, float, float]:
        """Vehicle i's (roll, pitch, yaw), rad: level, heading its last yaw setpoint (the model has no
        attitude); with odometry, the fixed attitude it reports there."""
        if self.telemetry == "odometry":
            yaw, pitch, roll = _body_rotation(i).as_euler("ZYX")
            return float(roll), float(pitch), float(yaw)
        return 0.0, 0.0, self.vehicles[i].yaw

    def battery(self, i: int) -> float:
        """Vehicle i's remaining charge, %: a nominal battery losing 1 % per 6 s armed."""
        return max(0.0, 100.0 - self.vehicles[i].armed_time / 6.0)

    @staticmethod
    def voltage(pct: float) -> float:
        """A 4S battery's voltage at that charge, V."""
        return 14.0 + 2.8 * pct / 100.0

    def landed_state(self, veh: _Vehicle) -> int:
        nav = self._nav(veh)
        if not veh.armed:
            return IN_AIR if veh.falling else ON_GROUND
        climbing = self.autopilot == "ardupilot" and veh.takeoff_alt > self.y[0, 0, veh.index, 2] + 0.05
        if nav == "takeoff" or climbing:
            return TAKEOFF
        if not veh.airborne:
            return ON_GROUND
        return LANDING if nav == "land" else IN_AIR

    def mode_flags(self, veh: _Vehicle) -> int:
        """HEARTBEAT base_mode flags of the mode (beyond custom-mode and armed): PX4 marks its auto and
        offboard modes AUTO | GUIDED | STABILIZE; ArduCopter marks every mode STABILIZE and
        MANUAL_INPUT (stick mixing), and its position-controlled ones GUIDED (ArduCopter
        GCS_Mavlink.cpp, ``GCS_MAVLINK_Copter::base_mode``)."""
        if self.autopilot == "px4":
            return 4 | 8 | 16
        return 64 | 16 | (8 if veh.custom_mode in (4, 5, 16, 17) else 0)

    def send_state(self, veh: _Vehicle) -> None:
        """The tick's state message (LOCAL_POSITION_NED or ODOMETRY)."""
        ms = int(round(self.t * 1000)) & 0xFFFFFFFF
        x, v = self.ned_state(veh.index)
        if self.telemetry == "local_position_ned":
            veh.link.mav.local_position_ned_send(ms, *x, *v)
            return
        rot = _body_rotation(veh.index)
        qx, qy, qz, qw = rot.as_quat()
        v_body = rot.inv().apply(v)
        nan = [float("nan")] + [0.0] * 20  # covariances unknown
        veh.link.mav.odometry_send(
            ms * 1000, 1, 12, *x, [float(qw), float(qx), float(qy), float(qz)], *v_body, 0.0, 0.0, 0.0, nan, nan
        )  # LOCAL_NED pose, BODY_FRD velocity

    # -- the link ----------------------------------------------------------------------------------

    def _live(self, veh: _Vehicle) -> bool:
        return self.t < veh.silent_from

    def _streams(self) -> None:
        now = time.monotonic()
        for veh in self.vehicles:
            if self._live(veh):
                for msgid in veh.streams.due(now):
                    send_message(self, veh, msgid)
                every = veh.streams.tick_interval
                if self.started and every and now - veh.streams.sent.get(self.tick_msgid, -np.inf) >= every:
                    veh.streams.sent[self.tick_msgid] = now
                    self.send_state(veh)

    def _tick_telemetry(self) -> None:
        """The state message of this tick, from every vehicle that sends it each tick."""
        for veh in self.vehicles:
            if self._live(veh) and veh.streams.tick_interval == 0.0:
                self.send_state(veh)

    def _poll(self) -> None:
        for veh in self.vehicles:
            for msg in veh.link.poll():
                if not self._live(veh):  # a cut link: nothing arrives
                    continue
                try:
                    self._handle(veh, msg)
                except (ValueError, TypeError, OverflowError, AttributeError, KeyError, struct.error) as e:
                    # A well-formed frame whose fields this vehicle cannot use: dropped and
                    # counted, as any bad input; it must not stop the vehicle's loop.
                    veh.malformed += 1
                    self._event(veh, "message dropped", f"{msg.get_type()}: {type(e).__name__}")

    def _ack(self, veh: _Vehicle, msg, command: int, result: int) -> None:
        veh.link.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _for_me(self, veh: _Vehicle, msg, component: bool = True) -> bool:
        ok = msg.target_system in (0, veh.index + 1)
        return ok and (not component or getattr(msg, "target_component", 0) in (0, 1))

    def _handle(self, veh: _Vehicle, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(veh, msg):
                self._setpoint(veh, msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_me(veh, msg):
                self._command(veh, msg)
        elif kind == "SET_MODE":
            if self._for_me(veh, msg, component=False):
                if self.autopilot == "px4":  # the receiver splits the HEARTBEAT encoding, then acks as DO_SET_MODE
                    main, sub = px4_main_sub(msg.custom_mode)
                    self._ack(veh, msg, DO_SET_MODE, self._set_mode(veh, msg.base_mode, main, sub))
                else:  # ArduPilot acks the message with its id (11) as the command
                    self._ack(veh, msg, 11, self._set_mode(veh, msg.base_mode, msg.custom_mode, 0.0))
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if self._for_me(veh, msg):
                self._param(veh, msg)
        elif kind in ("MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL"):
            if self._for_me(veh, msg):
                self._mission(veh, msg)
        elif kind == "PING":
            if msg.target_system == 0 and msg.target_component == 0:  # a request (a reply names its target)
                veh.link.mav.ping_send(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request
                veh.link.mav.timesync_send(time.monotonic_ns(), msg.ts1)

    def _mission(self, veh: _Vehicle, msg) -> None:
        """The mission protocol of a vehicle that stores no mission, as PX4 answers it
        (PX4-Autopilot src/modules/mavlink/mavlink_mission.cpp): a list request is MISSION_COUNT 0;
        an upload of more items than it can store (any, here) is MISSION_ACK NO_SPACE, before any
        item is requested; an upload of 0 items, or a clear, is MISSION_ACK ACCEPTED."""
        src, comp, kind = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        mission_type = int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_REQUEST_LIST":
            veh.link.mav.mission_count_send(src, comp, 0, mission_type)
            return
        full = kind == "MISSION_COUNT" and msg.count > 0
        veh.link.mav.mission_ack_send(src, comp, MISSION_NO_SPACE if full else MISSION_ACCEPTED, mission_type)
        if full:
            self._event(veh, "mission refused", f"{msg.count} items: this vehicle stores no mission")

    # -- setpoints ---------------------------------------------------------------------------------

    def _setpoint(self, veh: _Vehicle, msg) -> None:
        mask = int(msg.type_mask)
        if msg.coordinate_frame not in (1, 7):  # MAV_FRAME_LOCAL_NED, LOCAL_OFFSET_NED
            veh.ignored["frame"] += 1
            return
        if mask & (8 | 16 | 32):  # a velocity component ignored: no velocity setpoint
            veh.ignored["no_velocity"] += 1
            return
        v = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
        use_yaw = not mask & 1024
        if not np.isfinite(v).all() or (use_yaw and not math.isfinite(msg.yaw)):
            veh.ignored["non_finite"] += 1
            return
        if (mask & 7) != 7:
            veh.ignored["position_not_flown"] += 1
        if (mask & (64 | 128 | 256)) != (64 | 128 | 256):
            veh.ignored["acceleration_not_flown"] += 1
        if not mask & 2048:
            veh.ignored["yaw_rate_not_flown"] += 1
        if use_yaw:
            veh.yaw = float(msg.yaw)
        veh.setpoint = from_ned(v, None)
        veh.setpoint_time = self.t
        veh.setpoint_stamp_ms = int(msg.time_boot_ms)
        veh.setpoint_wall = time.monotonic()
        if veh.stopped:
            veh.stopped = False
            self._event(veh, "setpoints resumed", "GUIDED flies the new setpoint")

    # -- commands ----------------------------------------------------------------------------------

    def _command(self, veh: _Vehicle, msg) -> None:
        cmd = int(msg.command)
        p = [float(getattr(msg, f"param{k}")) for k in range(1, 5)]
        if msg.get_type() == "COMMAND_INT":
            p += [float(msg.x) * 1e-7, float(msg.y) * 1e-7, float(msg.z)]
        else:
            p += [float(msg.param5), float(msg.param6), float(msg.param7)]
        if any(math.isinf(p[k]) for k in USED_PARAMS.get(cmd, ())) or any(
            math.isnan(p[k]) for k in USED_PARAMS.get(cmd, ()) if k not in NAN_DEFAULT.get(cmd, ())
        ):
            veh.denied += 1
            self._event(veh, "command denied", f"command {cmd}: a non-finite parameter")
            self._ack(veh, msg, cmd, DENIED)
            return
        by_id = (SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE)
        if cmd in by_id and not (p[0] == int(p[0]) and 0 <= p[0] <= MAX_MSGID):
            veh.denied += 1
            self._event(veh, "command denied", f"command {cmd}: {p[0]:g} is no message id")
            self._ack(veh, msg, cmd, DENIED)
            return
        if cmd == DO_SET_MODE:
            result = self._set_mode(veh, p[0], p[1], p[2] if self.autopilot == "px4" else 0.0)
        elif cmd == ARM_DISARM:
            result = self._arm(veh, p[0], p[1])
        elif cmd == NAV_TAKEOFF:
            result = self._takeoff(veh, p[6])
            if result == DENIED and math.isfinite(p[6]):
                veh.denied += 1
                self._event(veh, "command denied", f"takeoff to {p[6]:g} m: beyond {TAKEOFF_LIMIT:g} m of home")
        elif cmd == NAV_LAND:
            result = self._to_nav(veh, "land")
        elif cmd == SET_MESSAGE_INTERVAL:
            result = veh.streams.set(int(p[0]), p[1], self.tick_msgid, self.lockstep)
        elif cmd == GET_MESSAGE_INTERVAL:
            msgid = int(p[0])
            if msgid > 0xFFFF:  # MESSAGE_INTERVAL's message_id is a uint16: none this vehicle sends
                result = UNSUPPORTED
            else:
                veh.link.mav.message_interval_send(msgid, veh.streams.get_us(msgid, self.tick_msgid, self.period))
                result = ACCEPTED
        elif cmd in (REQUEST_MESSAGE, REQUEST_CAPABILITIES):
            msgid = 148 if cmd == REQUEST_CAPABILITIES else int(p[0])
            known = msgid in STREAMS or msgid == self.tick_msgid
            self._ack(veh, msg, cmd, ACCEPTED if known else UNSUPPORTED)
            if known:  # the ack first, then the message (MAVLink's order)
                send_message(self, veh, msgid)
            return
        else:
            result = UNSUPPORTED
        self._ack(veh, msg, cmd, result)

    def _set_mode(self, veh: _Vehicle, base_mode: float, p2: float, p3: float) -> int:
        """A mode request (DO_SET_MODE or SET_MODE) as the autopilot decodes it; the MAV_RESULT."""
        result, mode, why = decode_mode_request(self.autopilot, float(base_mode), float(p2), float(p3))
        if result == ACCEPTED and mode is not None:
            nav = nav_of(self.autopilot, mode)
            if nav == "offboard" and self.autopilot == "px4" and not self._offboard_signal(veh):
                self._event(veh, "mode request", "OFFBOARD refused: no recent setpoint (COM_OF_LOSS_T)")
                return TEMPORARILY_REJECTED
            self._enter(veh, mode)
        elif result == DENIED and why.startswith("a non-finite"):
            veh.denied += 1
            self._event(veh, "command denied", f"mode request: {why}")
        elif why:
            self._event(veh, "mode request", why)
        return result

    def _enter(self, veh: _Vehicle, mode: int, takeoff_amsl: float = float("nan")) -> None:
        nav = nav_of(self.autopilot, mode)
        veh.custom_mode = mode
        veh.stopped = False
        veh.hold_point = None

        if nav == "takeoff":
            self._takeoff_target(veh, takeoff_amsl)

    def _offboard_signal(self, veh: _Vehicle) -> bool:
        """PX4's offboard control signal: the last setpoint younger than COM_OF_LOSS_T (offboardCheck.cpp)."""
        timeout = float(veh.params["COM_OF_LOSS_T"][0])
        if self.started:
            return self.t - veh.setpoint_time <= timeout
        return time.monotonic() - veh.setpoint_wall <= timeout

    def _nav(self, veh: _Vehicle) -> str:
        return nav_of(self.autopilot, veh.custom_mode)

    def _to_nav(self, veh: _Vehicle, nav: str) -> int:
        """Switch to a nav (land, hold) by command; the MAV_RESULT."""
        mode = px4_mode_for(nav) if self.autopilot == "px4" else ardupilot_mode_for(nav, veh.custom_mode)
        self._enter(veh, mode)
        return ACCEPTED

    def _arm(self, veh: _Vehicle, action: float, force: float) -> int:
        refused = TEMPORARILY_REJECTED if self.autopilot == "px4" else FAILED
        if round(action) not in (0, 1) or action != round(action):
            return UNSUPPORTED
        forced = math.isfinite(force) and round(force) == FORCE_DISARM
        if action == 1:
            if veh.refuse_arm:
                self._event(veh, "arming refused", "pre-arm checks fail (--refuse-arm)")
                return refused
            veh.armed = True
            return ACCEPTED
        if not veh.armed:
            return ACCEPTED
        if veh.airborne and not forced:
            self._event(veh, "disarm refused", "in the air (force with param2 = 21196)")
            return refused
        self._disarm(veh, "commanded" + (" (forced)" if forced else ""))
        return ACCEPTED

    def _disarm(self, veh: _Vehicle, why: str) -> None:
        veh.armed = False
        veh.falling = veh.airborne
        veh.airborne = False
        self._event(veh, "disarmed", why + (": the motors stop in the air, it falls" if veh.falling else ""))

    def _takeoff(self, veh: _Vehicle, alt: float) -> int:
        rel = alt - self.home[2] if self.autopilot == "px4" else alt  # PX4: AMSL; ArduPilot: above home
        if math.isfinite(rel) and abs(rel) > TAKEOFF_LIMIT:
            return DENIED
        if self.autopilot == "ardupilot":  # ArduCopter: a takeoff is flown in GUIDED, armed, from the ground
            if not math.isfinite(alt):
                return DENIED
            if veh.custom_mode != 4 or not veh.armed or veh.airborne:
                return FAILED
            veh.takeoff_alt = GROUND + max(0.0, alt)
            veh.custom_mode = 4
            veh.airborne = True
            veh.setpoint = None
            self._event(veh, "takeoff", f"to {veh.takeoff_alt:g} m")
            return ACCEPTED
        self._enter(veh, px4_mode_for("takeoff"), alt)
        return ACCEPTED

    def _takeoff_target(self, veh: _Vehicle, alt_amsl: float) -> None:
        """PX4: param7 is AMSL; NaN takes MIS_TAKEOFF_ALT above home."""
        rel = alt_amsl - self.home[2] if math.isfinite(alt_amsl) else float(veh.params["MIS_TAKEOFF_ALT"][0])
        veh.takeoff_alt = GROUND + max(0.0, rel)
        self._event(veh, "takeoff", f"to {veh.takeoff_alt:g} m")

    # -- parameters --------------------------------------------------------------------------------

    def _param(self, veh: _Vehicle, msg) -> None:
        names = list(veh.params)
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in names:
                self._param_value(veh, name)
            return
        if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0:
            if msg.param_index < len(names):
                self._param_value(veh, names[msg.param_index])
            return
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if name not in veh.params:
            return  # unknown: no answer, as PX4 (the client's request times out)
        if kind == "PARAM_SET":
            entry = veh.params[name]
            value = decode_param(self.autopilot, float(msg.param_value), entry[1])
            check = PARAM_CHECKS.get(name)
            if value is not None and check is not None and check(value):
                entry[0] = value  # this vehicle's own: every parameter is read from its vehicle (_timeout)
            else:
                self._event(veh, "parameter refused", f"{name} = {msg.param_value!r}")
        self._param_value(veh, name)

    def _param_value(self, veh: _Vehicle, name: str) -> None:
        value, kind = veh.params[name]
        veh.link.mav.param_value_send(
            name.encode(),
            encode_param(self.autopilot, value, kind),
            kind,
            len(veh.params),
            list(veh.params).index(name),
        )

    def _event(self, veh: _Vehicle, kind: str, why: str) -> None:
        # A flood of one kind (a GCS hammering a denied command) is counted, not listed: the first
        # EVENTS_PER_KIND of each kind are kept, so memory and --final stay bounded (PX4 counts or
        # rate-limits such messages rather than logging each one).
        if self._event_counts[kind] >= EVENTS_PER_KIND:
            self.events_left_out[kind] += 1
            return
        self._event_counts[kind] += 1
        self.events.append({"t": self.t, "agent": veh.index, "event": kind, "why": why})

    # -- the physics -------------------------------------------------------------------------------

    def _ready(self) -> bool:
        """Every vehicle that can be armed is armed and flying under a command."""
        return all(v.refuse_arm or (v.armed and self._nav(v) in ("offboard", "takeoff", "land")) for v in self.vehicles)

    def _timeout(self, veh: _Vehicle) -> float:
        return float(veh.params["COM_OF_LOSS_T" if self.autopilot == "px4" else "GUID_TIMEOUT"][0])

    def _offboard_loss(self, veh: _Vehicle) -> None:
        if self.t - veh.setpoint_time <= self._timeout(veh):
            return
        if self.autopilot == "px4":
            action = int(veh.params["COM_OBL_RC_ACT"][0])
            nav = "land" if action == 4 else "hold"
            self._enter(veh, px4_mode_for(nav))
            self._event(veh, "failsafe", f"offboard lost (COM_OF_LOSS_T): {mode_name('px4', veh.custom_mode)}")
        elif not veh.stopped and veh.setpoint is not None:
            veh.stopped = True
            self._event(veh, "failsafe", "no setpoint for GUID_TIMEOUT: stopped in GUIDED")

    def _setpoints(self) -> np.ndarray:
        s = np.zeros((self.n, 3))
        for veh in self.vehicles:
            i, nav = veh.index, self._nav(veh)
            if not veh.armed:
                continue
            if nav == "offboard":
                if veh.takeoff_alt > self.y[0, 0, i, 2] + 0.05 and self.autopilot == "ardupilot":
                    s[i, 2] = float(veh.params["PILOT_SPEED_UP"][0]) / 100.0  # ArduCopter's GUIDED takeoff
                    continue
                veh.takeoff_alt = 0.0
                self._offboard_loss(veh)
                if self._nav(veh) == "offboard" and not veh.stopped and veh.setpoint is not None:
                    s[i] = veh.setpoint
                    # a setpoint into the ground (down, on the ground) does not lift it off
                    lifts = bool(veh.setpoint[:2].any()) or veh.setpoint[2] > 0.0
                    veh.airborne |= lifts or self.y[0, 0, i, 2] > GROUND + 0.05
            elif nav == "takeoff":
                veh.airborne = True
                if self.y[0, 0, i, 2] >= veh.takeoff_alt - 0.05:
                    self._enter(veh, px4_mode_for("hold"))
                    veh.hold_point = np.array([*self.y[0, 0, i, :2], veh.takeoff_alt])
                    self._event(veh, "takeoff", "altitude reached: Hold")
                else:
                    s[i, 2] = float(veh.params["MPC_TKO_SPEED"][0])
            elif nav == "land" and veh.airborne:
                speed = self._land_speed(veh)
                s[i, 2] = -speed
            elif nav == "hold" and veh.airborne:
                s[i] = self._hold(veh)
        return s

    def _hold(self, veh: _Vehicle) -> np.ndarray:
        """Hold: brake to a stop (velocity setpoint 0), then hold the point where it stopped (a
        proportional position loop of gain :data:`HOLD_GAIN` on the velocity setpoint, at most
        :data:`HOLD_SPEED`)."""
        i = veh.index
        if veh.hold_point is None:
            if np.linalg.norm(self.y[1, 0, i]) > HOLD_CAPTURE:
                return np.zeros(3)
            veh.hold_point = self.y[0, 0, i].copy()
        s = HOLD_GAIN * (veh.hold_point - self.y[0, 0, i])
        norm = np.linalg.norm(s)
        return s if norm <= HOLD_SPEED else s * (HOLD_SPEED / norm)

    def _land_speed(self, veh: _Vehicle) -> float:
        """The vehicle's own land speed: on PX4 and ArduPilot every vehicle has its own parameters."""
        if self.autopilot == "px4":
            return float(veh.params["MPC_LAND_SPEED"][0])
        return float(veh.params["LAND_SPEED"][0]) / 100.0

    def _advance(self) -> None:
        before = self.y.copy()
        self.y[2, 0] = self._setpoints()
        zero = np.zeros((1, self.n, 3))  # the setpoint is held: the command moves it no further
        for _ in range(self.hold):
            self.y = self.method.step(lambda _t, st: self.plant.rates(st, zero), self.t, self.y, self.scn.dt)
            self.plant.after_step(self.y, self.rng)
        self.t = round(self.t + self.period, 12)
        for veh in self.vehicles:
            self._ground(veh, before)

    def _ground(self, veh: _Vehicle, before: np.ndarray) -> None:
        """What the model does not: motors stopped (on the ground, or falling), and a touchdown."""
        i, T = veh.index, self.period
        if veh.armed:
            veh.armed_time += T
        if not veh.armed:
            x, v = before[0, 0, i].copy(), before[1, 0, i].copy()
            if veh.falling:
                g = np.array([0.0, 0.0, -GRAVITY])
                x, v = x + v * T + 0.5 * g * T * T, v + g * T
                if x[2] <= GROUND:
                    veh.falling = False
                    self._event(veh, "ground impact", f"at {np.linalg.norm(v):.1f} m/s")
                    x[2], v = GROUND, np.zeros(3)
            else:
                v = np.zeros(3)
            self.y[0, 0, i], self.y[1, 0, i], self.y[2, 0, i] = x, v, 0.0
            return
        if self.y[0, 0, i, 2] < GROUND:  # armed and flown into the ground: it stops there, as a vehicle does
            descending = float(self.y[1, 0, i, 2]) < -TOUCHDOWN_SPEED
            self.y[0, 0, i, 2] = GROUND
            self.y[1, 0, i, 2] = max(float(self.y[1, 0, i, 2]), 0.0)
            self.y[2, 0, i, 2] = max(float(self.y[2, 0, i, 2]), 0.0)
            # A planar swarm flies at the ground's altitude (z = 0): its drift below it is no touchdown.
            if veh.airborne and descending and self._nav(veh) != "land":
                # PX4's land detector sets the landed state on ground contact in any mode
                # (PX4-Autopilot src/modules/land_detector/MulticopterLandDetector.cpp); here the
                # contact is the vehicle at the home's altitude, flown down.
                veh.airborne = False
                self._event(veh, "landed", f"touched down in {mode_name(self.autopilot, veh.custom_mode)}")
        if self._nav(veh) != "land":
            veh.touchdown = None
            return
        if veh.airborne and self.y[0, 0, i, 2] <= GROUND:
            veh.airborne = False
            veh.touchdown = self.t
            self._event(veh, "landed", "on the ground")
        if not veh.airborne:
            self.y[0, 0, i, 2] = max(self.y[0, 0, i, 2], GROUND)
            self.y[1, 0, i], self.y[2, 0, i] = 0.0, 0.0
            delay = float(veh.params["COM_DISARM_LAND"][0]) if self.autopilot == "px4" else ARDUPILOT_LAND_DETECT
            if veh.touchdown is None:
                veh.touchdown = self.t
            if self.t - veh.touchdown >= delay - 1e-9:
                self._disarm(veh, "landed (COM_DISARM_LAND)" if self.autopilot == "px4" else "landed")

    def _waiting(self) -> bool:
        """Lockstep: some vehicle flying on setpoints with a live link lacks its setpoint for this tick."""
        ms = int(round(self.t * 1000))
        return any(
            v.armed and self._nav(v) == "offboard" and not v.stopped and self._live(v) and v.setpoint_stamp_ms < ms
            for v in self.vehicles
        )

    # -- the loop ----------------------------------------------------------------------------------

    def _start(self) -> None:
        self.started = True
        for veh in self.vehicles:
            veh.setpoint_time = 0.0
            veh.setpoint_stamp_ms = -1  # the arming stream's setpoints are not tick 0's
            moving = np.linalg.norm(self.y[1, 0, veh.index]) > 0.05 or self.y[0, 0, veh.index, 2] > GROUND + 0.05
            if veh.armed and self._nav(veh) == "offboard" and moving:
                veh.airborne = True  # the scenario starts in flight

    def run(self, until: float | None = None, out: Path | None = None, wall_limit: float = 600.0) -> dict:
        """Serve the vehicles until the clock reaches ``until`` (default the scenario's duration)."""
        until = self.scn.duration if until is None else until
        begun = time.monotonic()
        start_wall = begun
        next_tick = begun
        sent_tick = -1.0
        wait_since = last_sent = begun
        while (
            self.t < until - 1e-9
            and time.monotonic() - begun < wall_limit
            and stop_requested() is None
            and not self._stop
        ):
            self._poll()
            self._streams()
            if not self.started:
                if self._ready():
                    self._start()
                    start_wall = time.monotonic()  # the clock starts now, paced from this instant
                else:
                    if time.monotonic() >= next_tick:
                        self._tick_telemetry()  # the bridge sees the start while it arms the swarm
                        next_tick = time.monotonic() + 0.05
                    time.sleep(0.002)
                    continue
            if sent_tick != self.t:
                self._tick_telemetry()
                sent_tick = self.t
                wait_since = last_sent = time.monotonic()
            if self.lockstep:
                if self._waiting() and time.monotonic() - wait_since < self.lockstep_wait:
                    if time.monotonic() - last_sent > 0.1:  # a vehicle streams its state while it waits
                        self._tick_telemetry()
                        last_sent = time.monotonic()
                    time.sleep(0.0002)
                    continue
            else:
                target = start_wall + (self.t + self.period) / self.speed  # tick k+1 is due at (k+1) T
                now = time.monotonic()
                if now < target:
                    time.sleep(min(0.001, target - now))
                    continue
                if now - target > MAX_LAG:  # stalled (the machine was busy): the clock slips, never races
                    start_wall += now - target
                    self.clock_slips += 1
            self._advance()
        self._tick_telemetry()
        report = self.report()
        if out is not None:
            _write_json(Path(out), report)
        return report

    def report(self) -> dict:
        """The final states, the events and what was ignored, per vehicle."""
        return {
            "t": self.t,
            "positions": self.y[0, 0].tolist(),
            "velocities": self.y[1, 0].tolist(),
            "events": self.events,
            "events_left_out": dict(self.events_left_out),
            "started": self.started,
            "clock_slips": self.clock_slips,
            "armed": [v.armed for v in self.vehicles],
            "modes": [mode_name(self.autopilot, v.custom_mode) for v in self.vehicles],
            "landed_state": [self.landed_state(v) for v in self.vehicles],
            "setpoints_ignored": [{k: n for k, n in v.ignored.items() if n} for v in self.vehicles],
            "commands_denied": [v.denied for v in self.vehicles],
            "messages_dropped": [v.malformed for v in self.vehicles],
            "garbage_datagrams": [v.link.garbage for v in self.vehicles],
            "peers_refused": [v.link.peers_refused for v in self.vehicles],
        }

    def stop(self) -> None:
        """Make :meth:`run` return at its next loop (from another thread)."""
        self._stop = True

    def close(self) -> None:
        for veh in self.vehicles:
            veh.link.close()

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
  for MIS_TAKEOFF_ALT above home; ArduPilot: m above home, in GUIDED only), slowing into that
  altitude without passing it (:meth:`~swarmfield.mavlink.simflight.FlightPhysics._climb`), then
  holds. MAV_CMD_NAV_LAND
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
import time
from collections import Counter
from pathlib import Path

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.dynamics.vehicles.base import takes_feedforward
from swarmfield.engine.plant import Plant
from swarmfield.engine.stepper import sampled
from swarmfield.errors import ScenarioError
from swarmfield.mavlink.autopilot import (
    initial_mode,
    mode_name,
    parameters,
)
from swarmfield.mavlink.protocol import AUTOPILOTS, px4_main_sub, to_ned
from swarmfield.mavlink.simflight import FlightPhysics
from swarmfield.mavlink.simlink import VehicleLink
from swarmfield.mavlink.simmodes import ModeMachine
from swarmfield.mavlink.simstate import (
    DEFAULT_HOME,
    DO_SET_MODE,
    GROUND,
    IN_AIR,
    LANDING,
    MAX_LAG,
    MISSION_ACCEPTED,
    MISSION_NO_SPACE,
    ON_GROUND,
    TAKEOFF,
    TAKEOFF_REACHED,
    TELEMETRY,
    SimVehicle,
)
from swarmfield.mavlink.simtelemetry import send_message
from swarmfield.registry import INTEGRATORS, VEHICLES
from swarmfield.runtime import stop_requested
from swarmfield.scenario.checks import vehicle_params
from swarmfield.scenario.generators import build_swarm
from swarmfield.view.output import new_file_beside

__all__ = ["SimFleet", "check_vehicle_model"]


def _write_json(path: Path, value) -> None:
    """``value`` as JSON at ``path``, whole or not at all: through a temporary file of a unique name in
    the same folder, created exclusively (nothing planted there is written through), then renamed."""
    fd, tmp = new_file_beside(path, ".tmp")  # the user's umask, as every output file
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
    (``VehicleModel.tracks_setpoint``: the first-order ``multirotor``, and RotorPy's quadrotors under
    their SE3 controller, the setpoint its flat output's velocity)."""
    kinds = {v.type for v in scn.swarm.vehicles}
    if not all(VEHICLES.get(k, "swarm.vehicle").tracks_setpoint for k in kinds):
        able = ", ".join(repr(n) for n, cls in VEHICLES.items() if cls.tracks_setpoint)
        raise ScenarioError(
            "swarm.vehicle", f"a MAVLink vehicle tracks velocity setpoints: use {able} (got {sorted(kinds)})"
        )
    for k, spec in enumerate(scn.swarm.vehicles):
        where = "swarm.vehicle" if len(scn.swarm.vehicles) == 1 else f"swarm.vehicle[{k}]"
        model, params = vehicle_params(spec, where)
        model.check_tracking(params, where)


def _body_rotation(i: int):
    """Vehicle i's fixed attitude with ``--telemetry odometry`` (scipy's rotations, not the bridge's own)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", [0.7 * (i + 1), -0.2, 0.1])  # yaw, pitch, roll


#: ENU world axes to NED, and FLU body axes to FRD (RotorPy's body is FLU, its world the scenario's ENU).
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def body_attitude_ned(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw), rad, of a body-to-world quaternion [x, y, z, w] in the scenario's ENU
    with the body FLU (RotorPy's), as MAVLink's ATTITUDE gives them: FRD body to NED."""
    from scipy.spatial.transform import Rotation

    R = _ENU_TO_NED @ Rotation.from_quat(q).as_matrix() @ _FLU_TO_FRD
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    return float(roll), float(pitch), float(yaw)


class SimFleet(ModeMachine, FlightPhysics):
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
        signing_key: bytes | None = None,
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
        self.vehicles: list[SimVehicle] = []
        try:
            for i in range(self.n):
                self.vehicles.append(
                    SimVehicle(
                        i,
                        VehicleLink(port + i, i + 1, signing_key=signing_key),
                        initial_mode(autopilot),
                        parameters(autopilot, setpoint_timeout, i + 1),
                        silent_from=(silence or {}).get(i, np.inf),
                        refuse_arm=i in refuse_arm,
                    )
                )
        except ScenarioError:
            self.close()
            raise
        takes = takes_feedforward(self.scn)
        for veh in self.vehicles:  # a model whose controller takes the command fed forward is sent it
            veh.flies_acceleration = bool(takes[veh.index])
        self._warm_up()

    def _warm_up(self) -> None:
        """One step of a copy of the plant, so that the vehicle models compile before the clock starts
        (a first step that compiles takes seconds, which a real-time clock would owe)."""
        import copy

        plant = copy.deepcopy(self.plant)
        zero = np.zeros((1, self.n, 3))
        y = self.method.step(lambda _t, st: plant.rates(st, zero), 0.0, self.y.copy(), self.scn.dt)
        plant.after_step(y, np.random.default_rng(0), self.y, zero)

    # -- state, as the telemetry reads it ----------------------------------------------------------

    origin = np.zeros(3)

    def ned_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle i's local NED position and velocity."""
        return to_ned(self.y[0, 0, i], self.origin), to_ned(self.y[1, 0, i], None)

    def attitude(self, i: int) -> tuple[float, float, float]:
        """Vehicle i's (roll, pitch, yaw), rad: a RotorPy vehicle's own (its rigid body's); else level,
        heading its last yaw setpoint (the model has no attitude); with odometry, the fixed attitude it
        reports there."""
        q = self._body_quaternion(i)
        if q is not None:
            return body_attitude_ned(q)
        if self.telemetry == "odometry":
            yaw, pitch, roll = _body_rotation(i).as_euler("ZYX")
            return float(roll), float(pitch), float(yaw)
        return 0.0, 0.0, self.vehicles[i].yaw

    def _body_quaternion(self, i: int):
        """Vehicle i's body-to-world quaternion [x, y, z, w] where its model has one (``rotorpy``), else None."""
        if not self.plant.stateful:
            return None
        q, _ = self.plant.body_state(1, self.n)
        return None if np.isnan(q[0, i]).any() else q[0, i]

    def battery(self, i: int) -> float:
        """Vehicle i's remaining charge, %: a nominal battery losing 1 % per 6 s armed."""
        return max(0.0, 100.0 - self.vehicles[i].armed_time / 6.0)

    @staticmethod
    def voltage(pct: float) -> float:
        """A 4S battery's voltage at that charge, V."""
        return 14.0 + 2.8 * pct / 100.0

    def landed_state(self, veh: SimVehicle) -> int:
        nav = self._nav(veh)
        if not veh.armed:
            return IN_AIR if veh.falling else ON_GROUND
        climbing = self.autopilot == "ardupilot" and veh.takeoff_alt > self.y[0, 0, veh.index, 2] + TAKEOFF_REACHED
        if nav == "takeoff" or climbing:
            return TAKEOFF
        if not veh.airborne:
            return ON_GROUND
        return LANDING if nav == "land" else IN_AIR

    def mode_flags(self, veh: SimVehicle) -> int:
        """HEARTBEAT base_mode flags of the mode (beyond custom-mode and armed): PX4 marks its auto and
        offboard modes AUTO | GUIDED | STABILIZE; ArduCopter marks every mode STABILIZE and
        MANUAL_INPUT (stick mixing), and its position-controlled ones GUIDED (ArduCopter
        GCS_Mavlink.cpp, ``GCS_MAVLINK_Copter::base_mode``)."""
        if self.autopilot == "px4":
            return 4 | 8 | 16
        return 64 | 16 | (8 if veh.custom_mode in (4, 5, 16, 17) else 0)

    def send_state(self, veh: SimVehicle) -> None:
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

    def _live(self, veh: SimVehicle) -> bool:
        return self.t < veh.silent_from

    def _streams(self) -> None:
        now = time.monotonic()
        for veh in self.vehicles:
            if self._live(veh):
                for msgid in veh.streams.due(now):
                    send_message(self, veh, msgid)
                every = veh.streams.tick_interval
                # an asked rate holds before the flight's clock starts too, as PX4 streams disarmed:
                # a ground station sets it (MAVSDK's set_rate_position_velocity_ned) before arming
                if every and now - veh.streams.sent.get(self.tick_msgid, -np.inf) >= every:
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

    def _ack(self, veh: SimVehicle, msg, command: int, result: int) -> None:
        veh.link.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _for_me(self, veh: SimVehicle, msg, component: bool = True) -> bool:
        ok = msg.target_system in (0, veh.index + 1)
        return ok and (not component or getattr(msg, "target_component", 0) in (0, 1))

    def _handle(self, veh: SimVehicle, msg) -> None:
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

    def _mission(self, veh: SimVehicle, msg) -> None:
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

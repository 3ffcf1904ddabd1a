"""Simulated MAVLink vehicles (``swarmfield sim-vehicle``): swarmfield's vehicle model behind a UDP link each.

Vehicle i (0-based) listens on 127.0.0.1:``port`` + i as system id i + 1 and speaks the subset of
:mod:`swarmfield.mavlink.protocol`: HEARTBEAT (1 Hz, with its mode and armed flag),
LOCAL_POSITION_NED (or, with ``telemetry="odometry"``, ODOMETRY: its velocity on its own body
axes, forward-right-down, with its attitude, as PX4 sends it) at every control tick, COMMAND_LONG
(set mode, arm, land) answered by
COMMAND_ACK, and velocity setpoints. Its physics are the scenario's vehicle model
(``swarm.vehicle``, which must track a velocity setpoint: ``multirotor``), integrated as a run
integrates it: the received setpoint is the model's setpoint state, held until the next one.

The mode protocol is the autopilot's (``--autopilot``; :mod:`swarmfield.mavlink.autopilot` says how
each decodes a mode request): a PX4 vehicle accepts OFFBOARD only while setpoints arrive (the last
one younger than COM_OF_LOSS_T, ``setpoint_timeout``), an ArduPilot one accepts GUIDED at once;
either arms on MAV_CMD_COMPONENT_ARM_DISARM. The simulated clock starts, at 0, when every vehicle
that can be armed is armed in that mode: the swarm then flies the scenario from its start positions
and velocities, and the comparison with ``swarmfield run`` starts from the same state.

Failsafe: a vehicle in flight whose last setpoint is older than ``setpoint_timeout`` (s of its own
clock; PX4's COM_OF_LOSS_T) brakes (setpoint 0) and reports it. ``silence`` cuts a vehicle's link
both ways from a given time, to test exactly that. With ``lockstep`` the clock advances a tick
only once every armed vehicle with a live link has its setpoint for the tick (wall-clock bound
``lockstep_wait``): deterministic, and as fast as the two processes go; without it, the clock runs
at ``speed`` times real time from the instant it starts (a tick more than :data:`MAX_LAG` late
slips the clock rather than racing through the owed ticks).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.plant import Plant
from swarmfield.engine.stepper import sampled
from swarmfield.errors import ScenarioError
from swarmfield.mavlink.autopilot import (
    ACCEPTED,
    TEMPORARILY_REJECTED,
    decode_mode_request,
    initial_mode,
    nav_of,
)
from swarmfield.mavlink.protocol import (
    AUTOPILOTS,
    CUSTOM_MODE_ENABLED,
    SAFETY_ARMED,
    VELOCITY_ONLY,
    connection,
    from_ned,
    is_offboard,
    px4_main_sub,
    to_ned,
)
from swarmfield.registry import INTEGRATORS
from swarmfield.runtime import stop_requested
from swarmfield.scenario.generators import build_swarm

__all__ = ["SimFleet", "check_vehicle_model", "MAX_LAG"]

#: Real time: a tick more than this late (wall s) is not caught up by racing through the owed
#: ticks; the clock slips instead (counted in the report as ``clock_slips``).
MAX_LAG = 0.1

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_LAND = 21
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2


def check_vehicle_model(scn: Scenario) -> None:
    """A simulated MAVLink vehicle tracks velocity setpoints: the scenario's vehicles must be multirotors."""
    kinds = {v.type for v in scn.swarm.vehicles}
    if kinds != {"multirotor"}:
        raise ScenarioError(
            "swarm.vehicle", f"a MAVLink vehicle tracks velocity setpoints: use 'multirotor' (got {sorted(kinds)})"
        )


@dataclass
class _Vehicle:
    index: int
    conn: object
    armed: bool = False
    custom_mode: int = 0
    setpoint: np.ndarray | None = None
    setpoint_time: float = -np.inf  # own clock, s
    setpoint_stamp_ms: int = -1
    setpoint_wall: float = -np.inf  # wall clock of the last setpoint, s
    failsafe: str | None = None
    silent_from: float = np.inf
    refuse_arm: bool = False
    landing: bool = False


#: What a simulated vehicle reports of its state (``--telemetry``).
TELEMETRY = ("local_position_ned", "odometry")


def _body_velocity(i: int, v_ned: np.ndarray) -> tuple[list[float], np.ndarray]:
    """Vehicle i's fixed attitude as ODOMETRY's q (w, x, y, z: body FRD to NED) and its NED velocity
    on its body axes (scipy's rotations, not the bridge's own: the test compares the two)."""
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_euler("ZYX", [0.7 * (i + 1), -0.2, 0.1])  # yaw, pitch, roll
    x, y, z, w = rot.as_quat()
    return [float(w), float(x), float(y), float(z)], rot.inv().apply(v_ned)


class SimFleet:
    """N simulated vehicles (module docstring).

    Parameters
    ----------
    scn : the scenario (its swarm, vehicle model, dt and duration; its control period is the tick).
    port : vehicle i listens on 127.0.0.1:port + i.
    autopilot : ``"px4"`` or ``"ardupilot"``.
    lockstep, speed : the clock (module docstring).
    silence : {agent: time}: the link goes silent both ways from that time (s).
    refuse_arm : agents that deny arming.
    setpoint_timeout : the offboard-loss failsafe's timeout, s.
    telemetry : ``"local_position_ned"`` or ``"odometry"`` (see the module docstring). Vehicle i's
        attitude is then fixed: yaw 0.7 (i + 1) rad, pitch -0.2 rad, roll 0.1 rad, so that every
        axis of the rotation is exercised.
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
    ):
        check_vehicle_model(scn)
        if autopilot not in AUTOPILOTS:
            raise ScenarioError("--autopilot", f"expected one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        if telemetry not in TELEMETRY:
            raise ScenarioError("--telemetry", f"expected one of {', '.join(TELEMETRY)}, got {telemetry!r}")
        self.scn = sampled(scn)
        self.autopilot = autopilot
        self.telemetry = telemetry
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
        self.vehicles = []
        for i in range(self.n):
            conn = connection(f"udpin:127.0.0.1:{port + i}", "common", source_system=i + 1, source_component=1)
            self.vehicles.append(
                _Vehicle(
                    i,
                    conn,
                    custom_mode=initial_mode(autopilot),
                    silent_from=(silence or {}).get(i, np.inf),
                    refuse_arm=i in refuse_arm,
                )
            )
        self._last_heartbeat = -np.inf
        self.clock_slips = 0
        self._warm_up()

    def _warm_up(self) -> None:
        """One step of a copy of the plant, so that the vehicle models compile before the clock starts
        (a first step that compiles takes seconds, which a real-time clock would owe)."""
        import copy

        plant = copy.deepcopy(self.plant)
        zero = np.zeros((1, self.n, 3))
        y = self.method.step(lambda _t, st: plant.rates(st, zero), 0.0, self.y.copy(), self.scn.dt)
        plant.after_step(y, np.random.default_rng(0))

    # -- the link ----------------------------------------------------------------------------------

    def _live(self, veh: _Vehicle) -> bool:
        return self.t < veh.silent_from

    def _heartbeats(self) -> None:
        now = time.monotonic()
        if now - self._last_heartbeat < 1.0:
            return
        self._last_heartbeat = now
        for veh in self.vehicles:
            if not self._live(veh):
                continue
            base = CUSTOM_MODE_ENABLED | (SAFETY_ARMED if veh.armed else 0)
            # MAV_TYPE_QUADROTOR = 2, MAV_STATE_ACTIVE = 4 / STANDBY = 3
            veh.conn.mav.heartbeat_send(2, AUTOPILOTS[self.autopilot], base, veh.custom_mode, 4 if veh.armed else 3)

    def _telemetry(self) -> None:
        ms = int(round(self.t * 1000))
        x = to_ned(self.y[0, 0], self.origin)
        v = to_ned(self.y[1, 0], None)
        for veh in self.vehicles:
            if not self._live(veh):  # a link with no bridge yet drops it (pymavlink sends to known peers)
                continue
            i = veh.index
            if self.telemetry == "local_position_ned":
                veh.conn.mav.local_position_ned_send(ms, *x[i], *v[i])
                continue
            q, v_body = _body_velocity(i, v[i])
            nan = [float("nan")] + [0.0] * 20  # covariances unknown
            veh.conn.mav.odometry_send(
                ms * 1000, 1, 12, *x[i], q, *v_body, 0.0, 0.0, 0.0, nan, nan
            )  # LOCAL_NED pose, BODY_FRD velocity

    def _poll(self) -> None:
        for veh in self.vehicles:
            while True:
                msg = veh.conn.recv_match(blocking=False)
                if msg is None:
                    break
                if not self._live(veh):
                    continue  # the link is cut: nothing arrives
                self._handle(veh, msg)

    def _ack(self, veh: _Vehicle, command: int, result: int) -> None:
        veh.conn.mav.command_ack_send(command, result)

    def _handle(self, veh: _Vehicle, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if (
                msg.target_system not in (0, veh.index + 1)
                or msg.type_mask != VELOCITY_ONLY
                or msg.coordinate_frame != 1
            ):
                return  # not for this vehicle, or not the subset it speaks
            veh.setpoint = from_ned(np.array([msg.vx, msg.vy, msg.vz]), None)
            veh.setpoint_time = self.t
            veh.setpoint_stamp_ms = int(msg.time_boot_ms)
            veh.setpoint_wall = time.monotonic()
        elif kind == "COMMAND_LONG" and msg.target_system in (0, veh.index + 1):
            self._command(veh, msg)
        elif kind == "SET_MODE" and msg.target_system in (0, veh.index + 1):
            if self.autopilot == "px4":  # the receiver splits the HEARTBEAT encoding, then acks as DO_SET_MODE
                main, sub = px4_main_sub(msg.custom_mode)
                self._ack(veh, MAV_CMD_DO_SET_MODE, self._set_mode(veh, msg.base_mode, main, sub))
            else:  # ArduPilot acks the message with its id (11) as the command
                self._ack(veh, 11, self._set_mode(veh, msg.base_mode, msg.custom_mode, 0.0))

    def _set_mode(self, veh: _Vehicle, base_mode: float, p2: float, p3: float) -> int:
        """A mode request (DO_SET_MODE or SET_MODE) as the autopilot decodes it; the MAV_RESULT."""
        result, mode, why = decode_mode_request(self.autopilot, float(base_mode), float(p2), float(p3))
        if result == ACCEPTED and mode is not None:
            nav = nav_of(self.autopilot, mode)
            if nav == "offboard" and self.autopilot == "px4" and not self._offboard_signal(veh):
                return TEMPORARILY_REJECTED  # PX4: no OFFBOARD without a recent setpoint
            veh.custom_mode = mode
            veh.failsafe = None
        elif why:
            self._event(veh, "mode request", why)
        return result

    def _offboard_signal(self, veh: _Vehicle) -> bool:
        """PX4's offboard control signal: the last setpoint younger than COM_OF_LOSS_T (offboardCheck.cpp)."""
        if self.started:
            return self.t - veh.setpoint_time <= self.setpoint_timeout
        return time.monotonic() - veh.setpoint_wall <= self.setpoint_timeout

    def _command(self, veh: _Vehicle, msg) -> None:
        cmd = msg.command
        if cmd == MAV_CMD_DO_SET_MODE:
            self._ack(veh, cmd, self._set_mode(veh, msg.param1, msg.param2, msg.param3))
        elif cmd == MAV_CMD_COMPONENT_ARM_DISARM:
            if veh.refuse_arm and msg.param1 == 1:
                self._ack(veh, cmd, MAV_RESULT_DENIED)
            else:
                veh.armed = msg.param1 == 1
                self._ack(veh, cmd, MAV_RESULT_ACCEPTED)
        elif cmd == MAV_CMD_NAV_LAND:
            veh.landing = True
            self._event(veh, "land", "commanded")
            self._ack(veh, cmd, MAV_RESULT_ACCEPTED)
        else:
            self._ack(veh, cmd, 3)  # MAV_RESULT_UNSUPPORTED

    def _event(self, veh: _Vehicle, kind: str, why: str) -> None:
        self.events.append({"t": self.t, "agent": veh.index, "event": kind, "why": why})

    # -- the physics -------------------------------------------------------------------------------

    def _flying(self, veh: _Vehicle) -> bool:
        return veh.armed and is_offboard(self.autopilot, CUSTOM_MODE_ENABLED, veh.custom_mode)

    def _ready(self) -> bool:
        return all(self._flying(v) or v.refuse_arm for v in self.vehicles)

    def _setpoints(self) -> np.ndarray:
        s = np.array(self.y[2, 0])
        for veh in self.vehicles:
            i = veh.index
            if not self._flying(veh) or veh.landing:
                s[i] = 0.0 if veh.landing or veh.refuse_arm else s[i]
                if veh.landing:
                    s[i, 2] = -1.0  # descend at 1 m/s
                continue
            stale = self.t - veh.setpoint_time > self.setpoint_timeout
            if stale and veh.failsafe is None:
                veh.failsafe = "brake"
                self._event(veh, "failsafe", "brake: no setpoint for longer than the timeout")
            if veh.failsafe is not None:
                s[i] = 0.0
            elif veh.setpoint is not None:
                s[i] = veh.setpoint
        return s

    def _advance(self) -> None:
        self.y[2, 0] = self._setpoints()
        zero = np.zeros((1, self.n, 3))  # the setpoint is held: the command moves it no further
        for _ in range(self.hold):
            self.y = self.method.step(lambda _t, st: self.plant.rates(st, zero), self.t, self.y, self.scn.dt)
            self.plant.after_step(self.y, self.rng)
        self.t = round(self.t + self.period, 12)

    def _waiting(self) -> bool:
        """Lockstep: some armed vehicle with a live link lacks its setpoint for this tick."""
        ms = int(round(self.t * 1000))
        return any(
            self._flying(v) and self._live(v) and v.failsafe is None and v.setpoint_stamp_ms < ms for v in self.vehicles
        )

    # -- the loop ----------------------------------------------------------------------------------

    origin = np.zeros(3)

    def run(self, until: float | None = None, out: Path | None = None, wall_limit: float = 600.0) -> dict:
        """Serve the vehicles until the clock reaches ``until`` (default the scenario's duration)."""
        until = self.scn.duration if until is None else until
        start_wall = time.monotonic()
        begun = start_wall  # for the wall-clock bound
        next_tick = start_wall
        sent_tick = -1.0
        wait_since = None
        while self.t < until - 1e-9 and time.monotonic() - begun < wall_limit and stop_requested() is None:
            self._poll()
            self._heartbeats()
            if not self.started:
                if self._ready():
                    self.started = True
                    start_wall = time.monotonic()  # the clock starts now, paced from this instant
                    for veh in self.vehicles:
                        veh.setpoint_time = 0.0
                        veh.setpoint_stamp_ms = -1  # the arming stream's setpoints are not tick 0's
                else:
                    if time.monotonic() >= next_tick:
                        self._telemetry()  # the bridge sees the start while it arms the swarm
                        next_tick = time.monotonic() + 0.05
                    time.sleep(0.002)
                    continue
            if sent_tick != self.t:
                self._telemetry()
                sent_tick = self.t
                wait_since = last_sent = time.monotonic()
            if self.lockstep:
                if self._waiting() and time.monotonic() - wait_since < self.lockstep_wait:
                    if time.monotonic() - last_sent > 0.1:  # a vehicle streams its state while it waits
                        self._telemetry()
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
        self._telemetry()
        report = {
            "t": self.t,
            "positions": self.y[0, 0].tolist(),
            "velocities": self.y[1, 0].tolist(),
            "events": self.events,
            "started": self.started,
            "clock_slips": self.clock_slips,
        }
        if out is not None:
            tmp = Path(out).with_suffix(".tmp")
            tmp.write_text(json.dumps(report))
            tmp.replace(out)
        return report

    def close(self) -> None:
        for veh in self.vehicles:
            veh.conn.close()

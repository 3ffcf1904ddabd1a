"""``swarmfield fly``: the scenario's law flying MAVLink vehicles, one link or system id per agent.

At every control tick (the scenario's ``controller.sample_period``) the bridge

1. reads each link within its budget (:mod:`swarmfield.mavlink.reader`: a bounded number of reads
   and frames a tick, whatever the link sends) and takes each vehicle's latest LOCAL_POSITION_NED
   (or ODOMETRY), converted to the scenario's frame (:mod:`swarmfield.mavlink.protocol`: NED on
   the wire, a declared common origin);
2. runs the scenario's controller (:class:`~swarmfield.engine.stepper.Controller`): each agent's
   law with only what that agent senses (its neighbourhood within ``swarm.sensing_range``, the
   sensing model), then the filter and the saturation: an acceleration a_i;
3. moves each vehicle's velocity setpoint as swarmfield's vehicle model does (s' = a, the
   multirotor's anti-windup included) and streams it in SET_POSITION_TARGET_LOCAL_NED, velocity
   only: the value at the middle of the period, which the vehicle holds over the period.

Before the first tick it follows the autopilot's mode protocol (PX4: stream setpoints, then
MAV_CMD_DO_SET_MODE OFFBOARD, then arm; ArduPilot: GUIDED, then arm), with heartbeats at 1 Hz
throughout. A command a vehicle refuses is retried :data:`RETRIES` times, then reported and that
vehicle left out of the command stream (it is still sensed by the others).

A vehicle leaves the command stream, and is sent its failsafe (``hold``: a position setpoint
where it was last seen; ``brake``: velocity 0; ``land``: MAV_CMD_NAV_LAND, retried until accepted,
with velocity 0 streamed until the vehicle says it lands), when

- its link is lost: no telemetry for ``link_timeout`` seconds of the flight's clock;
- its telemetry is a fault: a position or velocity that is not finite or outside the envelope
  (:data:`POSITION_LIMIT`, :data:`SPEED_LIMIT`), a state the vehicle's declared limits cannot
  reach from its last one of either message type (:func:`~swarmfield.mavlink.bridge_state.check_motion`),
  a position that runs away from what its velocity integrates
  (:func:`~swarmfield.mavlink.bridge_state.drift`), or a setpoint
  computed for it is not finite.

Either is an event naming the vehicle; the others sense it where it was last seen, at rest, and
the flight's convergence time is taken over the vehicles flown to the end. An error in the loop
itself sends every vehicle its failsafe before it is raised. Every message sent and received is
logged, raw frames as hex, streamed to disk as the flight goes (:mod:`swarmfield.mavlink.flightlog`).

The parts: the links (:mod:`~swarmfield.mavlink.bridge_links`: opening, a ``udpin`` link locked
to its vehicle, sending), what is read (:mod:`~swarmfield.mavlink.bridge_telemetry`: states,
heartbeats, telemetry clocks, link loss), the mode protocol and failsafes
(:mod:`~swarmfield.mavlink.bridge_arming`), what is known of each vehicle
(:mod:`~swarmfield.mavlink.bridge_state`); this module is the fleet's loop and its report.

Clock: a fixed wall-clock rate, as with real vehicles (the flight's clock is the wall clock); or
``lockstep`` with vehicles that stamp their telemetry with their own clock (``swarmfield
sim-vehicle --lockstep``): tick n waits for the telemetry stamped n T, so the flight is
deterministic and as fast as both sides run. In lockstep the flight's clock is the vehicles':
a link is lost when its stamps fall ``link_timeout`` simulated seconds behind the tick. Wall time
only guards against a dead peer: a vehicle that sends nothing for ``peer_timeout`` wall seconds
while the others report is flown on its last state (and lost once its stamps are that far
behind); a tick at which no vehicle reports for ``peer_timeout`` loses every link still open.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.dynamics.vehicles.base import takes_feedforward
from swarmfield.engine.stepper import Controller, sampled
from swarmfield.errors import ScenarioError
from swarmfield.mavlink.bridge_arming import ModeProtocol
from swarmfield.mavlink.bridge_links import Links, parse_link
from swarmfield.mavlink.bridge_state import FAILSAFES, IGNORED, MAX_LAG, FlownVehicle, envelope
from swarmfield.mavlink.bridge_telemetry import Telemetry
from swarmfield.mavlink.flightlog import FlightLog
from swarmfield.mavlink.protocol import AUTOPILOTS, VELOCITY_ONLY, mode_request, to_ned
from swarmfield.mavlink.reader import LinkReader
from swarmfield.mavlink.signing import signing_counts
from swarmfield.runtime import deferred_stops, stop_requested
from swarmfield.scenario.generators import build_swarm

__all__ = ["Bridge", "dry_run", "SLIP_EVENTS"]

#: Clock slips listed as events; past them they are counted only (``clock_slips``).
SLIP_EVENTS = 20


class Bridge(Links, Telemetry, ModeProtocol):
    """The bridge of the module docstring.

    Parameters
    ----------
    scn : the scenario; links : one address per agent, or one for all with ``sysids``.
    sysids : the system id of each agent (default: whoever answers on each link, and for one agent on
        one link the first autopilot to send a HEARTBEAT, refused where two do); no two alike.
    autopilot : ``"px4"``, ``"ardupilot"`` or ``"auto"`` (from the vehicles' heartbeats).
    origin : (3,) NED point of the vehicles' local frame that is the scenario's origin, m.
    failsafe : the default failsafe and, per agent, its own ({agent: name}).
    link_timeout : s of the flight's clock without telemetry before a link is lost.
    lockstep : the clock (module docstring).
    heartbeat_timeout : s to wait for each vehicle's first heartbeat.
    peer_timeout : lockstep's wall-clock guard against a dead peer, s (module docstring).
    signing_key : a 32-byte MAVLink 2 signing key (:mod:`swarmfield.mavlink.signing`): every frame
        sent is signed, and one unsigned or badly signed is dropped and counted (None: no signing).
    """

    def __init__(
        self,
        scn: Scenario,
        links: list[str],
        sysids: list[int] | None = None,
        autopilot: str = "auto",
        origin=(0.0, 0.0, 0.0),
        failsafe: str = "brake",
        failsafes: dict[int, str] | None = None,
        link_timeout: float = 1.0,
        lockstep: bool = False,
        heartbeat_timeout: float = 5.0,
        peer_timeout: float = 10.0,
        signing_key: bytes | None = None,
    ):
        self.scn = sampled(scn)
        arrays = build_swarm(self.scn, np.random.default_rng(self.scn.seed))
        self.n = arrays.n
        self.links = [parse_link(a) for a in links]
        if not self.links:
            raise ScenarioError("--link", "give one link per agent, or one link and --sysid per agent")
        if sysids is not None and len(sysids) != self.n:
            raise ScenarioError("--sysid", f"the scenario has {self.n} agents but {len(sysids)} system ids were given")
        if len(self.links) == 1 and self.n > 1 and sysids is None:
            raise ScenarioError("--link", f"the scenario has {self.n} agents and one link: give --sysid for each agent")
        if len(self.links) not in (1, self.n):
            raise ScenarioError("--link", f"the scenario has {self.n} agents but {len(self.links)} links were given")
        if len(set(self.links)) != len(self.links):  # two agents on one vehicle would each be half-flown
            twice = sorted({a for a in self.links if self.links.count(a) > 1})
            raise ScenarioError("--link", f"{', '.join(twice)} given more than once: one link per vehicle")
        if sysids is not None and any(not 1 <= s <= 254 for s in sysids):
            raise ScenarioError("--sysid", "vehicles' system ids are 1 to 254 (255 is the bridge's own, a GCS's)")
        if sysids is not None and len(set(sysids)) != len(sysids):
            twice = sorted({s for s in sysids if sysids.count(s) > 1})
            raise ScenarioError("--sysid", f"system id(s) {twice} given to more than one agent: one vehicle each")
        if autopilot not in ("auto", *AUTOPILOTS):
            raise ScenarioError("--autopilot", f"expected auto, {', '.join(AUTOPILOTS)}; got {autopilot!r}")
        for name in [failsafe, *(failsafes or {}).values()]:
            if name not in FAILSAFES:
                raise ScenarioError("--failsafe", f"expected one of {', '.join(FAILSAFES)}, got {name!r}")
        for i in failsafes or {}:
            if not 0 <= i < self.n:
                raise ScenarioError("--failsafe", f"agent {i} is not in 0..{self.n - 1}")
        self.origin = np.asarray(origin, dtype=np.float64).reshape(3)
        self.autopilot = autopilot
        self.failsafe = {i: (failsafes or {}).get(i, failsafe) for i in range(self.n)}
        self.link_timeout = float(link_timeout)
        self.lockstep = lockstep
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.peer_timeout = float(peer_timeout)
        self.x0, self.v0 = arrays.positions, arrays.velocities
        self.controller = Controller(self.scn, self.x0, self.v0)
        self._feeds = takes_feedforward(self.scn)  # the agents sent the command fed forward
        self.period = self.controller.period
        self._digits = len(f"{self.period:.9f}".rstrip("0").split(".")[1]) + 3  # of a time on the period's grid
        self.envelope = envelope(self.scn)  # the speed and acceleration a reported state may show
        self.agents = [
            FlownVehicle(i, 0 if len(self.links) == 1 else i, None if sysids is None else sysids[i])
            for i in range(self.n)
        ]
        self.log = FlightLog()
        self.conns: list = []
        self.readers: list[LinkReader] = []
        self.locks: list = []  # per link: its PeerLock (udpin), DestinationLock (udpout), or None
        if signing_key is not None and len(signing_key) != 32:
            raise ScenarioError("--signing-key", f"a signing key is 32 bytes, got {len(signing_key)}")
        self.signing_key = signing_key
        self._foreign_told: set[int] = set()  # links whose foreign datagrams are an event already
        self._autopilots: dict[int, set[int]] = {}  # link -> the system ids of the autopilots heard on it
        self.sysids_given = sysids is not None
        self.samples: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []  # t, x, v, left out
        self.events: list[dict] = []
        self._heard: dict[int, set[int]] = {}  # link -> the system ids heard on it
        self.started = False  # commands went out: from here on the log is kept, whatever happens
        self.t = 0.0  # the flight's clock at the last tick
        self.complete = False  # the flight ran to its end
        self.clock_slips = 0  # real time: ticks that began more than MAX_LAG late (a busy machine)
        self.worst_lag = 0.0  # real time: the latest any tick began, s
        self.armed_at: float | None = None  # wall time the mode protocol ended: the flight's t = 0
        self._gc_was: bool | None = None  # the collector's state while paused for the flight
        self._setpoints = np.array(self.v0)
        self._hold = np.zeros((self.n, 3))  # what the vehicles are streamed before the flight's clock starts
        self.brake_outcome: dict[int, str] = {}  # the end of the flight: whether each vehicle braked to a hold
        self._flying: list[FlownVehicle] = []
        self._tick = 0  # the tick being flown
        self.ignored: Counter = Counter()  # frames not taken as a vehicle's, by reason (the report's)

    # -- sending and receiving ---------------------------------------------------------------------

    # -- flying ------------------------------------------------------------------------------------

    def fly(self, duration: float | None = None) -> dict:
        """Fly the scenario for ``duration`` (default its own); returns the report.

        Any error raised in the loop first sends every vehicle its failsafe; a stop request (Ctrl-C,
        SIGTERM) brakes every vehicle and returns the report of the flight so far (``complete``
        false); a second one cuts the brake short, and the report still comes back.
        """
        self._pause_gc()  # already paused by arm(), which a flight follows
        try:
            # A signal after the first does not raise here: the first is honoured within a tick, and
            # a second one cuts the brake short (_wind_down) instead of losing the flight's report.
            with deferred_stops():
                return self._fly(duration)
        except BaseException:
            self.failsafe_all()
            raise
        finally:
            self._resume_gc()

    def _fly(self, duration: float | None) -> dict:
        duration = self.scn.duration if duration is None else duration
        ticks = int(round(duration / self.period))
        s = np.array(self._setpoints)
        # The flight's clock starts where the vehicles' does, when the last of them was armed.
        start = self.armed_at if self.armed_at is not None else time.monotonic()
        last_beat = -np.inf
        for k in range(ticks + 1):
            t = self.t = k * self.period
            self._tick = k
            if stop_requested() is not None:  # Ctrl-C or SIGTERM: brake every vehicle, keep the log
                return self._interrupted(t)
            if self.lockstep:
                self._tick_states(k)
                if stop_requested() is not None:  # asked while the tick waited for the vehicles
                    return self._interrupted(t)
            else:
                wait = start + t - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -MAX_LAG:  # stalled (a busy machine): the schedule slips, it never races
                    start -= wait  # through owed ticks, which would stream setpoints on stale states
                    self._slipped(t, -wait)
                self._receive()
                self._check_links(t)
            if time.monotonic() - last_beat >= 1.0:
                self._heartbeat_all()
                last_beat = time.monotonic()
            x = np.array([a.x for a in self.agents])
            v = np.array([np.zeros(3) if a.out else a.v for a in self.agents])  # lost: at rest
            self.samples.append((t, x, v, np.array([a.out for a in self.agents])))
            if k == ticks:
                break
            a_cmd = self.controller.command(x, v, t)
            rate = self.controller.setpoint_rate(a_cmd, v, s)
            # The model's setpoint ramps over the period (s' = a); a vehicle holds what it is sent.
            # Sent: the ramp's value at mid-period, whose hold matches the ramp to second order
            # (the ramp's end would lead the model by half a period).
            held = s + 0.5 * self.period * rate
            s = s + self.period * rate
            for i in np.flatnonzero(~np.isfinite(held).all(axis=1)):
                self._fault(self.agents[i], "setpoint not finite")
                held[i] = s[i] = rate[i] = 0.0
            stamp = int(round(t * 1000))
            # RotorPy's vehicles take the law's acceleration as the feed-forward the setpoint ramps with
            ff = rate if self._feeds.any() else None
            self._stream(held, stamp, [a for a in self._flying if not a.out], ff, self._feeds)
            for a in self._flying:
                if a.out and a.left is None and self.failsafe[a.index] != "land":
                    self._failsafe_setpoints(a, stamp)
            self._tend_landings()
        self.complete = True
        end = [a for a in self._flying if not a.out]
        self._stream(np.zeros((self.n, 3)), int(round(ticks * self.period * 1000)), end)  # brake at the end
        # Real time: the brake streamed until each vehicle holds. Lockstep: the simulated vehicles'
        # clock ends with the scenario, so the brake is sent once; the landings are tended alike.
        self._wind_down(brake=not self.lockstep)
        return self.report()

    def _slipped(self, t: float, late: float) -> None:
        """A tick began ``late`` s after its time, beyond :data:`MAX_LAG`: an event (the first
        :data:`SLIP_EVENTS`; the report counts them all), and the schedule moves on from now."""
        self.clock_slips += 1
        self.worst_lag = max(self.worst_lag, late)
        if self.clock_slips <= SLIP_EVENTS:
            self.events.append({
                "t": t, "agent": -1, "event": "clock slip",
                "why": f"tick {self._tick} began {late:.3f} s late (tolerance {MAX_LAG:g} s): the schedule slipped",
            })  # fmt: skip

    def _interrupted(self, t: float) -> dict:
        self.events.append({"t": t, "agent": -1, "event": "interrupted", "why": "braking every vehicle"})
        self.failsafe_all(brake=True)
        self._wind_down(brake=not self.lockstep)
        return self.report()

    def left_out(self) -> list[FlownVehicle]:
        """The vehicles not flown to the end: lost, at fault, taken over, or that refused to fly."""
        return [a for a in self.agents if a.out or a.refused is not None]

    def left_out_line(self) -> str:
        """The vehicles not flown to the end, in one line ("" when none)."""
        out = self.left_out()

        def why(a: FlownVehicle) -> str:
            if a.refused is not None:
                return f"agent {a.index} (refused {a.refused}; sent its failsafe and a disarm)"
            if a.fault is not None:
                return f"agent {a.index} ({a.fault} at t = {a.fault_at:.3f} s)"
            if a.lost_at is not None:
                return f"agent {a.index} (link lost at t = {a.lost_at:.3f} s)"
            return f"agent {a.index} ({a.left} at t = {a.left_at:.3f} s; no longer commanded)"

        return f"{len(out)} vehicle(s) lost, at fault, taken over or refused: {', '.join(map(why, out))}" if out else ""

    def report(self) -> dict:
        """Convergence time and least distance over the ticks (the metrics' definitions), events, message counts.

        The convergence time is taken over the vehicles flown to the end (not lost, not at fault,
        not refused): a vehicle that left the stream says nothing of how the others converged. The
        least distance is over every vehicle, each where it was last seen.
        """
        eps = self.scn.convergence_tolerance
        vt = np.array(self.scn.targets[-1].velocity, dtype=np.float64)
        kept = np.array([not a.out and a.refused is None for a in self.agents])
        t_c = None
        if self.samples and kept.any():
            bad = [float(np.max(np.sum((v[kept] - vt) ** 2, axis=1))) > eps for _, _, v, _ in self.samples]
            if self.complete and not bad[-1]:
                last_bad = max((k for k, b in enumerate(bad) if b), default=-1)
                t_c = (last_bad + 1) * self.period
        d_min = min(
            float(np.min(np.linalg.norm(x[:, None] - x[None], axis=2)[np.triu_indices(self.n, 1)]))
            for _, x, _, _ in self.samples
        ) if self.n > 1 and self.samples else None  # fmt: skip
        return {
            "convergence_time": t_c,
            "min_distance": d_min,
            "ticks": len(self.samples),
            "control_period": self.period,
            "complete": self.complete,
            # the flight's times are multiples of the control period: printed to its digits, no float noise
            "events": [{**e, "t": round(float(e["t"]), self._digits)} for e in self.events],
            "left_out": [a.index for a in self.left_out()],
            "messages_sent": self.log.sent,
            "messages_received": self.log.received,
            "clock_slips": self.clock_slips,
            "clock_slip_tolerance": MAX_LAG,
            "worst_lag": self.worst_lag,
            "links": [
                {
                    **r.counts(),
                    **(lock.counts() if lock is not None else {}),
                    **({} if (signed := signing_counts(c.mav)) is None else {"signing_dropped": signed}),
                }
                for r, lock, c in zip(self.readers, self.locks, self.conns, strict=False)
            ],
            "ignored": {k: int(self.ignored.get(k, 0)) for k in IGNORED},
            "brake": {str(i): why for i, why in sorted(self.brake_outcome.items())},
            "land": {str(a.index): a.land for a in self.agents if a.land is not None},
        }


def dry_run(scn: Scenario, links: list[str], sysids: list[int] | None, autopilot: str, origin) -> list[str]:
    """What the bridge would send, from the scenario's start as if the vehicles were there: one line each."""
    scn = sampled(scn)
    bridge = Bridge(scn, links, sysids, autopilot if autopilot != "auto" else "px4", origin)
    kind = bridge.autopilot
    lines = [f"# {bridge.n} agents, control period {bridge.period:g} s, autopilot {kind}, origin {origin}"]
    lines.append("HEARTBEAT (GCS) to every link at 1 Hz")
    p1, p2, p3 = mode_request(kind)
    if kind == "px4":
        mode = f"OFFBOARD (param1 {p1:g} = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 {p2:g} = main mode, param3 {p3:g})"
        order = "1 s of setpoints, then"
    else:
        mode = f"GUIDED (param1 {p1:g} = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 {p2:g} = custom mode)"
        order = "then"
    lines.append(f"per vehicle: {order} COMMAND_LONG DO_SET_MODE {mode}, then COMPONENT_ARM_DISARM param1 1")
    a = bridge.controller.command(bridge.x0, bridge.v0, 0.0)
    s = bridge.v0 + bridge.period * bridge.controller.setpoint_rate(a, bridge.v0, bridge.v0)
    v = to_ned(s, None)
    for ag in bridge.agents:
        target = bridge.links[ag.link] + ("" if ag.sysid is None else f" system {ag.sysid}")
        lines.append(
            f"t=0: SET_POSITION_TARGET_LOCAL_NED to {target}: frame LOCAL_NED, type_mask {VELOCITY_ONLY}, "
            f"velocity NED ({v[ag.index, 0]:.6g}, {v[ag.index, 1]:.6g}, {v[ag.index, 2]:.6g}) m/s"
        )
    return lines

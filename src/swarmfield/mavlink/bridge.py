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
where it was last seen; ``brake``: velocity 0; ``land``: MAV_CMD_NAV_LAND), when

- its link is lost: no telemetry for ``link_timeout`` seconds of the flight's clock;
- its telemetry is a fault: a position or velocity that is not finite or outside the envelope
  (:data:`POSITION_LIMIT`, :data:`SPEED_LIMIT`), or a setpoint computed for it is not finite.

Either is an event naming the vehicle; the others sense it where it was last seen, at rest, and
the flight's convergence time is taken over the vehicles flown to the end. An error in the loop
itself sends every vehicle its failsafe before it is raised. Every message sent and received is
logged to a Parquet file, raw frames as hex.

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

import gc
import os
import re
import socket
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.stepper import Controller, sampled
from swarmfield.errors import ScenarioError
from swarmfield.mavlink.protocol import (
    AUTOPILOTS,
    SAFETY_ARMED,
    VELOCITY_ONLY,
    connection,
    from_ned,
    is_offboard,
    mode_request,
    odometry_velocity_ned,
    to_ned,
)
from swarmfield.mavlink.reader import LinkReader, safe_json
from swarmfield.runtime import stop_requested
from swarmfield.scenario.generators import build_swarm

__all__ = [
    "Bridge",
    "parse_link",
    "FAILSAFES",
    "RETRIES",
    "POSITION_LIMIT",
    "SPEED_LIMIT",
    "MAX_LAG",
    "dry_run",
    "check_telemetry",
    "IGNORED",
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

#: Real time: a tick that begins more than this late (wall s) slips the schedule instead of being
#: caught up by a burst of ticks (``clock_slips`` in the report), as ``sim-vehicle``'s clock does.
MAX_LAG = 0.1

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_LAND = 21
POSITION_ONLY = 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048  # hold: use the position

_LINK = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):([A-Za-z0-9_.\-]+):(\d{1,5})$")


def parse_link(text: str) -> str:
    """A link address as pymavlink takes it (``udpout:127.0.0.1:14540``, ``tcp:host:5760``, ...)."""
    m = _LINK.match(text.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError("--link", f"{text!r} does not parse: expected udpin|udpout|udp|tcp|tcpin:HOST:PORT")
    return text.strip()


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


def _endpoint(conn, address: str):
    """Where a link's frames go (a resolved address), or its address as given where it has none."""
    where = None if getattr(conn, "udp_server", True) else getattr(conn, "destination_addr", None)
    if where:
        try:
            return ("udpout", socket.gethostbyname(where[0]), int(where[1]))
        except OSError:
            return ("udpout", *where)
    try:
        return ("stream", tuple(conn.port.getpeername()))
    except (AttributeError, OSError, TypeError):
        return ("given", address)


@dataclass
class _Agent:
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

    @property
    def out(self) -> bool:
        """Out of the command stream: sent its failsafe instead."""
        return self.lost_at is not None or self.fault is not None or self.left is not None


class _Log:
    """Every message sent and received: written to Parquet when the flight ends (whole, or not at all)."""

    def __init__(self):
        self.rows: list[dict] = []
        self.t0 = time.monotonic()

    def add(self, direction: str, agent: int | None, sysid: int | None, msg_type: str, fields: dict, raw=b"") -> None:
        self.rows.append(
            {
                "wall_s": time.monotonic() - self.t0,
                "direction": direction,
                "agent": -1 if agent is None else agent,
                "sysid": -1 if sysid is None else sysid,
                "type": str(msg_type),
                "fields": safe_json(fields),
                "raw": bytes(raw).hex(),
            }
        )

    def write(self, path: Path, complete: bool, outcome: str) -> None:
        """Write the log; its metadata says whether the flight ran to its end (``swarmfield.complete``)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        columns = ("wall_s", "direction", "agent", "sysid", "type", "fields", "raw")
        table = pa.Table.from_pylist(self.rows) if self.rows else pa.table({c: pa.array([]) for c in columns})
        meta = {b"swarmfield.complete": b"true" if complete else b"false", b"swarmfield.outcome": outcome.encode()}
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
        # A temporary file of a unique name in the same folder, created exclusively (O_EXCL, mode
        # 0600): nothing planted there beforehand, a symlink included, is written through. The
        # rename replaces ``path`` itself, never what a symlink at ``path`` points to.
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                pq.write_table(table, f)
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise


class Bridge:
    """The bridge of the module docstring.

    Parameters
    ----------
    scn : the scenario; links : one address per agent, or one for all with ``sysids``.
    sysids : the system id of each agent (default: whoever answers on each link); no two alike.
    autopilot : ``"px4"``, ``"ardupilot"`` or ``"auto"`` (from the vehicles' heartbeats).
    origin : (3,) NED point of the vehicles' local frame that is the scenario's origin, m.
    failsafe : the default failsafe and, per agent, its own ({agent: name}).
    link_timeout : s of the flight's clock without telemetry before a link is lost.
    lockstep : the clock (module docstring).
    heartbeat_timeout : s to wait for each vehicle's first heartbeat.
    peer_timeout : lockstep's wall-clock guard against a dead peer, s (module docstring).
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
        if sysids is not None and any(not 1 <= s <= 255 for s in sysids):
            raise ScenarioError("--sysid", "system ids are 1 to 255")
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
        self.period = self.controller.period
        self.agents = [
            _Agent(i, 0 if len(self.links) == 1 else i, None if sysids is None else sysids[i]) for i in range(self.n)
        ]
        self.log = _Log()
        self.conns: list = []
        self.readers: list[LinkReader] = []
        self.samples: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []  # t, x, v, left out
        self.events: list[dict] = []
        self._heard: dict[int, set[int]] = {}  # link -> the system ids heard on it
        self.started = False  # commands went out: from here on the log is kept, whatever happens
        self.t = 0.0  # the flight's clock at the last tick
        self.complete = False  # the flight ran to its end
        self.clock_slips = 0  # real time: ticks that began more than MAX_LAG late (a busy machine)
        self.armed_at: float | None = None  # wall time the mode protocol ended: the flight's t = 0
        self._gc_was: bool | None = None  # the collector's state while paused for the flight
        self._setpoints = np.array(self.v0)
        self._flying: list[_Agent] = []
        self._tick = 0  # the tick being flown
        self.ignored: Counter = Counter()  # frames not taken as a vehicle's, by reason (the report's)

    # -- sending and receiving ---------------------------------------------------------------------

    def _send(self, agent: _Agent | None, link: int, kind: str, **fields) -> None:
        conn = self.conns[link]
        try:
            getattr(conn.mav, f"{kind.lower()}_send")(**fields)
        except OSError as err:  # a stream link that broke: logged, the loop goes on (the link will be lost)
            fields = {**fields, "send_error": str(err)}
        self.log.add(
            "sent", None if agent is None else agent.index, None if agent is None else agent.sysid, kind, fields
        )

    def _heartbeat_all(self) -> None:
        for link in range(len(self.conns)):
            # MAV_TYPE_GCS = 6, MAV_AUTOPILOT_INVALID = 8, MAV_STATE_ACTIVE = 4
            self._send(None, link, "HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)

    def _agent_of(self, link: int, sysid: int) -> _Agent | None:
        for a in self.agents:
            if a.link == link and (a.sysid == sysid or (a.sysid is None and len(self.links) > 1)):
                return a
        return None

    def _fault(self, a: _Agent, why: str) -> None:
        """A vehicle's telemetry or setpoint is not usable: it leaves the stream and gets its failsafe."""
        if a.fault is not None:
            return
        a.fault, a.fault_at = why, self.t
        mode = self.failsafe[a.index]
        self.events.append({"t": self.t, "agent": a.index, "event": "fault", "why": why, "failsafe": mode})
        if self.started and a.refused is None and a.left is None:
            self._failsafe_once(a)

    def _state(self, a: _Agent, p_ned, v_ned, stamp_ms: int) -> None:
        if self.lockstep and not a.stamp_ms <= stamp_ms <= self._stamp_bound():
            # Lockstep: a stamp ahead of the next tick, or behind the last one taken, is no state
            # of this flight (a vehicle's clock jumped or restarted). It is not taken, so the
            # vehicle is waited for, flown stale and lost by the wall-clock guard as a silent one.
            self.ignored["stamp"] += 1
            return
        why = check_telemetry(p_ned, v_ned)
        if why is not None:
            self._fault(a, f"telemetry fault: {why}")
            return
        if a.fault is not None:
            return  # a vehicle that once reported a fault stays out: fail closed
        a.x = from_ned(np.asarray(p_ned, dtype=np.float64), self.origin)
        a.v = from_ned(np.asarray(v_ned, dtype=np.float64), None)
        a.stamp_ms = stamp_ms
        a.heard = time.monotonic()  # a link lives on its state messages, not on any frame

    def _stamp_bound(self) -> int:
        """Lockstep: the latest stamp (ms) a state may carry now, the tick after the one being waited for."""
        if not self.started:
            return int(round(self.period * 1000))  # before the flight the vehicles' clock stands at 0
        return int(round((self._tick + 1) * self.period * 1000))

    def _beat(self, a: _Agent, msg) -> None:
        """A HEARTBEAT from a vehicle's autopilot during the flight: has it left the bridge's mode?

        Judged from the first HEARTBEAT that confirms the arming (armed, in OFFBOARD or GUIDED),
        or from 1.5 s after the arming was accepted, whichever comes first (a heartbeat sent just
        before the arming may arrive after its ack). A vehicle that is then disarmed or in another
        mode was taken over (by its pilot, its own failsafe or another ground station): it is an
        event naming it and it is no longer commanded: the bridge does not try to take it back.
        """
        if a.armed_ack is None or a.left is not None or a.out or a.refused is not None:
            return
        armed = bool(msg.base_mode & SAFETY_ARMED)
        ours = is_offboard(a.autopilot, msg.base_mode, msg.custom_mode)
        now = time.monotonic()
        if armed and ours:
            a.confirmed = True
            a.doubts, a.doubt_since = 0, None
            return
        if not a.confirmed and now - a.armed_ack < 1.5:
            return
        # One heartbeat is not enough (a forged or corrupted frame that passes the CRC): the take-over
        # is declared on TAKEOVER_BEATS of them in a row, or on a second one TAKEOVER_WINDOW s after
        # the first, with no heartbeat in between saying armed and in the bridge's mode.
        a.doubts += 1
        if a.doubt_since is None:
            a.doubt_since = now
        if a.doubts < TAKEOVER_BEATS and now - a.doubt_since < TAKEOVER_WINDOW:
            return
        a.left = "disarmed" if not armed else f"left {'OFFBOARD' if a.autopilot == 'px4' else 'GUIDED'}"
        a.left_at = self.t
        self.events.append(
            {"t": self.t, "agent": a.index, "event": "taken over", "why": f"{a.left} (custom_mode {msg.custom_mode})"}
        )
        # Its failsafe once anyway, as a setpoint: harmless to a vehicle someone else flies (PX4
        # and ArduPilot ignore setpoints outside OFFBOARD/GUIDED) and it stops one still in our
        # mode. Never MAV_CMD_NAV_LAND here: that would take the vehicle from whoever has it.
        try:
            if self.failsafe[a.index] == "land":
                self._stream(np.zeros((self.n, 3)), int(round(self.t * 1000)), [a])
            else:
                self._failsafe_setpoints(a, int(round(self.t * 1000)))
        except Exception:  # noqa: BLE001,S110 - the other vehicles' stream matters more
            pass

    def _handle(self, link: int, msg, on_ack) -> None:
        kind = msg.get_type()
        sysid = msg.get_srcSystem()
        self._heard.setdefault(link, set()).add(sysid)
        agent = self._agent_of(link, sysid) if sysid != 0 else None  # 0 is the broadcast id, no vehicle's
        self.log.add("received", None if agent is None else agent.index, sysid, kind, msg.to_dict(), msg.get_msgbuf())
        if agent is None:
            return
        compid = msg.get_srcComponent()
        if agent.compid is None:
            # Its autopilot's component: the first HEARTBEAT from an autopilot (not a GCS, not
            # MAV_AUTOPILOT_INVALID, as a camera or a companion computer says it is).
            if kind != "HEARTBEAT" or msg.autopilot == 8 or msg.type == 6:
                self.ignored["before_heartbeat"] += 1
                return
            agent.compid = compid
        elif compid != agent.compid:
            self.ignored["other_component"] += 1  # a camera, a companion, a spoofer: not its state
            return
        if agent.sysid is None:
            agent.sysid = sysid
        if kind == "HEARTBEAT":
            if not agent.beat:
                agent.beat = True
                agent.autopilot = {v: k for k, v in AUTOPILOTS.items()}.get(msg.autopilot)
            elif agent.autopilot in AUTOPILOTS:
                self._beat(agent, msg)
        elif kind == "LOCAL_POSITION_NED":
            self._state(agent, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), int(msg.time_boot_ms))
        elif kind == "ODOMETRY":
            v_ned = odometry_velocity_ned(msg.vx, msg.vy, msg.vz, msg.q, msg.child_frame_id)
            if v_ned is None:  # position and velocity are taken together, or not at all
                agent.unusable = f"ODOMETRY's velocity frame (MAV_FRAME {msg.child_frame_id}) has no NED form"
                return
            self._state(agent, (msg.x, msg.y, msg.z), v_ned, int(msg.time_usec // 1000))
        elif kind == "COMMAND_ACK" and on_ack is not None:
            on_ack(agent, msg)

    def _receive(self, on_ack=None) -> None:
        """Every link's messages of this tick, each link within its own budget."""
        for link, reader in enumerate(self.readers):
            for msg in reader.pump():
                try:
                    self._handle(link, msg, on_ack)
                except (AttributeError, TypeError, ValueError, OverflowError):
                    # a frame the dialect decoded but whose fields do not read (hostile values)
                    reader.dropped["unreadable"] += 1

    # -- connecting and arming ---------------------------------------------------------------------

    def warm(self) -> None:
        """Fly the scenario once on a throwaway controller, before any vehicle is armed.

        The first evaluation of each of the law's code paths (the filter engaging, a target
        switching) loads or compiles its kernels: up to seconds, which in a real-time flight is a
        setpoint stream stopped for longer than the autopilot's offboard-loss timeout. A rough
        closed loop over the scenario's duration (the vehicle taken to hold its setpoint) takes
        those costs up front, so every tick of the flight is as fast as the rest.
        """
        spare = Controller(self.scn, self.x0, self.v0)
        x, v = np.array(self.x0), np.array(self.v0)
        s = np.array(self.v0)
        for k in range(int(round(self.scn.duration / self.period))):
            if k % 50 == 0:
                self._check_stop()
            s = s + self.period * spare.setpoint_rate(spare.command(x, v, k * self.period), v, s)
            if not np.isfinite(s).all():
                break
            x, v = x + self.period * s, s

    def connect(self) -> None:
        """Open the links and wait for every vehicle's heartbeat; one clear error where one is missing."""
        self.warm()
        for address in self.links:
            try:
                conn = connection(address, "ardupilotmega", source_system=255, source_component=190)
            except OSError as err:
                raise ScenarioError("--link", f"{address}: cannot open ({err.strerror or err})") from None
            self.conns.append(conn)
            self.readers.append(LinkReader(conn.mav, conn.recv))
        deadline = time.monotonic() + self.heartbeat_timeout
        while time.monotonic() < deadline:
            self._check_stop()
            self._heartbeat_all()
            t_end = time.monotonic() + 0.2
            while time.monotonic() < t_end:
                self._receive()
                time.sleep(0.005)
            if all(a.beat for a in self.agents):
                break
        for a in self.agents:
            if not a.beat:
                where = self.links[a.link] + ("" if a.sysid is None else f" (system {a.sysid})")
                heard = sorted(self._heard.get(a.link, ()))
                if heard == [0]:
                    raise ScenarioError(
                        "--link", f"{where}: the vehicle answers as system id 0 (the broadcast id): refused"
                    )
                if heard:
                    raise ScenarioError("--sysid", f"{where}: no vehicle with that system id (heard: {heard})")
                raise ScenarioError(
                    "--link", f"{where}: no heartbeat within {self.heartbeat_timeout:g} s (unreachable?)"
                )
        seen: dict[tuple, int] = {}
        for a in self.agents:  # two spellings of one address (localhost, 127.0.0.1): one vehicle
            key = (_endpoint(self.conns[a.link], self.links[a.link]), a.sysid)
            if key in seen:
                raise ScenarioError(
                    "--link",
                    f"agents {seen[key]} and {a.index} are one vehicle ({self.links[a.link]}, system {a.sysid}): "
                    "one vehicle per agent",
                )
            seen[key] = a.index
        for a in self.agents:
            kind = self.autopilot if self.autopilot != "auto" else a.autopilot
            if kind not in AUTOPILOTS:
                raise ScenarioError("--autopilot", f"agent {a.index}: the vehicle's autopilot is not PX4 or ArduPilot")
            a.autopilot = kind

    def _wait_states(self, limit: float) -> None:
        deadline = time.monotonic() + limit
        while any(a.x is None and a.fault is None for a in self.agents) and time.monotonic() < deadline:
            self._check_stop()
            self._receive()
            time.sleep(0.002)
        for a in self.agents:
            if a.x is None and a.fault is not None:
                raise ScenarioError("--link", f"agent {a.index}: {a.fault} before the flight; nothing was sent")
        missing = [a for a in self.agents if a.x is None]
        if missing:
            a = missing[0]
            why = (
                f" ({a.unusable}: send LOCAL_POSITION_NED, or ODOMETRY with a NED or body velocity)"
                if a.unusable
                else ""
            )
            raise ScenarioError("--link", f"agent {a.index}: no LOCAL_POSITION_NED or ODOMETRY within {limit:g} s{why}")

    def _stream(self, setpoints: np.ndarray, stamp_ms: int, agents) -> None:
        v = to_ned(setpoints, None)
        for a in agents:
            self._send(
                a,
                a.link,
                "SET_POSITION_TARGET_LOCAL_NED",
                time_boot_ms=stamp_ms,
                target_system=a.sysid,
                target_component=a.compid or 1,
                coordinate_frame=1,  # MAV_FRAME_LOCAL_NED
                type_mask=VELOCITY_ONLY,
                x=0.0,
                y=0.0,
                z=0.0,
                vx=float(v[a.index, 0]),
                vy=float(v[a.index, 1]),
                vz=float(v[a.index, 2]),
                afx=0.0,
                afy=0.0,
                afz=0.0,
                yaw=0.0,
                yaw_rate=0.0,
            )

    def _command(self, a: _Agent, command: int, params: tuple[float, ...], what: str) -> bool:
        """Send a COMMAND_LONG until it is accepted, at most :data:`RETRIES` times; False if refused."""
        result = {}
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]

        def on_ack(agent, msg):
            if agent is a and msg.command == command:
                if int(msg.result) == MAV_RESULT_IN_PROGRESS:
                    # Not an answer: the final ACK follows (MAVLink command protocol); sending the
                    # command again would start it again.
                    result.setdefault("progress", time.monotonic())
                else:
                    result["r"] = int(msg.result)

        for attempt in range(RETRIES):
            result.clear()
            self._send(
                a, a.link, "COMMAND_LONG", target_system=a.sysid, target_component=a.compid or 1, command=command,
                confirmation=attempt, param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4],
                param6=p[5], param7=p[6],
            )  # fmt: skip
            deadline = time.monotonic() + 1.0
            streamed = -np.inf
            while "r" not in result and (
                time.monotonic() < deadline
                or ("progress" in result and time.monotonic() < result["progress"] + IN_PROGRESS_TIMEOUT)
            ):
                self._check_stop()
                self._receive(on_ack)
                if time.monotonic() - streamed >= 0.02:  # PX4 needs the stream: 50 Hz of it
                    self._stream(self._setpoints, 0, [f for f in self._flying if not f.out])
                    streamed = time.monotonic()
                # The ack is read within 2 ms: the last arming's ack starts the flight's clock,
                # which must not lag the vehicles' (started as they accept it) by a tick.
                time.sleep(0.002)
            if result.get("r") == 0:
                if command == MAV_CMD_COMPONENT_ARM_DISARM:
                    a.armed_ack = time.monotonic()
                return True
            if "progress" in result and "r" not in result:
                break  # in progress, then no final answer: not sent again (it would restart it)
        why = (
            f"in progress, no final answer within {IN_PROGRESS_TIMEOUT:g} s"
            if "progress" in result and "r" not in result
            else "no answer"
            if "r" not in result
            else f"MAV_RESULT {result['r']}"
        )
        tries = "one try" if "progress" in result else f"{RETRIES} tries"
        a.refused = f"{what}: {why} after {tries}"
        self.events.append({"t": 0.0, "agent": a.index, "event": "refused", "why": a.refused})
        self._stand_down(a)
        return False

    def _stand_down(self, a: _Agent) -> None:
        """A vehicle that refused (or did not answer) its mode or arming: its failsafe, then a disarm.

        It may have switched, or armed with its ack lost: it is sent its failsafe and told to
        disarm (once, not waited for: on the ground a disarm stops the motors, and an autopilot
        refuses one in the air unless forced, which this is not).
        """
        try:
            self._failsafe_once(a)
            self._send(
                a, a.link, "COMMAND_LONG", target_system=a.sysid, target_component=a.compid or 1,
                command=MAV_CMD_COMPONENT_ARM_DISARM, confirmation=0, param1=0.0, param2=0.0, param3=0.0,
                param4=0.0, param5=0.0, param6=0.0, param7=0.0,
            )  # fmt: skip
        except Exception:  # noqa: BLE001,S110 - the other vehicles' arming goes on
            pass

    def _check_stop(self) -> None:
        """A stop request (Ctrl-C, SIGTERM) before the flight: nothing more is armed.

        Checked at every step of connecting, warming up and arming. Once the setpoint stream has
        begun, every vehicle (armed or not: its ack may have been lost) is sent its failsafe,
        harmless on the ground. Raised as KeyboardInterrupt, which ``fly`` turns into exit 130 or
        143 with the log kept.
        """
        signum = stop_requested()
        if signum is None:
            return
        if self.started:
            for a in self.agents:
                if a.left is None:
                    try:
                        self._failsafe_once(a)
                    except Exception:  # noqa: BLE001,S110 - the next vehicle's failsafe matters more
                        pass
        stop = KeyboardInterrupt()
        stop.signum = signum
        stop.resume = (
            "no vehicle was armed: every vehicle that had been sent setpoints was sent its failsafe"
            if not any(a.armed_ack for a in self.agents)
            else "before every vehicle was armed: each one was sent its failsafe"
        ) if self.started else "before any command was sent: nothing was armed"  # fmt: skip
        raise stop

    def arm(self) -> None:
        """The mode protocol (module docstring), every vehicle; refusals are reported, not retried forever.

        The garbage collector is paused here, before the first mode request (see :meth:`fly`): the
        vehicles' clock starts when the last of them is armed, and the flight's must start then
        too, not a collection later (a 0.3 s gap was a 0.2 s earlier t_c in real time).
        """
        self._pause_gc()
        try:
            self._arm()
        except BaseException:
            self._resume_gc()
            raise
        self.armed_at = time.monotonic()

    def _pause_gc(self) -> None:
        # A full garbage collection walks every object of the process (numba's and scipy's
        # included): 0.25-0.45 s on a busy machine, longer than a vehicle's offboard-loss timeout
        # allows the setpoint stream to stop. The objects made before the flight are frozen out
        # of collection and the collector is paused for the flight (what the loop makes is freed
        # by reference counting), then both are restored.
        if self._gc_was is None:
            self._gc_was = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()

    def _resume_gc(self) -> None:
        if self._gc_was is not None:
            gc.unfreeze()
            if self._gc_was:
                gc.enable()
            self._gc_was = None

    def _arm(self) -> None:
        self._wait_states(self.heartbeat_timeout)
        self.started = True
        self._setpoints = np.array([a.v for a in self.agents])
        self._flying = list(self.agents)
        t_end = time.monotonic() + 1.0  # PX4 wants the stream first: a second of it
        while time.monotonic() < t_end:
            self._check_stop()
            self._stream(self._setpoints, 0, [a for a in self._flying if not a.out])
            self._receive()
            time.sleep(0.05)
        for a in self.agents:
            self._check_stop()
            if a.out:
                continue
            name = "OFFBOARD" if a.autopilot == "px4" else "GUIDED"
            if self._command(a, MAV_CMD_DO_SET_MODE, mode_request(a.autopilot), f"mode {name}"):
                self._command(a, MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arming")
        self._check_stop()
        self._flying = [a for a in self.agents if a.refused is None]

    # -- failsafes ---------------------------------------------------------------------------------

    def _failsafe_once(self, a: _Agent) -> None:
        """What a vehicle gets once when it leaves the stream (``land``: the command; others: a setpoint)."""
        if self.failsafe[a.index] == "land":
            self._send(
                a, a.link, "COMMAND_LONG", target_system=a.sysid, target_component=a.compid or 1,
                command=MAV_CMD_NAV_LAND, confirmation=0, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                param5=0.0, param6=0.0, param7=0.0,
            )  # fmt: skip
        else:
            self._failsafe_setpoints(a, int(round(self.t * 1000)))

    def _failsafe_setpoints(self, a: _Agent, stamp_ms: int) -> None:
        mode = self.failsafe[a.index]
        if mode == "brake" or (mode == "hold" and a.x is None):
            self._stream(np.zeros((self.n, 3)), stamp_ms, [a])
        elif mode == "hold":
            p = to_ned(a.x, self.origin)
            self._send(
                a, a.link, "SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=stamp_ms, target_system=a.sysid,
                target_component=a.compid or 1, coordinate_frame=1, type_mask=POSITION_ONLY, x=float(p[0]), y=float(p[1]),
                z=float(p[2]), vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0,
            )  # fmt: skip

    def failsafe_all(self, brake: bool = False) -> None:
        """Every flown vehicle its failsafe now (``brake``: velocity 0 for all), each send on its own.

        Called when the loop ends early; one vehicle's broken link does not keep the others from theirs.
        """
        stamp = int(round(self.t * 1000))
        for a in self._flying:
            if a.left is not None:
                continue  # taken over: not commanded
            try:
                if brake:
                    self._stream(np.zeros((self.n, 3)), stamp, [a])
                else:
                    self._failsafe_once(a)
            except Exception:  # noqa: BLE001,S110 - the next vehicle's failsafe matters more than this error
                pass

    def _lose(self, a: _Agent, t: float, why: str) -> None:
        a.lost_at = t
        mode = self.failsafe[a.index]
        self.events.append({"t": t, "agent": a.index, "event": "link lost", "failsafe": mode, "why": why})
        if a.refused is None and a.fault is None and a.left is None:
            self._failsafe_once(a)

    def _check_links(self, t: float) -> None:
        """Real time: a link is lost after ``link_timeout`` s of silence (the flight's clock is the wall's)."""
        now = time.monotonic()
        for a in self.agents:
            if a.lost_at is None and now - a.heard > self.link_timeout:
                self._lose(a, t, f"no message for {self.link_timeout:g} s")

    def _check_stamps(self, t: float) -> None:
        """Lockstep: a link is lost when its telemetry's stamps fall ``link_timeout`` simulated s behind."""
        for a in self.agents:
            if a.lost_at is None and t - a.stamp_ms / 1000.0 > self.link_timeout + 1e-9:
                self._lose(a, t, f"telemetry {self.link_timeout:g} s (simulated) behind the flight")

    def _tick_states(self, k: int) -> None:
        """Lockstep: wait for the telemetry stamped k T from every live vehicle (module docstring)."""
        ms = int(round(k * self.period * 1000))
        begun = time.monotonic()
        fleet_there = None  # wall time at which some vehicle reported tick k
        while True:
            self._receive()
            live = [a for a in self.agents if a.lost_at is None]
            for a in live:
                if a.stale and a.stamp_ms >= ms:
                    a.stale = False  # it caught up: waited for again
            waiting = [a for a in live if not a.stale and a.fault is None and a.stamp_ms < ms]
            if not waiting:
                break
            now = time.monotonic()
            if fleet_there is None and any(a.stamp_ms >= ms for a in self.agents):
                fleet_there = now
            if fleet_there is not None and now - fleet_there > self.peer_timeout:
                for a in waiting:  # the others are at tick k: it is flown on its last state
                    a.stale = True
                break
            if fleet_there is None and now - begun > self.peer_timeout:
                for a in waiting:
                    self._lose(a, k * self.period, f"no vehicle reported for {self.peer_timeout:g} s (wall clock)")
                break
            if stop_requested() is not None:
                return  # the flight checks it next
            time.sleep(0.0002)
        self._check_stamps(k * self.period)

    # -- flying ------------------------------------------------------------------------------------

    def fly(self, duration: float | None = None) -> dict:
        """Fly the scenario for ``duration`` (default its own); returns the report.

        Any error raised in the loop first sends every vehicle its failsafe; a stop request (Ctrl-C,
        SIGTERM) brakes every vehicle and returns the report of the flight so far (``complete``
        false).
        """
        self._pause_gc()  # already paused by arm(), which a flight follows
        try:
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
                    self.clock_slips += 1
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
                held[i] = s[i] = 0.0
            stamp = int(round(t * 1000))
            self._stream(held, stamp, [a for a in self._flying if not a.out])
            for a in self._flying:
                if a.out and a.left is None and self.failsafe[a.index] != "land":
                    self._failsafe_setpoints(a, stamp)
        self.complete = True
        end = [a for a in self._flying if not a.out]
        self._stream(np.zeros((self.n, 3)), int(round(ticks * self.period * 1000)), end)  # brake at the end
        return self.report()

    def _interrupted(self, t: float) -> dict:
        self.events.append({"t": t, "agent": -1, "event": "interrupted", "why": "braking every vehicle"})
        self.failsafe_all(brake=True)
        return self.report()

    def left_out(self) -> list[_Agent]:
        """The vehicles not flown to the end: lost, at fault, taken over, or that refused to fly."""
        return [a for a in self.agents if a.out or a.refused is not None]

    def left_out_line(self) -> str:
        """The vehicles not flown to the end, in one line ("" when none)."""
        out = self.left_out()

        def why(a: _Agent) -> str:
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
        sent = sum(r["direction"] == "sent" for r in self.log.rows)
        return {
            "convergence_time": t_c,
            "min_distance": d_min,
            "ticks": len(self.samples),
            "control_period": self.period,
            "complete": self.complete,
            "events": self.events,
            "left_out": [a.index for a in self.left_out()],
            "messages_sent": sent,
            "messages_received": len(self.log.rows) - sent,
            "clock_slips": self.clock_slips,
            "links": [r.counts() for r in self.readers],
            "ignored": {k: int(self.ignored.get(k, 0)) for k in IGNORED},
        }

    def close(self) -> None:
        for conn in self.conns:
            try:
                conn.close()
            except OSError:
                pass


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

"""What ``swarmfield fly`` reads from its vehicles: their states, heartbeats and acks, and their links' health."""

from __future__ import annotations

import time

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.mavlink.bridge_state import (
    DRIFT_TAU,
    GCS_SYSID,
    JUMP_SLACK,
    LAG_HOLD,
    LAG_LEAK,
    MAV_CMD_NAV_LAND,
    STAMP_BACK,
    STAMP_JUMP,
    STAMP_WRAP,
    STATE_LAG,
    TAKEOVER_BEATS,
    TAKEOVER_WINDOW,
    FlownVehicle,
    Track,
    check_motion,
    check_telemetry,
    drift,
)
from swarmfield.mavlink.protocol import (
    AUTOPILOTS,
    NED_POSE_FRAMES,
    SAFETY_ARMED,
    from_ned,
    is_landing,
    is_offboard,
    odometry_velocity_ned,
)
from swarmfield.runtime import stop_requested

__all__ = ["Telemetry"]


class Telemetry:
    """The bridge's reading (a part of :class:`~swarmfield.mavlink.bridge.Bridge`)."""

    def _agent_of(self, link: int, sysid: int) -> FlownVehicle | None:
        for a in self.agents:
            # A vehicle whose system id was not given is whoever answers on its link: its own link,
            # or the one link of a one-agent flight (the first autopilot HEARTBEAT names it).
            if a.link == link and (a.sysid == sysid or (a.sysid is None and (len(self.links) > 1 or self.n == 1))):
                return a
        return None

    def _fault(self, a: FlownVehicle, why: str) -> None:
        """A vehicle's telemetry or setpoint is not usable: it leaves the stream and gets its failsafe."""
        if a.fault is not None:
            return
        a.fault, a.fault_at = why, self.t
        mode = self.failsafe[a.index]
        self.events.append({"t": self.t, "agent": a.index, "event": "fault", "why": why, "failsafe": mode})
        if self.started and a.refused is None and a.left is None:
            self._failsafe_once(a)

    def _clock(self, a: FlownVehicle, kind: str, stamp_ms: int) -> bool:
        """Real time: whether a state's stamp follows the vehicle's clock; a fault of the vehicle where not.

        Each message's stamps (LOCAL_POSITION_NED's time_boot_ms, ODOMETRY's time_usec) are
        followed on their own: an autopilot may stamp the two from different clocks. A stamp more
        than :data:`STAMP_BACK` s behind the last one is a reboot of the autopilot (its clock starts
        again at 0); one less far behind is a datagram that arrived out of order, not taken. A stamp
        that advanced more than :data:`STAMP_JUMP` s beyond the wall time since the last one is a
        clock no vehicle keeps. Either fault is an event naming the vehicle, which gets its failsafe.

        time_boot_ms is a uint32 that wraps after 2^32 ms (49.7 days): steps are taken modulo 2^32,
        so a wrap (from near 2^32 to near 0) is a step forward. In flight, a stamp equal to the last
        one is no news (a repeated or frozen clock): not taken, so a clock that stands still for
        ``link_timeout`` s loses the link as silence does.
        """
        now = time.monotonic()
        last = a.clocks.get(kind)
        step = None
        if last is not None:
            step = stamp_ms - last[0]
            if kind == "LOCAL_POSITION_NED":  # uint32 ms: the signed step modulo 2^32
                step = (step + STAMP_WRAP // 2) % STAMP_WRAP - STAMP_WRAP // 2
            back = -step / 1000.0
            ahead = step / 1000.0 - (now - last[1])
            if step == 0 and self.armed_at is None:
                pass  # before the flight's clock starts a simulated vehicle's stands at 0: taken
            elif step == 0:
                a.frozen = True
                self.ignored["stamp"] += 1
                return False
            if back > STAMP_BACK:
                self._fault(a, f"{kind} time went back {back:.3f} s ({last[0]} to {stamp_ms} ms): autopilot rebooted?")
                return False
            if back > 0:
                self.ignored["stamp"] += 1
                return False
            if ahead > STAMP_JUMP:
                self._fault(a, f"{kind} time jumped {ahead:.3f} s ahead of the wall clock ({last[0]} to {stamp_ms} ms)")
                return False
        if not self._fresh(a, kind, stamp_ms, step, now):
            return False
        a.clocks[kind] = (stamp_ms, now)
        a.frozen = False
        return True

    def _fresh(self, a: FlownVehicle, kind: str, stamp_ms: int, step: int | None, now: float) -> bool:
        """Real time: whether a state is recent enough to fly on; a fault of the vehicle where not.

        Its age is judged against the wall clock (:data:`STATE_LAG`): the offset between the wall time
        a state is taken and its stamp, less the best offset seen (the link's own latency and the
        clocks' offset, which are no lag), creeping up :data:`LAG_LEAK` s a second. A state the flood
        on its link, or a radio's buffer, held back is taken late; once every state for
        :data:`LAG_HOLD` s is late by more than the bound (one late state is the bridge's own stall,
        drained at the next read) it is a fault: an event naming the vehicle, its failsafe.
        """
        book = a.lags.get(kind)
        if book is None or step is None:
            a.lags[kind] = {"stamp": stamp_ms / 1000.0, "best": None, "at": now, "since": None}
            return True
        book["stamp"] += step / 1000.0  # the steps (a wrap of time_boot_ms is one forward): one unbroken clock
        if self.armed_at is None:
            # Learnt from the flight's start: a simulated vehicle's clock starts then, and one that
            # shares a busy machine may slip while the bridge arms the fleet (its clock, not a lag).
            book["best"] = None
            return True
        if step <= 0:
            return True  # a clock that stands: nothing to learn (a stamp repeated in flight is not taken)
        offset = now - book["stamp"]
        best = offset if book["best"] is None else min(offset, book["best"] + LAG_LEAK * (now - book["at"]))
        book["best"], book["at"] = best, now
        lag = offset - best
        bound = STATE_LAG + self.period
        if lag <= bound:
            book["since"] = None
            return True
        if book["since"] is None:
            book["since"] = now
        if now - book["since"] < LAG_HOLD:
            return True
        self._fault(
            a, f"telemetry {lag:.3f} s behind the wall clock ({kind} stamped {stamp_ms} ms; more than {bound:g} s "
            f"for {LAG_HOLD:g} s): its link queues (congested or buffering)",
        )  # fmt: skip
        return False

    def _state(self, a: FlownVehicle, p_ned, v_ned, stamp_ms: int, kind: str = "LOCAL_POSITION_NED") -> None:
        if a.fault is not None:
            return  # a vehicle that once reported a fault stays out: fail closed
        if not self.lockstep and not self._clock(a, kind, stamp_ms):
            return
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
        x = from_ned(np.asarray(p_ned, dtype=np.float64), self.origin)
        v = from_ned(np.asarray(v_ned, dtype=np.float64), None)
        why = self._implausible(a, kind, x, v, stamp_ms)
        if why is not None:
            self._fault(a, f"implausible telemetry: {why}")
            return
        a.x, a.v = x, v
        a.state_kind = kind
        a.stamp_ms = stamp_ms
        a.unusable = None
        a.heard = time.monotonic()  # a link lives on its state messages, not on any frame

    def _implausible(self, a: FlownVehicle, kind: str, x, v, stamp_ms: int) -> str | None:
        """Why a state cannot follow the vehicle's last ones (None: it can), and its track updated if it can.

        Against the last state of the same message type, ``dt`` from their stamps: the envelope's
        speed and acceleration (:func:`check_motion`) and the position's departure from what the
        velocity integrates (:func:`drift`, whose slack is spent, not granted again at each state).
        Against the last state of the other type (PX4 streams LOCAL_POSITION_NED and ODOMETRY
        both, from one estimator; each type's stamps may come from its own clock), ``dt`` the wall
        time between them (in lockstep their stamps, on the one simulated clock): the envelope
        alone. A vehicle's states therefore cannot jump by alternating the two types.
        """
        now = time.monotonic()
        speed, accel = self.envelope
        track = a.tracks.get(kind)
        d = np.zeros(3)
        if track is None:
            why = check_motion(None, None, x, v, self.period, speed, accel)
        else:
            step = stamp_ms - track.stamp_ms
            if kind == "LOCAL_POSITION_NED":
                step %= STAMP_WRAP
            why = check_motion(track.x, track.v, x, v, max(step / 1000.0, self.period), speed, accel)
            if why is None:
                # the stamps' own step: a simulated vehicle's clock stands before the flight, and
                # its velocity then integrates to no motion
                d = drift(track.drift, track.x, track.v, x, v, step / 1000.0, accel)
                off = float(np.linalg.norm(d))
                if off > JUMP_SLACK:
                    why = (
                        f"position ran {off:.3g} m from what its velocity integrates (at most {JUMP_SLACK:g} m, "
                        f"one estimator reset, forgiven over {DRIFT_TAU:g} s)"
                    )
        for other, t in a.tracks.items():
            if why is None and other != kind:
                gap = abs(stamp_ms - t.stamp_ms) / 1000.0 if self.lockstep else now - t.wall
                why = check_motion(t.x, t.v, x, v, max(gap, self.period), speed, accel)
                if why is not None:
                    why = f"{why}, from its {other} to its {kind}"
        if why is None:
            a.tracks[kind] = Track(x, v, stamp_ms, now, d)
        return why

    def _stamp_bound(self) -> int:
        """Lockstep: the latest stamp (ms) a state may carry now, the tick after the one being waited for."""
        if not self.started:
            return int(round(self.period * 1000))  # before the flight the vehicles' clock stands at 0
        return int(round((self._tick + 1) * self.period * 1000))

    def _beat(self, a: FlownVehicle, msg) -> None:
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
        if kind == "HEARTBEAT" and msg.autopilot != 8 and msg.type != 6 and sysid != 0:
            self._autopilots.setdefault(link, set()).add(sysid)  # autopilots heard: is the link ambiguous?
        # 0 is the broadcast id, 255 the bridge's own (a GCS's): neither is a vehicle's
        agent = self._agent_of(link, sysid) if sysid not in (0, GCS_SYSID) else None
        self.log.add("received", None if agent is None else agent.index, sysid, kind, msg.to_dict(), msg.get_msgbuf())
        if agent is None:
            return
        compid = msg.get_srcComponent()
        lock = self.locks[link] if link < len(self.locks) else None
        if lock is not None and lock.vetting and kind == "HEARTBEAT" and msg.autopilot != 8 and msg.type != 6:
            lock.contend(sysid, getattr(msg, "source_address", None))  # its id from a second address: ambiguous
        if agent.compid is None:
            # Its autopilot's component: the first HEARTBEAT from an autopilot (not a GCS, not
            # MAV_AUTOPILOT_INVALID, as a camera or a companion computer says it is).
            if kind != "HEARTBEAT" or msg.autopilot == 8 or msg.type == 6:
                self.ignored["before_heartbeat"] += 1
                return
            agent.compid = compid
            lock = self.locks[link] if link < len(self.locks) else None
            if lock is not None:  # udpin: from now on this vehicle is its address
                lock.lock(sysid, getattr(msg, "source_address", None))
        elif compid != agent.compid:
            self.ignored["other_component"] += 1  # a camera, a companion, a spoofer: not its state
            return
        if agent.sysid is None:
            agent.sysid = sysid
        if agent.land in ("sent", "accepted", "refused"):  # its land failsafe: does it say it lands?
            if kind == "HEARTBEAT" and is_landing(agent.autopilot, msg.base_mode, msg.custom_mode):
                self._landing_seen(agent, f"its HEARTBEAT says it lands (custom_mode {msg.custom_mode})")
            elif kind == "EXTENDED_SYS_STATE" and msg.landed_state in (1, 4):  # ON_GROUND, LANDING
                self._landing_seen(agent, f"EXTENDED_SYS_STATE landed_state {msg.landed_state}")
        if kind == "COMMAND_ACK" and msg.command == MAV_CMD_NAV_LAND and agent.land is not None:
            self._land_ack(agent, int(msg.result))
            return
        if kind == "HEARTBEAT":
            if not agent.beat:
                agent.beat = True
                agent.autopilot = {v: k for k, v in AUTOPILOTS.items()}.get(msg.autopilot)
            elif agent.autopilot in AUTOPILOTS:
                self._beat(agent, msg)
        elif kind == "LOCAL_POSITION_NED":
            self._state(agent, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), int(msg.time_boot_ms))
        elif kind == "ODOMETRY":
            if msg.frame_id not in NED_POSE_FRAMES:  # a pose in ENU or an arbitrary heading is no NED position
                agent.unusable = f"ODOMETRY's pose frame (MAV_FRAME {msg.frame_id}) is not MAV_FRAME_LOCAL_NED"
                self.ignored["frame"] += 1
                return
            v_ned = odometry_velocity_ned(msg.vx, msg.vy, msg.vz, msg.q, msg.child_frame_id)
            if v_ned is None:  # position and velocity are taken together, or not at all
                agent.unusable = f"ODOMETRY's velocity frame (MAV_FRAME {msg.child_frame_id}) has no NED form"
                self.ignored["frame"] += 1
                return
            self._state(agent, (msg.x, msg.y, msg.z), v_ned, int(msg.time_usec // 1000), "ODOMETRY")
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
            lock = self.locks[link] if link < len(self.locks) else None
            if lock is not None and lock.foreign and link not in self._foreign_told:
                self._foreign_told.add(link)  # once per link; the report counts them all
                host, port = lock.foreign_from
                self.events.append({
                    "t": self.t, "agent": -1, "link": self.links[link], "event": "foreign datagrams",
                    "why": f"{self.links[link]} is locked to its vehicle: datagrams from {host}:{port} and any "
                    "other address are dropped (counted in links[].foreign_datagrams)",
                })  # fmt: skip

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

    def _check_links(self, t: float) -> None:
        """Real time: a link is lost after ``link_timeout`` s of silence (the flight's clock is the wall's)."""
        now = time.monotonic()
        for a in self.agents:
            if a.lost_at is None and now - a.heard > self.link_timeout:
                why = (
                    f"its telemetry clock stood still for {self.link_timeout:g} s (stale states, not taken)"
                    if a.frozen
                    else f"no usable state for {self.link_timeout:g} s ({a.unusable})"
                    if a.unusable
                    else f"no message for {self.link_timeout:g} s"
                )
                self._lose(a, t, why)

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

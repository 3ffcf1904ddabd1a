"""The mode protocol of ``swarmfield fly`` (arming each vehicle) and its failsafes."""

from __future__ import annotations

import gc
import time

import numpy as np

from swarmfield.engine.stepper import Controller
from swarmfield.mavlink.bridge_state import (
    BRAKE_TIME,
    GCS_COMPID,
    GCS_SYSID,
    HOLD_SPEED,
    IN_PROGRESS_TIMEOUT,
    LAND_RETRY,
    LAND_TRIES,
    LAND_WAIT,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_RESULT_IN_PROGRESS,
    POSITION_ONLY,
    RETRIES,
    FlownVehicle,
)
from swarmfield.mavlink.protocol import HOLD_STAMP_MS, mode_request, to_ned
from swarmfield.runtime import stop_requested, stops_repeated

#: The simulated seconds of the warm-up flight (:meth:`ModeProtocol.warm`) at most.
WARM_UP = 10.0

__all__ = ["ModeProtocol"]


class ModeProtocol:
    """Arming and failsafes (a part of :class:`~swarmfield.mavlink.bridge.Bridge`)."""

    # -- connecting and arming ---------------------------------------------------------------------

    def warm(self) -> None:
        """Fly the scenario once on a throwaway controller, before any vehicle is armed.

        The first evaluation of each of the law's code paths (the filter engaging, a target
        switching) loads or compiles its kernels: up to seconds, which in a real-time flight is a
        setpoint stream stopped for longer than the autopilot's offboard-loss timeout. A rough
        closed loop over the scenario's first :data:`WARM_UP` s at most (the vehicle taken to hold
        its setpoint) takes those costs up front, so every tick of the flight is as fast as the
        rest: the paths compile in the first seconds, and a whole long duration would keep the
        links from opening for minutes (hours at 10^6 s).
        """
        spare = Controller(self.scn, self.x0, self.v0)
        x, v = np.array(self.x0), np.array(self.v0)
        s = np.array(self.v0)
        for k in range(int(round(min(self.scn.duration, WARM_UP) / self.period))):
            if k % 50 == 0:
                self._check_stop()
            s = s + self.period * spare.setpoint_rate(spare.command(x, v, k * self.period), v, s)
            if not np.isfinite(s).all():
                break
            x, v = x + self.period * s, s

    def _command(self, a: FlownVehicle, command: int, params: tuple[float, ...], what: str) -> bool:
        """Send a COMMAND_LONG until it is accepted, at most :data:`RETRIES` times; False if refused."""
        result = {}
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]

        def on_ack(agent, msg):
            # The ACK is the answer only if addressed to this ground station (MAVLink 1's ACK has no
            # target: 0): a vehicle's link sends every peer the ACKs of the others' commands too
            to_us = getattr(msg, "target_system", 0) in (0, GCS_SYSID) and getattr(msg, "target_component", 0) in (
                0,
                GCS_COMPID,
            )
            if not to_us:
                self.ignored["ack_not_ours"] += 1
                return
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
                    self._stream(self._hold, HOLD_STAMP_MS, [f for f in self._flying if not f.out])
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

    def _stand_down(self, a: FlownVehicle) -> None:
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
        # included): on a busy machine it can outlast a vehicle's offboard-loss timeout, the
        # longest the setpoint stream may stop. The objects made before the flight are frozen out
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
        # Until the flight's clock starts every vehicle is streamed velocity 0 (hold): one armed
        # early must not fly on, open loop, at its last measured velocity while the next is armed.
        self._hold = np.zeros((self.n, 3))
        self._flying = list(self.agents)
        t_end = time.monotonic() + 1.0  # PX4 wants the stream first: a second of it
        while time.monotonic() < t_end:
            self._check_stop()
            self._stream(self._hold, HOLD_STAMP_MS, [a for a in self._flying if not a.out])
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

    def _failsafe_once(self, a: FlownVehicle) -> None:
        """What a vehicle gets when it leaves the stream (``land``: the command, tended by
        :meth:`_tend_landings` until confirmed; others: a setpoint)."""
        if self.failsafe[a.index] == "land":
            self._stream(np.zeros((self.n, 3)), int(round(self.t * 1000)), [a])  # brake while it switches
            if a.land is None:
                a.land = "sent"
                self._send_land(a)
        else:
            self._failsafe_setpoints(a, int(round(self.t * 1000)))

    def _send_land(self, a: FlownVehicle) -> None:
        a.land_tries += 1
        a.land_sent = time.monotonic()
        self._send(
            a, a.link, "COMMAND_LONG", target_system=a.sysid, target_component=a.compid or 1,
            command=MAV_CMD_NAV_LAND, confirmation=a.land_tries - 1, param1=0.0, param2=0.0, param3=0.0,
            param4=float("nan"), param5=float("nan"), param6=float("nan"), param7=float("nan"),
        )  # fmt: skip  # NaN: here, at the current heading (MAV_CMD_NAV_LAND, common.xml)

    def _land_ack(self, a: FlownVehicle, result: int) -> None:
        """A COMMAND_ACK for MAV_CMD_NAV_LAND."""
        a.land_result = result
        if a.land in ("sent", "refused") and result == 0:
            a.land = "accepted"
            self.events.append({"t": self._now_t(), "agent": a.index, "event": "land accepted",
                                "why": f"MAV_CMD_NAV_LAND accepted after {a.land_tries} tr{'y' if a.land_tries == 1 else 'ies'}"})  # fmt: skip
        elif a.land == "sent" and result not in (0, MAV_RESULT_IN_PROGRESS):
            a.land = "refused"

    def _landing_seen(self, a: FlownVehicle, how: str) -> None:
        """The vehicle says it lands (its land mode, or its landed state): the land failsafe is confirmed."""
        if a.land not in (None, "landing"):
            a.land = "landing"
            self.events.append({"t": self._now_t(), "agent": a.index, "event": "landing", "why": how})

    def _now_t(self) -> float:
        return round(self.t, 6)

    def _tend_landings(self) -> None:
        """Every vehicle whose land failsafe is not confirmed: velocity 0 again, MAV_CMD_NAV_LAND again
        every :data:`LAND_RETRY` s until accepted, at most :data:`LAND_TRIES` tries (then an event)."""
        now = time.monotonic()
        stamp = int(round(self.t * 1000))
        for a in self._flying:
            if a.land in (None, "landing", "failed") or a.left is not None:
                continue
            self._stream(np.zeros((self.n, 3)), stamp, [a])
            if a.land in ("sent", "refused") and now - a.land_sent >= LAND_RETRY:
                if a.land_tries >= LAND_TRIES:
                    a.land = "failed"
                    why = "no answer" if a.land_result is None else f"MAV_RESULT {a.land_result}"
                    self.events.append({
                        "t": self._now_t(), "agent": a.index, "event": "land failed",
                        "why": f"MAV_CMD_NAV_LAND: {why} after {a.land_tries} tries; it was streamed velocity 0",
                    })  # fmt: skip
                else:
                    self._send_land(a)

    def _wind_down(self, brake: bool = True) -> None:
        """After the last tick (real time): velocity 0 to every vehicle flown to the end until it holds
        (:data:`HOLD_SPEED`, at most :data:`BRAKE_TIME` s), and the land failsafes tended until each is
        confirmed or failed (at most :data:`LAND_WAIT` s). Each outcome is in the report. A second
        signal (after the stop's) ends it at once, velocity 0 sent: ``cut short``."""
        end = [a for a in self._flying if not a.out] if brake else []
        started = time.monotonic()
        stamp = int(round(self.t * 1000))
        held: set[int] = set()
        cut = False
        while True:
            now = time.monotonic()
            braking = [a for a in end if a.index not in held]
            landing = [a for a in self._flying if a.land in ("sent", "accepted", "refused") and a.left is None]
            if (not braking or now - started >= BRAKE_TIME) and (not landing or now - started >= LAND_WAIT):
                break
            if braking and now - started < BRAKE_TIME:
                self._stream(np.zeros((self.n, 3)), stamp, braking)
            self._tend_landings()
            if stops_repeated():  # a second signal: the user will not wait for the vehicles to hold
                import signal

                name = signal.Signals(stop_requested()).name
                self.events.append({
                    "t": self._now_t(), "agent": -1, "event": "brake cut short",
                    "why": f"by a second signal ({name}): velocity 0 sent, not streamed until each vehicle holds",
                })  # fmt: skip
                cut = True
                break
            t_end = time.monotonic() + self.period
            seen = {a.index: a.heard for a in braking}
            while time.monotonic() < t_end:
                self._receive()
                time.sleep(0.002)
            for a in braking:  # a state that arrived since the brake was sent, slow enough: it holds
                if a.heard > seen[a.index] and a.v is not None and float(np.linalg.norm(a.v)) < HOLD_SPEED:
                    held.add(a.index)
        for a in end:
            self.brake_outcome[a.index] = (
                "held" if a.index in held else "cut short" if cut else f"still moving after {BRAKE_TIME:g} s"
            )
        for a in self._flying:
            if a.land in ("sent", "accepted", "refused"):
                why = {"accepted": "accepted, not confirmed", "sent": "no answer", "refused": "refused"}[a.land]
                self.events.append({
                    "t": self._now_t(), "agent": a.index, "event": "land not confirmed",
                    "why": f"MAV_CMD_NAV_LAND {why} within {LAND_WAIT:g} s after the flight ({a.land_tries} tries)",
                })  # fmt: skip

    def _failsafe_setpoints(self, a: FlownVehicle, stamp_ms: int) -> None:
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

    def _lose(self, a: FlownVehicle, t: float, why: str) -> None:
        a.lost_at = t
        mode = self.failsafe[a.index]
        self.events.append({"t": t, "agent": a.index, "event": "link lost", "failsafe": mode, "why": why})
        if a.refused is None and a.fault is None and a.left is None:
            self._failsafe_once(a)

"""The mode machine of a simulated vehicle: setpoints, commands (modes, arming, takeoff, land) and parameters,
as PX4 and ArduPilot handle them (the sources are cited in docs/vehicles.md)."""

from __future__ import annotations

import math
import time

import numpy as np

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
    nav_of,
    px4_mode_for,
)
from swarmfield.mavlink.protocol import HOLD_STAMP_MS, from_ned
from swarmfield.mavlink.simstate import (
    ARM_DISARM,
    DO_SET_MODE,
    EVENTS_PER_KIND,
    FORCE_DISARM,
    GET_MESSAGE_INTERVAL,
    GROUND,
    MAX_MSGID,
    NAN_DEFAULT,
    NAV_LAND,
    NAV_TAKEOFF,
    REQUEST_CAPABILITIES,
    REQUEST_MESSAGE,
    SET_MESSAGE_INTERVAL,
    TAKEOFF_LIMIT,
    USED_PARAMS,
    SimVehicle,
)
from swarmfield.mavlink.simtelemetry import STREAMS, send_message

__all__ = ["ModeMachine"]


class ModeMachine:
    """A part of :class:`~swarmfield.mavlink.simvehicle.SimFleet`: what each vehicle does with what it is sent."""

    # -- setpoints ---------------------------------------------------------------------------------

    def _setpoint(self, veh: SimVehicle, msg) -> None:
        if self.lockstep and self.started and int(msg.time_boot_ms) == HOLD_STAMP_MS:
            # the bridge's hold before the flight, sent while the last arming was acked: taken now,
            # it would stand for tick 0's setpoint, and the flight would depend on the ack's timing
            veh.ignored["before_flight"] += 1
            return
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
        feedforward = None
        if (mask & (64 | 128 | 256)) != (64 | 128 | 256):
            a = np.array([msg.afx, msg.afy, msg.afz], dtype=np.float64)
            if veh.flies_acceleration and not mask & (64 | 128 | 256) and not mask & 512 and np.isfinite(a).all():
                # PX4 takes velocity and acceleration together as a feed-forward (PX4-Autopilot
                # src/modules/mavlink/mavlink_receiver.cpp, handle_message_set_position_target_local_ned;
                # src/modules/mc_pos_control/PositionControl/PositionControl.cpp adds it to the velocity loop's)
                feedforward = from_ned(a, None)
            else:
                veh.ignored["acceleration_not_flown"] += 1
        if not mask & 2048:
            veh.ignored["yaw_rate_not_flown"] += 1
        if use_yaw:
            veh.yaw = float(msg.yaw)
        veh.setpoint = from_ned(v, None)
        veh.feedforward = feedforward
        veh.setpoint_time = self.t
        veh.setpoint_stamp_ms = int(msg.time_boot_ms)
        veh.setpoint_wall = time.monotonic()
        if veh.stopped:
            veh.stopped = False
            self._event(veh, "setpoints resumed", "GUIDED flies the new setpoint")

    # -- commands ----------------------------------------------------------------------------------

    def _command(self, veh: SimVehicle, msg) -> None:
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

    def _set_mode(self, veh: SimVehicle, base_mode: float, p2: float, p3: float) -> int:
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

    def _enter(self, veh: SimVehicle, mode: int, takeoff_amsl: float = float("nan")) -> None:
        nav = nav_of(self.autopilot, mode)
        veh.custom_mode = mode
        veh.stopped = False
        veh.hold_point = None

        if nav == "takeoff":
            self._takeoff_target(veh, takeoff_amsl)

    def _offboard_signal(self, veh: SimVehicle) -> bool:
        """PX4's offboard control signal: the last setpoint younger than COM_OF_LOSS_T (offboardCheck.cpp)."""
        timeout = float(veh.params["COM_OF_LOSS_T"][0])
        if self.started:
            return self.t - veh.setpoint_time <= timeout
        return time.monotonic() - veh.setpoint_wall <= timeout

    def _nav(self, veh: SimVehicle) -> str:
        return nav_of(self.autopilot, veh.custom_mode)

    def _to_nav(self, veh: SimVehicle, nav: str) -> int:
        """Switch to a nav (land, hold) by command; the MAV_RESULT."""
        mode = px4_mode_for(nav) if self.autopilot == "px4" else ardupilot_mode_for(nav, veh.custom_mode)
        self._enter(veh, mode)
        return ACCEPTED

    def _arm(self, veh: SimVehicle, action: float, force: float) -> int:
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

    def _disarm(self, veh: SimVehicle, why: str) -> None:
        veh.armed = False
        veh.falling = veh.airborne
        veh.airborne = False
        self._event(veh, "disarmed", why + (": the motors stop in the air, it falls" if veh.falling else ""))

    def _takeoff(self, veh: SimVehicle, alt: float) -> int:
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

    def _takeoff_target(self, veh: SimVehicle, alt_amsl: float) -> None:
        """PX4: param7 is AMSL; NaN takes MIS_TAKEOFF_ALT above home."""
        rel = alt_amsl - self.home[2] if math.isfinite(alt_amsl) else float(veh.params["MIS_TAKEOFF_ALT"][0])
        veh.takeoff_alt = GROUND + max(0.0, rel)
        self._event(veh, "takeoff", f"to {veh.takeoff_alt:g} m")

    # -- parameters --------------------------------------------------------------------------------

    def _param(self, veh: SimVehicle, msg) -> None:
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

    def _param_value(self, veh: SimVehicle, name: str) -> None:
        value, kind = veh.params[name]
        veh.link.mav.param_value_send(
            name.encode(),
            encode_param(self.autopilot, value, kind),
            kind,
            len(veh.params),
            list(veh.params).index(name),
        )

    def _event(self, veh: SimVehicle, kind: str, why: str) -> None:
        # A flood of one kind (a GCS hammering a denied command) is counted, not listed: the first
        # EVENTS_PER_KIND of each kind are kept, so memory and --final stay bounded (PX4 counts or
        # rate-limits such messages rather than logging each one).
        if self._event_counts[kind] >= EVENTS_PER_KIND:
            self.events_left_out[kind] += 1
            return
        self._event_counts[kind] += 1
        self.events.append({"t": self.t, "agent": veh.index, "event": kind, "why": why})

"""The flight of simulated vehicles: each one's velocity setpoint from its mode, the vehicle model's step,
and what the model does not do (the ground, motors stopped, a touchdown)."""

from __future__ import annotations

import math

import numpy as np

from swarmfield.dynamics.vehicles.base import vehicle_params
from swarmfield.mavlink.autopilot import (
    mode_name,
    px4_mode_for,
)
from swarmfield.mavlink.simstate import (
    ARDUPILOT_LAND_DETECT,
    GRAVITY,
    GROUND,
    HOLD_CAPTURE,
    HOLD_GAIN,
    HOLD_SPEED,
    TAKEOFF_ACCEL,
    TAKEOFF_REACHED,
    TOUCHDOWN_SPEED,
    SimVehicle,
)

__all__ = ["FlightPhysics"]


def _vertical_loop(spec) -> tuple[float, float]:
    """A vehicle's vertical velocity loop: (time constant s, largest vertical acceleration m/s^2), as
    its model declares it (``VehicleModel.vertical_loop``)."""
    model, params = vehicle_params(spec, "swarm.vehicle")
    return model.vertical_loop(params)


class FlightPhysics:
    """A part of :class:`~swarmfield.mavlink.simvehicle.SimFleet`: the physics, one control period at a time."""

    # -- the physics -------------------------------------------------------------------------------

    def _ready(self) -> bool:
        """Every vehicle that can be armed is armed and flying under a command."""
        return all(v.refuse_arm or (v.armed and self._nav(v) in ("offboard", "takeoff", "land")) for v in self.vehicles)

    def _timeout(self, veh: SimVehicle) -> float:
        return float(veh.params["COM_OF_LOSS_T" if self.autopilot == "px4" else "GUID_TIMEOUT"][0])

    def _offboard_loss(self, veh: SimVehicle) -> None:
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
                if veh.takeoff_alt > self.y[0, 0, i, 2] + TAKEOFF_REACHED and self.autopilot == "ardupilot":
                    # ArduCopter's GUIDED takeoff
                    s[i, 2] = self._climb(veh, float(veh.params["PILOT_SPEED_UP"][0]) / 100.0)
                    continue
                if veh.takeoff_alt > 0.0:  # reached: GUIDED holds the takeoff's point until a setpoint comes
                    veh.hold_point = np.array([*self.y[0, 0, i, :2], veh.takeoff_alt])
                    self._event(veh, "takeoff", "altitude reached")
                veh.takeoff_alt = 0.0
                self._offboard_loss(veh)
                if self._nav(veh) == "offboard" and not veh.stopped and veh.setpoint is not None:
                    s[i] = veh.setpoint
                    veh.hold_point = None
                    # a setpoint into the ground (down, on the ground) does not lift it off
                    lifts = bool(veh.setpoint[:2].any()) or veh.setpoint[2] > 0.0
                    veh.airborne |= lifts or self.y[0, 0, i, 2] > GROUND + 0.05
                elif self._nav(veh) == "offboard" and veh.setpoint is None and veh.hold_point is not None:
                    s[i] = self._hold(veh)
            elif nav == "takeoff":
                veh.airborne = True
                if self.y[0, 0, i, 2] >= veh.takeoff_alt - TAKEOFF_REACHED:
                    self._enter(veh, px4_mode_for("hold"))
                    veh.hold_point = np.array([*self.y[0, 0, i, :2], veh.takeoff_alt])
                    self._event(veh, "takeoff", "altitude reached: Hold")
                else:
                    s[i, 2] = self._climb(veh, float(veh.params["MPC_TKO_SPEED"][0]))
            elif nav == "land" and veh.airborne:
                speed = self._land_speed(veh)
                s[i, 2] = -speed
            elif nav == "hold" and veh.airborne:
                s[i] = self._hold(veh)
        return s

    def _climb(self, veh: SimVehicle, speed: float) -> float:
        """A takeoff's climb rate: ``speed``, slowing down to stop at the takeoff's altitude.

        As ArduCopter's position controller shapes its altitude target (``sqrt_controller``,
        ArduPilot ``libraries/AP_Math/control.cpp``; PX4's takeoff likewise ramps its climb into
        the altitude): beyond the linear region the rate falls as sqrt(2 a d) with the distance
        d left, decelerating at :data:`TAKEOFF_ACCEL`; within it, gain k d with k = 1 / (4 tau),
        which with the vehicle model's velocity lag tau is a critically damped loop: the vehicle
        comes to its altitude without passing it.
        """
        tau, accel = self._vertical_loop()
        d = veh.takeoff_alt - float(self.y[0, 0, veh.index, 2])
        if d <= 0.0:
            return 0.0
        k = 1.0 / (4.0 * tau)
        a = min(TAKEOFF_ACCEL, accel)
        linear = a / (k * k)
        shaped = k * d if d <= linear else math.sqrt(2.0 * a * (d - 0.5 * linear))
        return min(speed, shaped)

    def _vertical_loop(self) -> tuple[float, float]:
        """The slowest velocity loop of the swarm's multirotors: (largest tau s, least vertical accel m/s^2)."""
        if getattr(self, "_loop", None) is None:
            self._loop = tuple(zip(*(_vertical_loop(v) for v in self.scn.swarm.vehicles)))
            self._loop = (max(self._loop[0]), min(self._loop[1]))
        return self._loop

    def _hold(self, veh: SimVehicle) -> np.ndarray:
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

    def _land_speed(self, veh: SimVehicle) -> float:
        """The vehicle's own land speed: on PX4 and ArduPilot every vehicle has its own parameters."""
        if self.autopilot == "px4":
            return float(veh.params["MPC_LAND_SPEED"][0])
        return float(veh.params["LAND_SPEED"][0]) / 100.0

    def _advance(self) -> None:
        before = self.y.copy()
        held = self._setpoints()
        self.y[2, 0] = held
        # the setpoint is held (the command moves it no further); a feed-forward sent with it is the
        # command of a model that takes one (RotorPy's a_ff), the setpoint put back after each step
        ff = np.zeros((1, self.n, 3))
        for veh in self.vehicles:
            if veh.feedforward is not None and veh.armed and self._nav(veh) == "offboard" and not veh.stopped:
                ff[0, veh.index] = veh.feedforward
        for _ in range(self.hold):
            start = self.y
            self.y = self.method.step(lambda _t, st: self.plant.rates(st, ff), self.t, self.y, self.scn.dt)
            self.plant.after_step(self.y, self.rng, start, ff)  # a rigid body flies its step from start
            self.y[2, 0] = held
        self.t = round(self.t + self.period, 12)
        for veh in self.vehicles:
            self._ground(veh, before)

    def _ground(self, veh: SimVehicle, before: np.ndarray) -> None:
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

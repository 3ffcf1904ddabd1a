"""``sim-vehicle``'s fleet, stepped directly (no thread, no clock): each vehicle reads its own
parameters, a flood of denied commands keeps a bounded event list, and a vehicle flown down in
OFFBOARD stops at the ground.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from swarmfield.mavlink.simvehicle import SimFleet  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.scenario.load import parse_scenario  # noqa: E402

TWO = {
    "name": "two",
    "duration": 60.0,
    "dt": 0.005,
    "swarm": {"positions": [[0, 0, 0], [3, 0, 0]], "velocities": [[0, 0, 0], [0, 0, 0]],
              "vehicle": {"type": "multirotor"}},
    "controller": {"law": "thesis", "k": 1.0, "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1},
                   "sample_period": 0.02},
    "targets": [{"velocity": [0, 0, 0]}],
}  # fmt: skip


@contextmanager
def fleet_of_two(autopilot="px4"):
    fleet = SimFleet(parse_scenario(TWO), free_ports(2, kind="udp"), autopilot)
    try:
        yield fleet
    finally:
        fleet.close()


@pytest.mark.parametrize("autopilot, name, value, speed", [("px4", "MPC_LAND_SPEED", 4.0, 4.0),
                                                           ("ardupilot", "LAND_SPEED", 200.0, 2.0)])  # fmt: skip
def test_each_vehicle_lands_at_its_own_land_speed(autopilot, name, value, speed):
    with fleet_of_two(autopilot) as fleet:
        own = [float(v.params[name][0]) for v in fleet.vehicles]
        fleet.vehicles[0].params[name][0] = value  # as a PARAM_SET to vehicle 1 (agent 0) sets it
        for veh in fleet.vehicles:
            veh.armed = veh.airborne = True
            fleet._enter(veh, _land_mode(fleet))
        s = fleet._setpoints()
    assert s[0, 2] == pytest.approx(-speed, abs=1e-12)
    assert s[1, 2] == pytest.approx(-own[1] / (100.0 if autopilot == "ardupilot" else 1.0), abs=1e-12)


def _land_mode(fleet):
    from swarmfield.mavlink.autopilot import ardupilot_mode_for, px4_mode_for

    return px4_mode_for("land") if fleet.autopilot == "px4" else ardupilot_mode_for("land", 4)


def test_a_flood_of_denied_commands_is_counted_with_a_bounded_event_list():
    from swarmfield.mavlink.simstate import EVENTS_PER_KIND

    class _Nan:  # a COMMAND_LONG whose parameters are NaN, as a flood sends it
        command = 400
        param1 = param2 = param3 = param4 = param5 = param6 = param7 = float("nan")

        def get_type(self):
            return "COMMAND_LONG"

        def get_srcSystem(self):  # noqa: N802 - pymavlink's name
            return 255

        def get_srcComponent(self):  # noqa: N802 - pymavlink's name
            return 190

    with fleet_of_two() as fleet:
        veh = fleet.vehicles[0]
        for _ in range(EVENTS_PER_KIND + 500):
            fleet._command(veh, _Nan())
        fleet._event(veh, "landed", "on the ground")  # another kind is still listed
        report = fleet.report()
    denied = [e for e in report["events"] if e["event"] == "command denied"]
    assert report["commands_denied"] == [EVENTS_PER_KIND + 500, 0]  # every one counted
    assert len(denied) == EVENTS_PER_KIND and report["events_left_out"] == {"command denied": 500}
    assert report["events"][-1]["event"] == "landed"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_vehicle_flown_down_in_offboard_stops_at_the_ground_and_is_on_the_ground(autopilot):
    from swarmfield.mavlink.autopilot import ardupilot_mode_for, px4_mode_for
    from swarmfield.mavlink.simstate import GROUND, ON_GROUND

    with fleet_of_two(autopilot) as fleet:
        veh = fleet.vehicles[0]
        veh.armed = veh.airborne = True
        veh.custom_mode = px4_mode_for("offboard") if autopilot == "px4" else ardupilot_mode_for("offboard", 0)
        fleet.y[0, 0, 0, 2] = 1.0  # 1 m up
        fleet.started = True
        lowest = np.inf
        for _ in range(200):  # 4 s at 1 m/s down: 3 m below the ground without a ground
            veh.setpoint, veh.setpoint_time = np.array([0.0, 0.0, -1.0]), fleet.t
            fleet._advance()
            lowest = min(lowest, float(fleet.y[0, 0, 0, 2]))
        state = fleet.landed_state(veh)
        events = [e for e in fleet.events if e["agent"] == 0 and e["event"] == "landed"]
    assert lowest >= GROUND - 1e-9 and fleet.y[1, 0, 0, 2] >= 0.0
    assert state == ON_GROUND and len(events) == 1


def _velocity_setpoint(stamp_ms: int, vx: float):
    from pymavlink.dialects.v20 import common as dialect

    from swarmfield.mavlink.protocol import VELOCITY_ONLY

    return dialect.MAVLink_set_position_target_local_ned_message(
        stamp_ms, 1, 1, 1, VELOCITY_ONLY, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0
    )


def test_a_late_hold_is_not_tick_zeros_setpoint_in_lockstep():
    """A hold the bridge streamed while the last arming was acked can arrive after the clock started:
    it is not taken, the vehicles still wait for tick 0's setpoints, and tick 0 flies those."""
    from swarmfield.mavlink.autopilot import px4_mode_for
    from swarmfield.mavlink.protocol import HOLD_STAMP_MS

    fleet = SimFleet(parse_scenario(TWO), free_ports(2, kind="udp"), "px4", lockstep=True)
    try:
        for veh in fleet.vehicles:
            veh.armed = True
            veh.custom_mode = px4_mode_for("offboard")
            fleet._setpoint(veh, _velocity_setpoint(HOLD_STAMP_MS, 0.0))  # before the clock: flown
        assert fleet._ready()
        fleet._start()
        for veh in fleet.vehicles:
            fleet._setpoint(veh, _velocity_setpoint(HOLD_STAMP_MS, 0.0))  # late: not this flight's
        assert fleet._waiting()  # without the hold stamp, the holds stood for tick 0's setpoints
        for veh in fleet.vehicles:
            fleet._setpoint(veh, _velocity_setpoint(0, 1.0))
        assert not fleet._waiting()
        assert [v.ignored["before_flight"] for v in fleet.vehicles] == [1, 1]
        assert all(v.setpoint[1] == 1.0 for v in fleet.vehicles)  # NED north is the model's y
    finally:
        fleet.close()

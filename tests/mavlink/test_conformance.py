"""``sim-vehicle`` against real MAVLink clients on 127.0.0.1: MAVSDK and pymavlink's own mavutil helpers.

The vehicle must behave as PX4 and ArduPilot do (docs/vehicles.md cites each convention's source):
mode requests in the autopilots' encodings and nothing else, OFFBOARD entry and loss as PX4's
commander, arming, takeoff and landing ending in the documented states, the telemetry and
parameters a ground station reads, and robustness to bad input (NaN parameters and setpoints,
garbage datagrams, a port in use).
"""

from __future__ import annotations

import math
import os
import socket
import stat
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

pytest.importorskip("pymavlink")
os.environ["MAVLINK20"] = "1"  # before mavutil loads a dialect: MAVLink 2, as the vehicles speak it

from pymavlink import mavutil  # noqa: E402

from swarmfield.mavlink.simvehicle import SimFleet  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.scenario.load import parse_scenario  # noqa: E402

#: One multirotor on the ground at the home (scenario origin), a 50 Hz control tick.
ONE = {
    "name": "one",
    "duration": 600.0,
    "dt": 0.005,
    "swarm": {"positions": [[0, 0, 0]], "velocities": [[0, 0, 0]], "vehicle": {"type": "multirotor"}},
    "controller": {"law": "thesis", "k": 1.0, "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1},
                   "sample_period": 0.02},
    "targets": [{"velocity": [0, 0, 0]}],
}  # fmt: skip

TAU = 0.3  # the multirotor's velocity time constant (its default), s


@contextmanager
def sim_fleet(scn=None, autopilot="px4", **kwargs):
    """A simulated fleet served in a thread; yields (fleet, port)."""
    scn = parse_scenario(ONE) if scn is None else scn
    port = free_ports(scn.n_agents, kind="udp")
    fleet = SimFleet(scn, port, autopilot, **kwargs)
    thread = threading.Thread(target=fleet.run, kwargs={"wall_limit": 120.0}, daemon=True)
    thread.start()
    try:
        yield fleet, port
    finally:
        fleet.stop()
        thread.join(10)
        fleet.close()


def wait_for(predicate, timeout=10.0, what="condition"):
    """Poll ``predicate`` until it is true (a bound on a hang, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


# -- pymavlink -------------------------------------------------------------------------------------


def _master(port):
    master = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    master.mav.heartbeat_send(6, 8, 0, 0, 0)  # a ground station: the vehicle learns its address
    assert master.wait_heartbeat(timeout=5) is not None
    master.target_system, master.target_component = 1, 1
    master.mav.command_long_send(1, 1, 511, 0, 0, 200000, 0, 0, 0, 0, 0)  # HEARTBEAT at 5 Hz: shorter waits
    assert _ack(master, 511) == 0
    return master


def _ack(master, command, timeout=3.0):
    msg = master.recv_match(type="COMMAND_ACK", condition=f"COMMAND_ACK.command=={command}", blocking=True,
                            timeout=timeout)  # fmt: skip
    assert msg is not None, f"no COMMAND_ACK for {command}"
    return msg.result


def _heartbeat(master, timeout=3.0):
    msg = master.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout)
    assert msg is not None
    return msg


def _stream(master, stop, velocity=(0.0, 0.0, 0.0)):
    """Velocity setpoints at 20 Hz in a thread until ``stop`` is set (as a companion computer streams)."""

    def run():
        while not stop.is_set():
            master.mav.set_position_target_local_ned_send(0, 1, 1, 1, 3527, 0, 0, 0, *velocity, 0, 0, 0, 0, 0)
            time.sleep(0.05)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _drain(master):
    while master.recv_match(blocking=False) is not None:
        pass


def test_pymavlink_mode_helpers_fly_px4_offboard_and_its_loss_as_px4_does():
    with sim_fleet(autopilot="px4", setpoint_timeout=0.5, speed=2.0) as (fleet, port):
        master = _master(port)
        assert master.mode_mapping()["OFFBOARD"][1:] == (6, 0)  # pymavlink's own PX4 table
        assert master.flightmode == "LOITER"  # PX4's Hold: with no RC it boots in no manual mode
        # The HEARTBEAT encoding in param2 names no main mode: PX4 acknowledges it and changes nothing.
        master.mav.command_long_send(1, 1, 176, 0, 1, 6 << 16, 0, 0, 0, 0, 0)
        assert _ack(master, 176) == 0
        master.set_mode("OFFBOARD")  # no setpoint stream yet: refused
        assert _ack(master, 176) == 1  # TEMPORARILY_REJECTED
        _drain(master)
        assert _heartbeat(master).custom_mode == 4 << 16 | 3 << 24
        stop = threading.Event()
        streamer = _stream(master, stop)
        try:
            time.sleep(0.3)
            master.set_mode("OFFBOARD")  # param1 = custom flag | auto flags, param2 = 6, param3 = 0
            assert _ack(master, 176) == 0
            master.arducopter_arm()
            assert _ack(master, 400) == 0
            master.motors_armed_wait()
            wait_for(lambda: master.recv_match(type="HEARTBEAT", blocking=True, timeout=2).custom_mode == 6 << 16,
                     what="OFFBOARD in the heartbeat")  # fmt: skip
            hb = _heartbeat(master)
            assert hb.base_mode & 1 and hb.base_mode & 128  # custom mode enabled, armed
            assert fleet.started
            t_loss = fleet.t
        finally:
            stop.set()
            streamer.join()
        # Offboard loss: past COM_OF_LOSS_T the vehicle leaves OFFBOARD for Hold, and says so.
        wait_for(lambda: master.recv_match(type="HEARTBEAT", blocking=True, timeout=2).custom_mode
                 == 4 << 16 | 3 << 24, what="Hold after the offboard loss")  # fmt: skip
        loss = [e for e in fleet.events if e["event"] == "failsafe"]
        assert len(loss) == 1 and "AUTO.LOITER" in loss[0]["why"] and loss[0]["t"] >= t_loss
        # Later setpoints do not bring it back; a new mode request does.
        stop = threading.Event()
        streamer = _stream(master, stop, (1.0, 0.0, 0.0))
        try:
            time.sleep(1.0)
            _drain(master)
            assert _heartbeat(master).custom_mode == 4 << 16 | 3 << 24
            master.set_mode("OFFBOARD")
            assert _ack(master, 176) == 0
            wait_for(lambda: master.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2).vx > 0.9,
                     what="the vehicle flying the setpoint again")  # fmt: skip
            # In the air a disarm is refused unless forced (PX4's 21196); forced, the motors stop.
            master.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
            assert _ack(master, 400) == 1
            master.mav.command_long_send(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
            assert _ack(master, 400) == 0
            master.motors_disarmed_wait()
        finally:
            stop.set()
            streamer.join()


def test_pymavlink_mode_helpers_fly_ardupilot_guided_as_arducopter_does():
    with sim_fleet(autopilot="ardupilot", setpoint_timeout=0.5, speed=3.0) as (fleet, port):
        master = _master(port)
        assert master.mode_mapping()["GUIDED"] == 4  # pymavlink's own ArduCopter table
        assert master.flightmode == "STABILIZE"
        master.mav.command_long_send(1, 1, 176, 0, 1, 6 << 16, 0, 0, 0, 0, 0)
        assert _ack(master, 176) == 4  # FAILED: no such mode number
        master.mav.command_long_send(1, 1, 176, 0, 0, 4, 0, 0, 0, 0, 0)
        assert _ack(master, 176) == 2  # DENIED: no custom-mode flag
        master.set_mode("GUIDED")  # GUIDED needs no stream first
        assert _ack(master, 176) == 0
        master.mav.set_mode_send(1, 1, 5)  # the SET_MODE message: LOITER, acked as "command" 11
        assert _ack(master, 11) == 0
        master.set_mode("GUIDED")
        assert _ack(master, 176) == 0
        master.arducopter_arm()
        assert _ack(master, 400) == 0
        master.motors_armed_wait()
        master.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 1.5)  # NAV_TAKEOFF to 1.5 m, in GUIDED
        assert _ack(master, 22) == 0
        wait_for(lambda: master.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2).relative_alt
                 > 1400, what="the takeoff altitude")  # fmt: skip
        stop = threading.Event()
        streamer = _stream(master, stop, (0.0, 1.0, 0.0))
        try:
            wait_for(lambda: master.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2).vy > 0.9,
                     what="the vehicle flying east")  # fmt: skip
        finally:
            stop.set()
            streamer.join()
        # GUID_TIMEOUT: ArduCopter stops in GUIDED (it stays in the mode) and flies on with new setpoints.
        wait_for(lambda: any(e["event"] == "failsafe" for e in fleet.events), what="the guided timeout")
        _drain(master)
        hb = _heartbeat(master)
        # GUIDED, and ArduCopter's base_mode: custom, stabilize, guided, manual input (stick mixing), armed
        assert hb.custom_mode == 4 and hb.base_mode == 1 | 16 | 8 | 64 | 128, hb
        master.set_mode("LAND")
        assert _ack(master, 176) == 0
        master.motors_disarmed_wait()  # LAND ends on the ground, disarmed
        assert fleet.landed_state(fleet.vehicles[0]) == 1


def test_ground_station_protocol_intervals_requests_parameters_ping_and_unsupported_commands():
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        master.mav.command_long_send(1, 1, 511, 0, 30, -1, 0, 0, 0, 0, 0)  # ATTITUDE off
        assert _ack(master, 511) == 0
        master.mav.command_long_send(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0)
        assert master.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=3).interval_us == -1
        time.sleep(0.3)
        _drain(master)
        assert master.recv_match(type="ATTITUDE", blocking=True, timeout=1.5) is None
        master.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE AUTOPILOT_VERSION
        assert _ack(master, 512) == 0
        version = master.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
        assert version is not None and version.capabilities & 8192 and version.capabilities & 16  # MAVLink 2, bytewise
        master.mav.command_long_send(1, 1, 511, 0, 30, 20000, 0, 0, 0, 0, 0)  # ATTITUDE at 50 Hz
        assert _ack(master, 511) == 0
        master.mav.command_long_send(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0)
        assert master.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=3).interval_us == 20000
        assert master.recv_match(type="ATTITUDE", blocking=True, timeout=3) is not None
        master.mav.command_long_send(1, 1, 511, 0, 9999, 1000, 0, 0, 0, 0, 0)  # a message it does not send
        assert _ack(master, 511) == 3
        master.mav.command_long_send(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)  # a command it does not know
        assert _ack(master, 31000) == 3  # UNSUPPORTED
        # Parameters: PX4's names, integers bytewise in the float (PARAM_ENCODE_BYTEWISE).
        master.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        value = master.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        assert value.param_id == "COM_OF_LOSS_T" and value.param_value == pytest.approx(0.5)
        master.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 1.0, 9)
        value = master.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        assert value.param_value == pytest.approx(1.0) and fleet.vehicles[0].params["COM_OF_LOSS_T"][0] == 1.0
        master.param_fetch_all()
        names = set()
        wait_for(lambda: names.update(m.param_id for m in iter(lambda: master.recv_match(type="PARAM_VALUE"), None))
                 or {"COM_OBL_RC_ACT", "COM_DISARM_LAND", "MIS_TAKEOFF_ALT"} <= names, what="the parameter list")  # fmt: skip
        import struct

        zero = struct.unpack("<f", struct.pack("<i", 0))[0]
        master.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", zero, 6)  # Position mode: needs an RC, refused
        value = master.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 5
        master.mav.ping_send(123456, 7, 0, 0)
        pong = master.recv_match(type="PING", blocking=True, timeout=3)
        assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (123456, 7, 255, 190)


# -- MAVSDK ----------------------------------------------------------------------------------------


@contextmanager
def mavsdk_system(port):
    """MAVSDK (the native binding, ``mavsdk`` >= 4) as a ground station, connected to the vehicle."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, Mavsdk

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpout://127.0.0.1:{port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield mavsdk, system
    finally:
        sdk.destroy()


def test_mavsdk_reads_every_telemetry_and_flies_arm_takeoff_and_land():
    with sim_fleet(autopilot="px4", speed=3.0) as (fleet, port), mavsdk_system(port) as (mavsdk, system):
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.info import Info
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

        tel, action = Telemetry(system), Action(system)
        wait_for(lambda: tel.health().is_armable and tel.home().latitude_deg == pytest.approx(47.397742)
                 and tel.landed_state() == LandedState.ON_GROUND and tel.battery().remaining_percent > 0,
                 what="health, home, landed state and battery")  # fmt: skip
        pos = tel.position()
        assert (pos.latitude_deg, pos.longitude_deg) == pytest.approx((47.397742, 8.545594), abs=1e-7)
        assert pos.absolute_altitude_m == pytest.approx(488.0, abs=0.01) and pos.relative_altitude_m == 0.0
        assert tel.position_velocity_ned().position.down_m == 0.0
        assert math.isfinite(tel.attitude_euler().yaw_deg)
        battery = tel.battery()
        assert battery.remaining_percent == pytest.approx(100.0) and battery.voltage_v == pytest.approx(16.8, abs=0.01)
        assert tel.landed_state() == LandedState.ON_GROUND and tel.flight_mode() == FlightMode.HOLD
        assert not tel.armed()
        assert tel.set_rate_position(10.0) is not None  # answered (it hung when the vehicle said UNSUPPORTED)
        version = Info(system).get_version()
        assert version.flight_sw_major >= 0
        param = Param(system)
        assert param.get_param_float("COM_OF_LOSS_T") == pytest.approx(0.5)
        assert param.get_param_int("COM_OBL_RC_ACT") == 5
        action.arm()
        wait_for(tel.armed, what="armed")
        action.takeoff()  # PX4: all parameters NaN, MIS_TAKEOFF_ALT (2.5 m) above home
        wait_for(lambda: tel.landed_state() == LandedState.IN_AIR and tel.flight_mode() == FlightMode.HOLD,
                 what="in the air, holding")  # fmt: skip
        wait_for(lambda: abs(tel.position().relative_altitude_m - 2.5) < 0.05, what="holding at MIS_TAKEOFF_ALT")
        action.land()
        wait_for(lambda: tel.landed_state() == LandedState.ON_GROUND, timeout=20, what="on the ground")
        wait_for(lambda: not tel.armed(), timeout=10, what="disarmed after landing (COM_DISARM_LAND)")
        assert abs(tel.position().relative_altitude_m) < 0.01
        landed = [e for e in fleet.events if e["event"] == "landed"]
        disarmed = [e for e in fleet.events if e["event"] == "disarmed"]
        assert len(landed) == 1 and disarmed[-1]["t"] - landed[0]["t"] == pytest.approx(2.0, abs=0.03)


def test_mavsdk_offboard_sequence_follows_velocity_setpoints_and_stop_returns_to_hold():
    with sim_fleet(autopilot="px4") as (fleet, port), mavsdk_system(port) as (mavsdk, system):
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
        from mavsdk.plugins.telemetry import FlightMode, Telemetry

        tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait_for(lambda: tel.health().is_armable, what="armable")
        action.arm()
        wait_for(tel.armed, what="armed")
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))  # the initial setpoint, then start
        offboard.start()
        wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, what="OFFBOARD")
        assert fleet.started
        # A step to 1 m/s north, 0.5 m/s up (MAVSDK's mask 2503: velocity and yaw): the model's
        # first-order response v(t) = s (1 - exp(-t / tau)) below its limits.
        offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, -0.5, 90.0))
        veh = fleet.vehicles[0]
        wait_for(lambda: veh.setpoint is not None and veh.setpoint[1] == 1.0, what="the step at the vehicle")
        t0, samples = veh.setpoint_time, []
        while fleet.t < t0 + 1.0:
            samples.append((fleet.t, *fleet.y[1, 0, 0]))
            time.sleep(0.01)
        # Read from another thread, a state may be up to one tick (T = 0.02 s) ahead of its clock.
        period = fleet.period
        for t, ve, vn, vu in samples:
            lo, hi = (1 - math.exp(-max(0.0, t + d - t0) / TAU) for d in (0.0, period))
            assert 1.0 * lo - 0.01 <= vn <= 1.0 * hi + 0.01 and 0.5 * lo - 0.01 <= vu <= 0.5 * hi + 0.01, (t - t0, vn)
            assert abs(ve) < 1e-9
        assert veh.yaw == pytest.approx(math.pi / 2)
        assert veh.ignored["yaw_rate_not_flown"] == 0 and veh.ignored["non_finite"] == 0
        offboard.stop()  # MAVSDK: a mode request for Hold
        wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, what="Hold after offboard.stop()")
        wait_for(lambda: np.linalg.norm(fleet.y[1, 0, 0]) < 0.05, what="stopped")


# -- bad input (hostile-input regressions) ---------------------------------------------------------


def test_a_nan_command_parameter_is_denied_and_the_vehicle_serves_on():
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        nan = float("nan")
        master.mav.command_long_send(1, 1, 176, 0, nan, 6, 0, 0, 0, 0, 0)
        assert _ack(master, 176) == 2  # DENIED
        master.mav.command_long_send(1, 1, 176, 0, 1, nan, 0, 0, 0, 0, 0)
        assert _ack(master, 176) == 2
        master.mav.command_long_send(1, 1, 400, 0, math.inf, 0, 0, 0, 0, 0, 0)
        assert _ack(master, 400) == 2
        master.mav.set_mode_send(1, 0, 0)  # and a SET_MODE with no custom flag: refused, no crash
        assert _ack(master, 176) == 1
        _drain(master)
        assert _heartbeat(master).custom_mode == 4 << 16 | 3 << 24  # unchanged, and still beating
        assert fleet.report()["commands_denied"] == [3]


def test_a_nan_setpoint_is_ignored_and_counted():
    with sim_fleet(autopilot="ardupilot") as (fleet, port):
        master = _master(port)
        master.set_mode("GUIDED")
        assert _ack(master, 176) == 0
        master.arducopter_arm()
        assert _ack(master, 400) == 0
        master.mav.set_position_target_local_ned_send(0, 1, 1, 1, 3527, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
        wait_for(lambda: fleet.y[1, 0, 0, 1] > 0.5, what="flying north")
        for bad in (float("nan"), float("inf"), -float("inf")):
            master.mav.set_position_target_local_ned_send(0, 1, 1, 1, 3527, 0, 0, 0, bad, 0, 0, 0, 0, 0, 0, 0)
        master.mav.set_position_target_local_ned_send(
            0, 1, 1, 1, 3576, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
        )  # no velocity
        # A NaN in an ignored field is never read: position, acceleration, yaw rate ignored.
        master.mav.set_position_target_local_ned_send(0, 1, 1, 1, 3527, *[float("nan")] * 3, 1.0, 0, 0,
                                                      *[float("nan")] * 3, 0, float("nan"))  # fmt: skip
        wait_for(lambda: fleet.vehicles[0].ignored["no_velocity"] == 1, what="the setpoints handled")
        report = fleet.report()
        assert report["setpoints_ignored"] == [{"non_finite": 3, "no_velocity": 1}]
        assert np.isfinite(fleet.y).all() and fleet.vehicles[0].setpoint[1] == 1.0


def test_telemetry_goes_on_through_a_garbage_burst():
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        rng = np.random.default_rng(30)
        good = master.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(master.mav)
        burst = [rng.bytes(int(n)) for n in rng.integers(1, 300, size=300)]
        burst += [good[: int(k)] for k in rng.integers(1, len(good), size=100)]  # truncated frames
        burst += [bytes([0xFD]) + rng.bytes(60000) for _ in range(5)]  # oversized, a MAVLink 2 start byte
        burst += [good[:7] + bytes([255, 255, 255]) + good[10:]]  # an unknown message id
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as hostile:
            for k, data in enumerate(burst):
                hostile.sendto(data, ("127.0.0.1", port))
                if k % 20 == 19 or len(data) > 1000:
                    time.sleep(0.005)  # a burst the kernel's buffer holds (beyond it UDP drops, not the vehicle)
        master.port.sendto(bytes(rng.bytes(40)), ("127.0.0.1", port))  # garbage from the ground station too
        _drain(master)
        wait_for(lambda: fleet.vehicles[0].link.garbage >= 0.9 * len(burst), what="the burst read")
        _drain(master)
        assert master.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2) is not None
        assert _heartbeat(master) is not None
        assert fleet.report()["garbage_datagrams"][0] >= 0.9 * len(burst)


def test_a_second_sim_vehicle_on_a_port_in_use_is_one_line(tmp_path, capsys, monkeypatch):
    from swarmfield.cli import main

    with sim_fleet(autopilot="px4") as (_, port):
        monkeypatch.chdir(tmp_path)
        scenario = tmp_path / "one.yaml"
        import yaml

        scenario.write_text(yaml.safe_dump(ONE))
        capsys.readouterr()
        assert main(["sim-vehicle", str(scenario), "--port", str(port)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--port" in err[0] and "in use" in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize("final", ["/proc/x.json", "/sys/x.json", "FIFO"])
def test_a_final_file_in_a_folder_that_takes_no_file_is_refused_before_any_vehicle_is_served(
    tmp_path, capsys, monkeypatch, final
):
    import yaml

    from swarmfield.cli import main

    if final == "FIFO":  # a FIFO (a device alike) is not a file to rename over: /dev/null once was
        final = str(tmp_path / "pipe")
        os.mkfifo(final)
    if not os.path.isdir(os.path.dirname(final)):
        pytest.skip(f"no {os.path.dirname(final)} here")
    from swarmfield.mavlink import simvehicle

    def served(*_a, **_k):  # refused before any vehicle is served: this is never reached
        raise AssertionError("the vehicles were served")

    monkeypatch.setattr(simvehicle, "SimFleet", served)
    monkeypatch.chdir(tmp_path)
    scenario = tmp_path / "one.yaml"
    scenario.write_text(yaml.safe_dump(ONE))
    port = free_ports(1, kind="udp")
    capsys.readouterr()
    assert main(["sim-vehicle", str(scenario), "--port", str(port), "--final", final]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--final" in err[0] and "Traceback" not in err[0], err
    if final.endswith("pipe"):
        assert "not a regular file" in err[0] and stat.S_ISFIFO(os.lstat(final).st_mode)  # left as it was


def test_mavproxy_says_no_fence_breach_of_an_ardupilot_vehicle_with_no_fence(tmp_path):
    import shutil
    import subprocess
    import sys

    mavproxy = shutil.which("mavproxy.py") or pytest.skip("MAVProxy is not installed (the test extra)")
    with sim_fleet(autopilot="ardupilot") as (fleet, port):
        proc = subprocess.Popen(
            [sys.executable, mavproxy, f"--master=udpout:127.0.0.1:{port}", "--non-interactive"], cwd=tmp_path,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        lines = []
        reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
        reader.start()
        try:
            wait_for(lambda: any("Mode STABILIZE" in line for line in lines), what="MAVProxy seeing the vehicle")
            sent = fleet.vehicles[0].streams.sent.get(1)  # SYS_STATUS: at 2 Hz, several read after this
            wait_for(lambda: fleet.vehicles[0].streams.sent.get(1, 0) > (sent or 0) + 1.5, what="SYS_STATUS")
        finally:
            proc.terminate()
            proc.wait(10)
            reader.join(5)
    assert not any("fence breach" in line for line in lines), lines


def test_a_requested_interval_is_the_rate_the_stream_is_sent_at():
    """SET_MESSAGE_INTERVAL's interval, on the vehicle's own schedule (its loop polled at 1 kHz here)."""
    from swarmfield.mavlink.simtelemetry import Streams

    clock = {"t": 100.0}

    def sent_in_one_second(streams, msgid):  # the next second of the vehicle's (monotonic) clock
        t0, clock["t"] = clock["t"], clock["t"] + 1.0
        return sum(msgid in streams.due(t0 + k * 0.001) for k in range(1000))

    streams = Streams()
    assert sent_in_one_second(streams, 30) == 20  # ATTITUDE's default, 20 Hz
    assert streams.set(30, 20000, 32, False) == 0 and sent_in_one_second(Streams(), 1) == 2  # SYS_STATUS 2 Hz
    assert sent_in_one_second(streams, 30) == 50  # 50 Hz, though due times fall between polls
    assert streams.set(30, -1, 32, False) == 0 and sent_in_one_second(streams, 30) == 0  # off
    assert streams.set(30, 0, 32, False) == 0 and sent_in_one_second(streams, 30) == 20  # back to the default


@pytest.mark.parametrize("interval_us", [50000, 1, 1000000])
def test_an_interval_set_on_the_state_message_keeps_it_streaming_before_the_flight(interval_us):
    """PX4 streams LOCAL_POSITION_NED at the asked rate armed or not: a ground station sets it
    before arming. Counted, not timed: the stream goes on (at 1 Hz, 2 in 3 s at least)."""
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        master.mav.command_long_send(1, 1, 511, 0, 32, interval_us, 0, 0, 0, 0, 0)
        assert _ack(master, 511) == 0 and not fleet.started
        _drain(master)
        got = []
        deadline = time.monotonic() + 3.0  # a bound on a silence, not a timing assertion
        while len(got) < 2 and time.monotonic() < deadline:
            msg = master.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if msg is not None:
                got.append(msg)
        assert len(got) >= 2, "the state message stopped once its interval was set"


def test_mavsdk_set_rate_position_velocity_ned_keeps_updates_coming_on_the_ground():
    with sim_fleet(autopilot="px4") as (fleet, port), mavsdk_system(port) as (mavsdk, system):
        from mavsdk.plugins.telemetry import Telemetry

        tel = Telemetry(system)
        seen = []
        tel.subscribe_position_velocity_ned(lambda *a: seen.append(1))
        wait_for(lambda: len(seen) > 3, what="position_velocity_ned updates")
        assert tel.set_rate_position_velocity_ned(10.0) is not None
        count = len(seen)
        wait_for(lambda: len(seen) >= count + 5, what="updates after set_rate_position_velocity_ned")
        assert not fleet.started


def test_every_used_parameter_of_a_command_must_be_finite_and_a_takeoff_bounded():
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        nan, inf = float("nan"), float("inf")
        for force in (inf, -inf):  # arming's param2, the force code: infinite is no number
            master.mav.command_long_send(1, 1, 400, 0, 1, force, 0, 0, 0, 0, 0)
            assert _ack(master, 400) == 2
        for alt in (inf, 1e30, -1e30, 488.0 + 501.0):  # param7 is AMSL; the home is at 488 m
            master.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, nan, nan, nan, alt)
            assert _ack(master, 22) == 2, alt
        assert not fleet.vehicles[0].armed and fleet.report()["commands_denied"] == [6]
        master.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, nan, nan, nan, nan)  # NaN: MIS_TAKEOFF_ALT
        assert _ack(master, 22) == 0
        master.mav.command_long_send(1, 1, 400, 0, 1, nan, nan, nan, nan, nan, nan)  # as MAVSDK arms
        assert _ack(master, 400) == 0 and fleet.vehicles[0].armed


def test_parameters_are_bounded_as_px4_bounds_them():
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        for name, value, kept in (("MPC_LAND_SPEED", 1e-30, 0.7), ("MPC_LAND_SPEED", 0.5, 0.7),
                                  ("MPC_LAND_SPEED", 4.5, 0.7), ("MPC_TKO_SPEED", 0.5, 1.5),
                                  ("MPC_LAND_SPEED", 0.6, 0.6), ("MPC_TKO_SPEED", 5.0, 5.0)):  # fmt: skip
            _drain(master)
            master.mav.param_set_send(1, 1, name.encode(), value, 9)
            reply = master.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
            assert reply is not None and reply.param_id == name and reply.param_value == pytest.approx(kept), value


def test_the_mission_protocol_is_answered_as_px4_answers_it_with_no_mission_stored():
    with sim_fleet(autopilot="px4") as (fleet, port):
        master = _master(port)
        _drain(master)
        master.mav.mission_request_list_send(1, 1, 0)
        count = master.recv_match(type="MISSION_COUNT", blocking=True, timeout=3)
        assert count is not None and count.count == 0 and count.target_system == 255
        master.mav.mission_count_send(1, 1, 3, 0)  # an upload of 3 items: no space, before any request
        ack = master.recv_match(type=["MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"], blocking=True,
                                timeout=3)  # fmt: skip
        assert ack is not None and ack.get_type() == "MISSION_ACK" and ack.type == 4  # MAV_MISSION_NO_SPACE
        master.mav.mission_count_send(1, 1, 0, 0)  # an empty upload clears: accepted
        ack = master.recv_match(type="MISSION_ACK", blocking=True, timeout=3)
        assert ack is not None and ack.type == 0


def test_a_message_interval_has_a_floor_for_every_stream_and_nonsense_is_denied():
    from swarmfield.mavlink.simtelemetry import MIN_INTERVAL, Streams

    streams = Streams()
    assert streams.set(32, 1, 32, False) == 0 and streams.tick_interval == MIN_INTERVAL  # 1 us: the floor
    assert streams.set(0, 0.5, 32, False) == 0 and streams.interval[0] == MIN_INTERVAL
    assert streams.set(30, -0.5, 32, False) == 2  # neither off (-1) nor the default (0)


def test_a_flood_of_new_peers_does_not_take_the_telemetry_from_the_ground_station():
    from pymavlink.dialects.v20 import common

    from swarmfield.mavlink.simlink import MAX_PEERS, VehicleLink

    port = free_ports(1, kind="udp")
    link = VehicleLink(port, 1)
    frames = common.MAVLink(None, srcSystem=250, srcComponent=1)
    heartbeat = frames.heartbeat_encode(6, 8, 0, 0, 0).pack(frames)
    command = frames.command_long_encode(1, 1, 511, 0, 0, 0, 0, 0, 0, 0, 0).pack(frames)
    gcs, quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    flood = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3 * MAX_PEERS)]
    try:
        gcs.sendto(command, ("127.0.0.1", port))  # the peer that commands the vehicle
        quiet.sendto(heartbeat, ("127.0.0.1", port))  # a second ground station, heartbeats only
        wait_for(lambda: link.poll() is not None and len(link.peers) == 2, what="two peers")
        for _ in range(20):
            for s in flood:
                s.sendto(heartbeat, ("127.0.0.1", port))
            link.poll()
        wait_for(lambda: not link.poll(), what="the flood read")
        ours = {("127.0.0.1", s.getsockname()[1]) for s in (gcs, quiet)}
        assert ours <= set(link.peers) and len(link.peers) <= MAX_PEERS and link.peers_refused > 0
        link.mav.heartbeat_send(2, 12, 0, 0, 3)  # and the telemetry still reaches the ground station
        gcs.settimeout(3)
        assert gcs.recv(1024)
    finally:
        for s in (gcs, quiet, *flood):
            s.close()
        link.close()


@pytest.mark.parametrize(
    "args, field",
    [
        (["--final", "/nonexistent/dir/final.json"], "--final"),
        (["--final", "."], "--final"),
        (["--silence", "0@nan"], "--silence"),
        (["--silence", "0@-1"], "--silence"),
        (["--silence", "0@inf"], "--silence"),
        (["--silence", "5@1"], "--silence"),
    ],
)
def test_bad_sim_vehicle_paths_and_silences_are_one_line_before_any_port_opens(tmp_path, capsys, args, field):
    import yaml

    from swarmfield.cli import main

    scenario = tmp_path / "one.yaml"
    scenario.write_text(yaml.safe_dump(ONE))
    port = free_ports(1, kind="udp")
    assert main(["sim-vehicle", str(scenario), "--port", str(port), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err


def test_a_ctrl_c_while_the_command_line_loads_is_one_line_and_exit_130(monkeypatch, capsys):
    import sys

    import swarmfield.__main__ as entry

    class Interrupted:  # Ctrl-C arrives while swarmfield.cli (numpy, typer...) is being imported
        def find_spec(self, name, path=None, target=None):
            if name == "swarmfield.cli":
                raise KeyboardInterrupt
            return None

    monkeypatch.delitem(sys.modules, "swarmfield.cli")
    monkeypatch.setattr(sys, "meta_path", [Interrupted(), *sys.meta_path])
    assert entry.run() == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted by SIGINT" in err[0], err

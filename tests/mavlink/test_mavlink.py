"""The MAVLink bridge against simulated vehicles on 127.0.0.1: Case I end to end, link loss, refusals, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

pytest.importorskip("pymavlink")

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.mavlink.protocol import VELOCITY_ONLY, from_ned, odometry_velocity_ned, to_ned  # noqa: E402
from swarmfield.metrics.summary import summary  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.scenario.load import load_scenario  # noqa: E402

PLANT = ["--set", "swarm.vehicle=multirotor", "--set", "controller.sample_period=0.02"]


def _ports(count: int) -> int:
    """A base port with ``count`` free UDP ports above it."""
    return free_ports(count, kind="udp")


def _cli(*args):
    return [sys.executable, "-m", "swarmfield", *args]


def _fly(tmp_path, sim_args, fly_args, n=5, duration=None, rc=0, stderr=None):
    # In lockstep a link is lost by simulated time; wall time only guards against a dead peer
    # (--peer-timeout). On a loaded test machine (CI: two workers beside a twenty-process Zenoh
    # run) a vehicle's process can stall for seconds: the guard gets 30 s unless a test gives its own.
    if "--peer-timeout" not in fly_args:
        fly_args = [*fly_args, "--peer-timeout", "30"]
    port = _ports(n)
    extra = [] if duration is None else ["--set", f"duration={duration}"]
    sim = subprocess.Popen(
        _cli("sim-vehicle", "case1", *PLANT, *extra, "--port", str(port), "--lockstep", "--final",
             str(tmp_path / "final.json"), *sim_args),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    links = [a for k in range(n) for a in ("--link", f"udpout:127.0.0.1:{port + k}")]
    try:
        fly = subprocess.run(
            _cli("fly", "case1", *PLANT, *extra, *links, "--lockstep", "--json", "--log", str(tmp_path / "log.parquet"),
                 *fly_args),
            capture_output=True, text=True, timeout=180, cwd=tmp_path,
        )  # fmt: skip
        sim_out, sim_err = sim.communicate(timeout=60)
    finally:
        sim.kill()
    assert fly.returncode == rc, fly.stderr
    assert sim.returncode == 0, sim_err
    if stderr is not None:
        stderr.append(fly.stderr)
    return json.loads(fly.stdout), json.loads((tmp_path / "final.json").read_text())


def test_ned_conversion_round_trip_and_axes():
    p = np.array([[1.0, 2.0, 3.0]])  # east, north, up
    origin = np.array([10.0, 20.0, -5.0])
    np.testing.assert_array_equal(to_ned(p, origin), [[12.0, 21.0, -8.0]])
    np.testing.assert_array_equal(from_ned(to_ned(p, origin), origin), p)
    np.testing.assert_array_equal(to_ned(p, None), [[2.0, 1.0, -3.0]])


@pytest.mark.heavy
def test_case1_through_the_bridge_converges_as_the_simulator_does(tmp_path):
    report, final = _fly(tmp_path, [], [])
    scn = load_scenario("case1", ["swarm.vehicle=multirotor", "controller.sample_period=0.02"])
    ref = summary(simulate(scn))
    assert report["convergence_time"] is not None and ref.convergence_time is not None
    assert abs(report["convergence_time"] - ref.convergence_time) <= 0.1
    assert report["min_distance"] == pytest.approx(ref.min_distance, abs=0.05)
    assert report["events"] == [] and final["events"] == [] and final["t"] == pytest.approx(5.0)
    log = pq.read_table(tmp_path / "log.parquet").to_pylist()
    sent = [r for r in log if r["direction"] == "sent"]
    setpoints = [json.loads(r["fields"]) for r in sent if r["type"] == "SET_POSITION_TARGET_LOCAL_NED"]
    assert {s["type_mask"] for s in setpoints} == {VELOCITY_ONLY} and {s["coordinate_frame"] for s in setpoints} == {1}
    commands = [json.loads(r["fields"]) for r in sent if r["type"] == "COMMAND_LONG"]
    assert [c["command"] for c in commands] == [176, 400] * 5  # PX4: OFFBOARD then arm, each vehicle
    modes = {(c["param1"], c["param2"], c["param3"]) for c in commands if c["command"] == 176}
    assert modes == {(1.0, 6.0, 0.0)}  # CUSTOM_MODE_ENABLED, main mode OFFBOARD, sub mode 0 (PX4's Commander)
    first = min(k for k, r in enumerate(sent) if r["type"] == "COMMAND_LONG")
    assert any(r["type"] == "SET_POSITION_TARGET_LOCAL_NED" for r in sent[:first])  # the stream came first
    assert any(r["type"] == "HEARTBEAT" for r in sent)
    received = {r["type"] for r in log if r["direction"] == "received"}
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "COMMAND_ACK"} <= received


def test_an_odometry_velocity_is_turned_into_ned_from_the_frame_it_is_given_in():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    for _ in range(20):
        rot = Rotation.random(random_state=rng)
        x, y, z, w = rot.as_quat()
        v_body = rng.normal(size=3)
        for frame in (12, 9):  # BODY_FRD, and BODY_OFFSET_NED (body FRD for velocities)
            got = odometry_velocity_ned(*v_body, [w, x, y, z], frame)
            np.testing.assert_allclose(got, rot.apply(v_body), atol=1e-12)
        np.testing.assert_allclose(odometry_velocity_ned(*v_body, [2 * w, 2 * x, 2 * y, 2 * z], 12), rot.apply(v_body))
    yaw90 = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # facing east
    np.testing.assert_allclose(odometry_velocity_ned(1.0, 0.0, 0.0, yaw90, 12), [0.0, 1.0, 0.0], atol=1e-15)
    for ned in (1, 7, 8):  # LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED: NED axes already
        np.testing.assert_array_equal(odometry_velocity_ned(1.0, 2.0, 3.0, yaw90, ned), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(odometry_velocity_ned(1.0, 2.0, 3.0, yaw90, 4), [2.0, 1.0, -3.0])  # ENU
    assert odometry_velocity_ned(1.0, 2.0, 3.0, yaw90, 20) is None  # LOCAL_FRD: heading unknown
    assert odometry_velocity_ned(1.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0], 12) is None  # no attitude


@pytest.mark.heavy
def test_case1_through_the_bridge_from_body_frame_odometry_converges_as_the_simulator_does(tmp_path):
    """Vehicles that report ODOMETRY (velocity on their own tilted, turned axes, as PX4 sends it)."""
    report, final = _fly(tmp_path, ["--telemetry", "odometry"], [])
    scn = load_scenario("case1", ["swarm.vehicle=multirotor", "controller.sample_period=0.02"])
    ref = summary(simulate(scn))
    assert abs(report["convergence_time"] - ref.convergence_time) <= 0.1
    assert report["min_distance"] == pytest.approx(ref.min_distance, abs=0.05)
    assert report["events"] == [] and final["events"] == []
    received = {r["type"] for r in pq.read_table(tmp_path / "log.parquet").to_pylist() if r["direction"] == "received"}
    assert "ODOMETRY" in received and "LOCAL_POSITION_NED" not in received


@pytest.mark.heavy
def test_a_silent_link_is_lost_and_its_vehicle_brakes(tmp_path):
    """Lost by simulated time: its last telemetry is stamped 0.98 s, so 0.5 s later, at t = 1.50 s."""
    err = []
    report, final = _fly(
        tmp_path, ["--silence", "2@1.0"], ["--failsafe", "brake", "--link-timeout", "0.5", "--peer-timeout", "2"],
        duration=3.5, rc=3, stderr=err,
    )  # fmt: skip
    lines = err[0].strip().splitlines()  # exit 3 and one line naming the lost vehicle
    assert len(lines) == 1 and "agent 2 (link lost at t = 1.500 s)" in lines[0] and "agent 1" not in lines[0], lines
    lost = [e for e in report["events"] if e["event"] == "link lost"]
    assert [(e["agent"], e["failsafe"]) for e in lost] == [(2, "brake")]
    assert lost[0]["t"] == pytest.approx(1.5, abs=1e-9)  # deterministic: stamps, not wall time
    assert report["left_out"] == [2] and report["convergence_time"] is not None  # the others converge
    braked = [e for e in final["events"] if e["event"] == "failsafe"]
    assert [e["agent"] for e in braked] == [2] and 1.5 <= braked[0]["t"] <= 1.6  # 0.5 s without a setpoint
    speed = np.linalg.norm(np.array(final["velocities"]), axis=1)
    assert speed[2] < 0.05  # stopped: 2 s of tracking a zero setpoint (tau = 0.3 s, 8 m/s^2 at most)
    assert (np.delete(speed, 2) > 1.0).all()  # the others fly on


@pytest.mark.heavy
def test_ardupilot_guided_and_a_refused_arm_is_reported_not_retried_forever(tmp_path):
    err = []
    report, final = _fly(tmp_path, ["--autopilot", "ardupilot", "--refuse-arm", "4"], [], duration=1, rc=3, stderr=err)
    assert "agent 4 (refused arming" in err[0] and report["left_out"] == [4]  # exit 3, named
    refused = [e for e in report["events"] if e["event"] == "refused"]
    assert [e["agent"] for e in refused] == [4] and "arming" in refused[0]["why"] and "3 tries" in refused[0]["why"]
    log = pq.read_table(tmp_path / "log.parquet").to_pylist()
    commands = [json.loads(r["fields"]) for r in log if r["direction"] == "sent" and r["type"] == "COMMAND_LONG"]
    arming = [c["param1"] for c in commands if c["command"] == 400 and c["target_system"] == 5]
    assert arming == [1.0, 1.0, 1.0, 0.0]  # three tries, then a disarm (it may have armed with its ack lost)
    assert {c["param2"] for c in commands if c["command"] == 176} == {4.0}  # GUIDED
    assert final["started"] and report["ticks"] == 51


def test_dry_run_prints_what_it_would_send_and_connects_to_nothing(capsys):
    from swarmfield.cli import main

    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{40000 + k}")]
    assert main(["fly", "case1", *PLANT, *links, "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert sum("SET_POSITION_TARGET_LOCAL_NED" in line and f"type_mask {VELOCITY_ONLY}" in line for line in out) == 5
    assert any("DO_SET_MODE OFFBOARD" in line and "param2 6 = main mode" in line for line in out)


@pytest.mark.parametrize(
    "args, field",
    [
        (["--link", "udpout:127.0.0.1:40000"] * 3, "--link"),  # 5 agents, 3 links
        (["--link", "udp:nowhere"], "--link"),  # does not parse
        (["--link", "udpout:127.0.0.1:40000", "--sysid", "1,2"], "--sysid"),
        (["--link", "udpout:127.0.0.1:40000", "--sysid", "1,2,3,4,x"], "--sysid"),
        (["--link", "udpout:127.0.0.1:40000", "--sysid", "1,2,3,4,5", "--failsafe", "spin"], "--failsafe"),
        (["--link", "udpout:127.0.0.1:40000", "--sysid", "1,2,3,4,5", "--origin", "1,2"], "--origin"),
    ],
)
def test_bad_fly_input_is_one_line(tmp_path, capsys, monkeypatch, args, field):
    _one_line(tmp_path, capsys, monkeypatch, ["fly", "case1", *PLANT, *args], field)


def _one_line(tmp_path, capsys, monkeypatch, argv, field):
    """Exit 2, one line naming ``field``, no traceback, nothing written (the commands write in the cwd)."""
    from swarmfield.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_an_unreachable_link_and_a_wrong_system_id_are_one_line_and_nothing_written(tmp_path):
    port = _ports(5)
    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{port + k}")]
    base = ["fly", "case1", *PLANT, *links, "--connect-timeout", "1", "--log", str(tmp_path / "log.parquet")]
    proc = subprocess.run(_cli(*base), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--link" in proc.stderr and "no heartbeat" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "log.parquet").exists()
    sim = subprocess.Popen(
        _cli("sim-vehicle", "case1", *PLANT, "--port", str(port), "--lockstep"),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(1.0)
        proc = subprocess.run(_cli(*base, "--sysid", "2,1,3,4,5"), capture_output=True, text=True, timeout=60)
    finally:
        sim.kill()
        sim.wait()
    assert proc.returncode == 2 and "--sysid" in proc.stderr and "heard: [1]" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "log.parquet").exists()


def test_odometry_in_a_frame_with_no_ned_form_is_named_when_the_bridge_gives_up(tmp_path):
    """Vehicles that send only ODOMETRY with an earth-fixed FRD velocity (arbitrary heading)."""
    import threading

    from swarmfield.mavlink.protocol import connection

    port = _ports(5)
    conns = [connection(f"udpin:127.0.0.1:{port + k}", "common", source_system=k + 1) for k in range(5)]
    stop = threading.Event()

    def vehicles():
        while not stop.is_set():
            for k, conn in enumerate(conns):
                while conn.recv_match(blocking=False) is not None:  # learn the bridge's address
                    pass
                conn.mav.heartbeat_send(2, 12, 1, 6 << 16, 3)
                conn.mav.odometry_send(0, 1, 20, 1.0 * k, 0.0, 0.0, [1.0, 0, 0, 0], 1.0, 0.0, 0.0, 0, 0, 0,
                                       [float("nan")] + [0.0] * 20, [float("nan")] + [0.0] * 20)  # fmt: skip
            time.sleep(0.02)

    thread = threading.Thread(target=vehicles, daemon=True)
    thread.start()
    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{port + k}")]
    try:
        proc = subprocess.run(
            _cli("fly", "case1", *PLANT, *links, "--connect-timeout", "2", "--log", str(tmp_path / "log.parquet")),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        stop.set()
        thread.join()
        for conn in conns:
            conn.close()
    assert proc.returncode == 2 and "MAV_FRAME 20" in proc.stderr and "no NED form" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "log.parquet").exists()


@pytest.mark.parametrize(
    "args, field",
    [([], "swarm.vehicle"), ([*PLANT, "--silence", "9@1"], "--silence"), ([*PLANT, "--silence", "2"], "--silence"),
     ([*PLANT, "--autopilot", "betaflight"], "--autopilot"), ([*PLANT, "--port", "70000"], "--port"),
     ([*PLANT, "--telemetry", "gps"], "--telemetry")],
)  # fmt: skip
def test_bad_sim_vehicle_input_is_one_line(tmp_path, capsys, monkeypatch, args, field):
    _one_line(tmp_path, capsys, monkeypatch, ["sim-vehicle", "case1", *args], field)

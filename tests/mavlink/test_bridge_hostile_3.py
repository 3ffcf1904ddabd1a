"""``fly`` against hostile inputs of another kind (tests/mavlink/fake_px4.py, loopback UDP): strangers on a
``udpin`` link, a control tick that runs late, one agent on one link with no ``--sysid``, telemetry
clocks that go back or jump, a flight killed outright (SIGKILL) and its log, and output files' modes.

Flights of 1-3 s; nothing here asserts a wall-clock time.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

pytest.importorskip("pymavlink")

from fake_px4 import FakePX4  # noqa: E402

from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.runtime import clear_stop  # noqa: E402

ONE = """name: one
duration: {duration}
dt: 0.005
swarm: {{positions: [[0,0,2]], velocities: [[0,0,0]], vehicle: {{type: multirotor}}}}
controller: {{law: thesis, k: 1.0, repulsive: {{type: sinusoidal, gain: 1.0, p: 1}}, sample_period: 0.02}}
targets: [{{velocity: [0.5,0,0]}}]
"""

TWO = """name: two
duration: {duration}
dt: 0.005
swarm: {{positions: [[0,0,2],[3,0,2]], velocities: [[0,0,0],[0,0,0]], vehicle: {{type: multirotor}}}}
controller: {{law: thesis, k: 1.0, repulsive: {{type: sinusoidal, gain: 1.0, p: 1}}, sample_period: 0.02}}
targets: [{{velocity: [0.5,0,0]}}]
"""


@pytest.fixture(autouse=True)
def _clear():
    yield
    clear_stop()


def _scenario(tmp_path, text=ONE, duration=1.5):
    path = tmp_path / "scn.yaml"
    path.write_text(text.format(duration=duration))
    return str(path)


def _bridge(tmp_path, links, text=ONE, duration=1.5):
    from swarmfield.mavlink.bridge import Bridge
    from swarmfield.scenario.load import load_scenario

    return Bridge(load_scenario(_scenario(tmp_path, text, duration)), links, heartbeat_timeout=10.0)


def _fly(bridge):
    try:
        bridge.connect()
        bridge.arm()
        return bridge.fly()
    finally:
        bridge.close()


# -- a udpin link is its vehicle's ------------------------------------------------------------------


def _stranger_frames():
    """A valid HEARTBEAT and a LOCAL_POSITION_NED 100 m north, as system 1's autopilot would send them."""
    from pymavlink.dialects.v20 import common

    class _Buf:
        data = b""

        def write(self, buf):
            self.data += bytes(buf)

    out = _Buf()
    mav = common.MAVLink(out, srcSystem=1, srcComponent=1)
    mav.heartbeat_send(2, 12, 1 | 128, 6 << 16, 4)
    mav.local_position_ned_send(1000, 100.0, 0.0, -2.0, 0.0, 0.0, 0.0)
    return out.data


def test_a_udpin_link_locks_to_its_vehicle_and_drops_and_counts_strangers(tmp_path):
    port = free_ports(1, kind="udp")
    bridge = _bridge(tmp_path, [f"udpin:127.0.0.1:{port}"])
    fake = FakePX4(port, sysid=1, dial=True)  # the vehicle sends to the bridge's port
    frames = _stranger_frames()
    strangers: list[socket.socket] = []

    def flood(conn):  # once it flies: datagrams from ever new source ports, each a spoofed system 1
        if fake.armed_ever and len(strangers) < 200:
            for _ in range(4):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                s.setblocking(False)
                s.sendto(frames, ("127.0.0.1", port))
                strangers.append(s)

    fake.extra = flood
    fake.conn.mav.heartbeat_send(2, 12, 1, 0, 4)  # its socket has its address from the first send
    vehicle = f"127.0.0.1:{fake.conn.port.getsockname()[1]}"
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    got = 0
    for s in strangers:  # the bridge never answered a stranger: no heartbeat, no setpoint
        try:
            while s.recv(65535):
                got += 1
        except BlockingIOError:
            pass
        s.close()
    assert len(strangers) >= 40
    assert got == 0, f"{got} datagrams sent to addresses that are not the vehicle's"
    assert all(abs(x[0, 0]) < 50.0 for _, x, _, _ in bridge.samples)  # never at the spoofed 100 m north
    assert report["links"][0]["foreign_datagrams"] >= 40
    assert report["links"][0]["locked_to"] == [vehicle]
    told = [e for e in report["events"] if e["event"] == "foreign datagrams"]
    assert len(told) == 1 and f"udpin:127.0.0.1:{port}" in told[0]["why"], told
    assert report["complete"] and report["left_out"] == []


def test_a_tick_that_runs_late_is_a_clock_slip_event_and_counted(tmp_path):
    from swarmfield.mavlink.bridge_state import MAX_LAG

    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"])
    command = bridge.controller.command
    late = {"done": False}

    def slow(x, v, t):  # one tick stalls 3 MAX_LAG (a busy machine, a flood)
        if t >= 0.5 and not late["done"]:
            late["done"] = True
            time.sleep(3 * MAX_LAG)
        return command(x, v, t)

    bridge.controller.command = slow
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    slips = [e for e in report["events"] if e["event"] == "clock slip"]
    assert report["clock_slips"] >= 1 and len(slips) == min(report["clock_slips"], 20)
    assert report["worst_lag"] >= 2 * MAX_LAG and report["clock_slip_tolerance"] == MAX_LAG
    assert "late" in slips[0]["why"] and slips[0]["agent"] == -1


# -- one agent, one link, no --sysid ----------------------------------------------------------------


def _main(tmp_path, links, *extra, text=ONE, duration=1.5):
    from swarmfield.cli import main

    args = ["fly", _scenario(tmp_path, text, duration), *[a for link in links for a in ("--link", link)]]
    return main([*args, "--log", str(tmp_path / "log.parquet"), "--json", "--connect-timeout", "10", *extra])


def test_one_agent_on_one_link_flies_whoever_answers_without_sysid(tmp_path, capsys):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port, sysid=7)
    try:
        assert _main(tmp_path, [f"udpout:127.0.0.1:{port}"]) == 0, capsys.readouterr().err
    finally:
        fake.close()
    report = json.loads(capsys.readouterr().out)
    assert report["complete"] and report["left_out"] == []
    assert any(c[0] == 400 and c[1] == 1.0 for c in fake.commands)  # system 7 was armed


def test_two_autopilots_on_the_one_link_of_one_agent_need_sysid_and_the_line_says_so(tmp_path, capsys):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port, sysid=1)
    other = fake.spoofer(2, 1)
    fake.extra = lambda conn: other.heartbeat_send(2, 12, 1, 0, 4)  # a second autopilot, system 2
    try:
        assert _main(tmp_path, [f"udpout:127.0.0.1:{port}"]) == 2
    finally:
        fake.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--sysid" in err[0] and "[1, 2]" in err[0], err
    assert fake.commands == [] and not (tmp_path / "log.parquet").exists()


def test_a_link_with_no_autopilot_names_the_link_not_sysid(tmp_path, capsys):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port, sysid=1)
    fake.beat_as = (6, 8)  # a ground station's heartbeat (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID): no autopilot
    try:
        assert _main(tmp_path, [f"udpout:127.0.0.1:{port}"], "--connect-timeout", "1") == 2
    finally:
        fake.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--link" in err[0] and "--sysid" not in err[0] and "autopilot" in err[0], err


# -- telemetry clocks -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "clock, words",
    [
        (lambda last: 1, "went back"),  # the autopilot rebooted: time_boot_ms starts again
        (lambda last: last + 20 + 3_600_000, "jumped"),  # an hour ahead of the wall clock
    ],
)
def test_a_telemetry_clock_that_goes_back_or_jumps_is_a_fault_of_that_vehicle_only(tmp_path, capsys, clock, words):
    port = free_ports(2, kind="udp")
    fakes = [FakePX4(port + k, sysid=k + 1, north=3.0 * k) for k in range(2)]
    fakes[1].extra = lambda conn: (
        setattr(fakes[1], "stamp", clock) if len(fakes[1].setpoints) > 60 and fakes[1].stamp is None else None
    )
    try:
        links = [f"udpout:127.0.0.1:{port + k}" for k in range(2)]
        assert _main(tmp_path, links, text=TWO) == 3
    finally:
        for f in fakes:
            f.close()
    out = capsys.readouterr()
    report = json.loads(out.out)
    faults = [e for e in report["events"] if e["event"] == "fault"]
    assert [e["agent"] for e in faults] == [1] and words in faults[0]["why"], faults
    assert report["left_out"] == [1] and "agent 1" in out.err.strip().splitlines()[-1]
    assert not any(e["agent"] == 0 for e in report["events"] if e["event"] in ("fault", "link lost"))


# -- the log of a flight killed outright ------------------------------------------------------------


def _cli(*args):
    return [sys.executable, "-m", "swarmfield", *args]


def test_a_flight_killed_with_sigkill_keeps_its_log_but_the_last_unflushed_rows(tmp_path):
    from swarmfield.mavlink.flightlog import FLUSH_SECONDS, STREAM_SUFFIX, read_batches, recover

    port = free_ports(2, kind="udp")
    scn = _scenario(tmp_path, TWO, duration=60)
    sim = subprocess.Popen(_cli("sim-vehicle", scn, "--port", str(port)), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)  # fmt: skip
    log = tmp_path / "flight.parquet"
    links = [a for k in range(2) for a in ("--link", f"udpout:127.0.0.1:{port + k}")]
    fly = subprocess.Popen(_cli("fly", scn, *links, "--log", str(log), "--connect-timeout", "60"),
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        stream = None
        while time.monotonic() < deadline and fly.poll() is None:
            found = list(tmp_path.glob(f"flight.parquet.*{STREAM_SUFFIX}"))
            if found and found[0].stat().st_size > 200_000:  # flying: setpoints streamed for a while
                stream = found[0]
                break
            time.sleep(0.1)
        assert stream is not None, fly.stderr.read().decode() if fly.poll() is not None else "no stream file"
        time.sleep(FLUSH_SECONDS / 2)
        before = sum(b.num_rows for b in read_batches(stream))  # what a reader finds there while it flies
        fly.send_signal(signal.SIGKILL)
        fly.wait(30)
    finally:
        for p in (fly, sim):
            p.kill()
            p.wait()
    assert fly.returncode == -signal.SIGKILL and not log.exists()
    recovered = recover(stream)
    assert recovered == log
    table = pq.read_table(log)
    meta = table.schema.metadata
    assert meta[b"swarmfield.complete"] == b"false" and meta[b"swarmfield.outcome"] == b"killed"
    rows = table.to_pylist()
    assert len(rows) >= before > 500  # every row written before the kill, none lost by it
    kinds = {(r["direction"], r["type"]) for r in rows}
    assert ("sent", "SET_POSITION_TARGET_LOCAL_NED") in kinds and ("received", "LOCAL_POSITION_NED") in kinds
    assert [r["wall_s"] for r in rows] == sorted(r["wall_s"] for r in rows)


# -- output files follow the umask ------------------------------------------------------------------


def test_the_log_and_the_final_report_follow_the_umask(tmp_path, capsys):
    from swarmfield.mavlink.simvehicle import SimFleet
    from swarmfield.scenario.load import load_scenario

    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    old = os.umask(0o002)
    try:
        assert _main(tmp_path, [f"udpout:127.0.0.1:{port}"]) == 0
        fleet = SimFleet(load_scenario(_scenario(tmp_path)), free_ports(1, kind="udp"))
        try:
            fleet.run(until=0.0, out=tmp_path / "final.json")
        finally:
            fleet.close()
    finally:
        os.umask(old)
        fake.close()
    capsys.readouterr()
    assert oct((tmp_path / "log.parquet").stat().st_mode & 0o777) == oct(0o664)
    assert oct((tmp_path / "final.json").stat().st_mode & 0o777) == oct(0o664)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["final.json", "log.parquet", "scn.yaml"]

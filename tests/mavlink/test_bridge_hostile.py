"""``fly`` under hostile links: five loopback vehicles (``sim-vehicle``), vehicle 4 behind a hostile relay
(tests/mavlink/hostile_link.py) that sends garbage, NaN telemetry or a flood; and the loop's own failures.

Garbage and NaN run in lockstep, so the flight is deterministic and compared exactly; the flood runs
in real time, where starving the loop is what it would do.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

pytest.importorskip("pymavlink")

from swarmfield.mavlink.protocol import HOLD_STAMP_MS  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402

PLANT = ["--set", "swarm.vehicle=multirotor", "--set", "controller.sample_period=0.02"]
RELAY = Path(__file__).with_name("hostile_link.py")


def _cli(*args):
    return [sys.executable, "-m", "swarmfield", *args]


def _fly(out: Path, mode: str | None, duration: float, lockstep: bool = True, sim_args=(), fly_args=()):
    """Fly Case I; with ``mode``, vehicle 4's link goes through the hostile relay from t = 1 s."""
    out.mkdir()
    port = free_ports(6, kind="udp")
    clock = ["--lockstep"] if lockstep else []
    extra = ["--set", f"duration={duration}"]
    procs = [
        subprocess.Popen(
            _cli("sim-vehicle", "case1", *PLANT, *extra, "--port", str(port), "--final", str(out / "final.json"),
                 *clock, *sim_args),
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
    ]  # fmt: skip
    links = [f"udpout:127.0.0.1:{port + k}" for k in range(5)]
    if mode is not None:
        relay = [sys.executable, str(RELAY), str(port + 5), str(port + 4), mode, "1.0", str(out / "relay.json")]
        procs.append(subprocess.Popen(relay, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        links[4] = f"udpout:127.0.0.1:{port + 5}"
    try:
        fly = subprocess.run(
            _cli("fly", "case1", *PLANT, *extra, *[a for link in links for a in ("--link", link)], *clock, "--json",
                 "--log", str(out / "log.parquet"), "--peer-timeout", "30", *fly_args),
            capture_output=True, text=True, timeout=240,
        )  # fmt: skip
        procs[0].communicate(timeout=60)
        if mode is not None:
            _, relay_err = procs[1].communicate(timeout=90)
            assert procs[1].returncode == 0, relay_err
    finally:
        for p in procs:
            p.kill()
            p.wait()
    final = json.loads((out / "final.json").read_text())
    relay = json.loads((out / "relay.json").read_text()) if mode is not None else None
    return fly, final, relay


def _report(fly):
    assert "Traceback" not in fly.stderr, fly.stderr
    return json.loads(fly.stdout)


def _setpoint_stamps(log: Path, agent: int) -> list[int]:
    rows = pq.read_table(log).to_pylist()
    return [
        json.loads(r["fields"])["time_boot_ms"]
        for r in rows
        if r["direction"] == "sent" and r["agent"] == agent and r["type"] == "SET_POSITION_TARGET_LOCAL_NED"
    ]


@pytest.mark.heavy
def test_garbage_on_one_link_changes_nothing_and_is_counted(tmp_path):
    """Random, truncated, oversized and unknown-id frames: the flight is the clean flight, exactly."""
    clean, _, _ = _fly(tmp_path / "clean", None, 2.0)
    fly, final, relay = _fly(tmp_path / "garbage", "garbage", 2.0)
    assert clean.returncode == 0 and fly.returncode == 0, fly.stderr
    ref, report = _report(clean), _report(fly)
    assert relay["injected"] > 200 and relay["at_ms"] >= 1000
    assert report["events"] == [] and final["events"] == [] and report["complete"]
    assert report["min_distance"] == ref["min_distance"] and report["ticks"] == ref["ticks"]
    dropped = report["links"][4]["dropped"]
    assert dropped["bad_data"] > 0 and dropped["unknown"] >= 1, report["links"][4]
    assert all(sum(link["dropped"].values()) == 0 for link in report["links"][:4])
    log = pq.read_table(tmp_path / "garbage" / "log.parquet")
    assert log.schema.metadata[b"swarmfield.complete"] == b"true"
    received = [r for r in log.to_pylist() if r["direction"] == "received"]
    assert all(bytes.fromhex(r["raw"])[:1] in (b"\xfd", b"\xfe") for r in received)  # raw frames, as hex


@pytest.mark.heavy
def test_nan_telemetry_is_that_vehicles_fault_and_not_the_others_metrics(tmp_path):
    fly, final, relay = _fly(tmp_path / "nan", "nan", 5.0)
    assert fly.returncode == 3, fly.stderr
    report = _report(fly)
    err = fly.stderr.strip().splitlines()
    assert len(err) == 1 and "agent 4" in err[0] and "not finite" in err[0], err
    faults = [e for e in report["events"] if e["event"] == "fault"]
    assert [(e["agent"], e["failsafe"]) for e in faults] == [(4, "brake")]
    assert relay["at_ms"] / 1000 <= faults[0]["t"] <= relay["at_ms"] / 1000 + 0.04  # within two ticks
    assert report["left_out"] == [4] and report["complete"]
    # convergence is the four others' (the old bridge reported the instant the NaN began)
    assert report["convergence_time"] is not None and report["convergence_time"] > faults[0]["t"] + 0.1
    assert np.isfinite(report["min_distance"])
    speed = np.linalg.norm(np.array(final["velocities"]), axis=1)
    assert speed[4] < 0.05  # braked: 4 s of a zero setpoint


@pytest.mark.heavy
def test_a_flooding_vehicle_does_not_starve_the_others(tmp_path):
    """10^5 valid frames from vehicle 4's address in real time: the other four get every tick's setpoint
    and none of their links is lost (the bridge that read a link to its end did both, for seconds).

    Each link is read within its budget (FRAME_BUDGET frames a tick), so the loop's period does not
    depend on what one link sends. What the vehicles make of the stream depends on the machine's
    load (their clock slips when they fall behind), so the test holds the bridge to what it sends.
    The copies replay one state stamped at 1 s, from 1.5 s on: vehicle 4's telemetry clock goes back, a fault of
    that vehicle (its failsafe), never a state to fly on; the other four fly on.
    """
    fly, final, relay = _fly(tmp_path / "flood", "flood", 3.0, lockstep=False, fly_args=["--connect-timeout", "20"])
    report = _report(fly)
    assert relay["injected"] == 100_000 and relay["during_flight"] >= 10_000, relay
    assert fly.returncode == 3 and "agent 4" in fly.stderr, fly.stderr
    faults = [e for e in report["events"] if e["event"] == "fault"]
    assert [e["agent"] for e in faults] == [4] and "went back" in faults[0]["why"], faults
    assert report["left_out"] == [4]
    assert [e for e in report["events"] if e["event"] == "link lost" and e["agent"] != 4] == []
    assert report["links"][4]["ticks_over_budget"] >= 10  # the flood was there, and was cut to the budget
    log = tmp_path / "flood" / "log.parquet"
    ticks = [20 * k for k in range(1, report["ticks"])]  # ticks 1..T-1, then the brake at the end, stamped T
    for agent in range(4):
        stamps = [s for s in _setpoint_stamps(log, agent) if 0 < s < HOLD_STAMP_MS]
        first_brake = stamps.index(ticks[-1])
        assert stamps[: first_brake + 1] == ticks  # every tick's, in order
        assert set(stamps[first_brake:]) == {ticks[-1]}  # then the brake, streamed until the vehicle holds
    rows = [r for r in pq.read_table(log).to_pylist() if r["type"] == "SET_POSITION_TARGET_LOCAL_NED"]
    sent = [
        r["wall_s"] for r in rows if r["agent"] == 0 and 0 < json.loads(r["fields"])["time_boot_ms"] < HOLD_STAMP_MS
    ]
    print("longest wall-clock gap between agent 0's setpoints under the flood:", max(np.diff(sent)), "s")


FLYING = threading.Event()  # set by the fake vehicles at the first setpoint of the flight (stamped > 0)


def _fake_vehicles(port, n, stop, nan_at=None):
    """n vehicles on threads: heartbeats, acks, telemetry at rest (no physics), for tests of the loop itself."""
    from swarmfield.mavlink.protocol import connection

    conns = [connection(f"udpin:127.0.0.1:{port + k}", "common", source_system=k + 1) for k in range(n)]
    t0 = time.monotonic()
    while not stop.is_set():
        for k, conn in enumerate(conns):
            while (msg := conn.recv_match(blocking=False)) is not None:
                if msg.get_type() == "COMMAND_LONG":
                    conn.mav.command_ack_send(msg.command, 0)
                elif msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and 0 < msg.time_boot_ms < HOLD_STAMP_MS:
                    FLYING.set()
            conn.mav.heartbeat_send(2, 12, 129, 6 << 16, 4)
            conn.mav.local_position_ned_send(int((time.monotonic() - t0) * 1000), 10.0 * k, 0.0, 0.0, 0.0, 0.0, 0.0)
        time.sleep(0.02)
    for conn in conns:
        conn.close()


@pytest.fixture
def vehicles():
    FLYING.clear()
    port = free_ports(5, kind="udp")
    stop = threading.Event()
    thread = threading.Thread(target=_fake_vehicles, args=(port, 5, stop), daemon=True)
    thread.start()
    yield port
    stop.set()
    thread.join()


def test_ctrl_c_brakes_every_vehicle_exits_130_and_marks_the_log_incomplete(tmp_path, vehicles):
    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{vehicles + k}")]
    log = tmp_path / "log.parquet"
    proc = subprocess.Popen(
        _cli("fly", "case1", *PLANT, "--set", "duration=120", *links, "--log", str(log), "--connect-timeout", "20"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert FLYING.wait(120)  # flying: a stop before the flight is test_bridge_hostile_2.py's
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "interrupted by SIGINT" in lines[0] and "braked" in lines[0], lines
    assert "t_c" not in stdout
    table = pq.read_table(log)
    assert table.schema.metadata[b"swarmfield.complete"] == b"false"
    assert table.schema.metadata[b"swarmfield.outcome"] == b"interrupted"
    rows = table.to_pylist()
    last = {r["agent"]: json.loads(r["fields"]) for r in rows if r["type"] == "SET_POSITION_TARGET_LOCAL_NED"}
    assert sorted(last) == [0, 1, 2, 3, 4] and all(f["vx"] == f["vy"] == f["vz"] == 0.0 for f in last.values())


def test_an_error_in_the_loop_sends_every_vehicle_its_failsafe_then_one_line(tmp_path, vehicles, capsys, monkeypatch):
    from swarmfield.cli import main
    from swarmfield.engine.stepper import Controller
    from swarmfield.mavlink.bridge import Bridge

    calls = {"n": 0}
    command = Controller.command

    def failing(self, x, v, t):
        calls["n"] += 1
        if t >= 0.2:
            raise RuntimeError("a law that fails mid-flight")
        return command(self, x, v, t)

    monkeypatch.setattr(Controller, "command", failing)
    monkeypatch.setattr(Bridge, "warm", lambda self: None)  # the failure is the flight's, not the warm-up's
    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{vehicles + k}")]
    log = tmp_path / "log.parquet"
    assert main(["fly", "case1", *PLANT, *links, "--log", str(log), "--connect-timeout", "20"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a law that fails mid-flight" in err[0] and "failsafe" in err[0], err
    rows = pq.read_table(log).to_pylist()
    last = {r["agent"]: json.loads(r["fields"]) for r in rows if r["type"] == "SET_POSITION_TARGET_LOCAL_NED"}
    assert sorted(last) == [0, 1, 2, 3, 4]
    assert all(f["vx"] == f["vy"] == f["vz"] == 0.0 for f in last.values())  # brake, the default failsafe
    assert pq.read_table(log).schema.metadata[b"swarmfield.outcome"] == b"error"


def test_duplicate_system_ids_are_refused_up_front(tmp_path, capsys, monkeypatch):
    from swarmfield.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["fly", "case1", *PLANT, "--link", "udpout:127.0.0.1:40000", "--sysid", "1,2,3,2,5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--sysid" in err[0] and "[2]" in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_an_existing_log_is_not_overwritten_without_force(tmp_path, capsys):
    from swarmfield.cli import main

    log = tmp_path / "log.parquet"
    log.write_bytes(b"the user's")
    links = ["--link", "udpout:127.0.0.1:40000", "--sysid", "1,2,3,4,5"]
    assert main(["fly", "case1", *PLANT, *links, "--log", str(log)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--log" in err[0] and "--force" in err[0], err
    assert log.read_bytes() == b"the user's"
    assert os.listdir(tmp_path) == ["log.parquet"]

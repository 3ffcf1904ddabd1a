"""``fly`` against vehicles that say the wrong things (tests/mavlink/fake_px4.py): a stop before the
flight, a vehicle taken over mid-flight, heartbeats without state, stamps from the future, refusals,
a vehicle that answers as system id 0, frames from another component; and the log's file.

Two vehicles and flights of 1-2 s; nothing here asserts a wall-clock time.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pyarrow.parquet as pq
import pytest

pytest.importorskip("pymavlink")

from fake_px4 import FakePX4  # noqa: E402

from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.runtime import clear_stop, request_stop  # noqa: E402

SCENARIO = """name: two
duration: {duration}
dt: 0.005
swarm: {{positions: [[0,0,2],[3,0,2]], velocities: [[0,0,0],[0,0,0]], vehicle: {{type: multirotor}}}}
controller: {{law: thesis, k: 1.0, repulsive: {{type: sinusoidal, gain: 1.0, p: 1}}, sample_period: 0.02}}
targets: [{{velocity: [0.5,0,0]}}]
"""


@pytest.fixture
def fleet(tmp_path):
    """Two fake vehicles (system ids 1 and 2) and the scenario file that flies them."""
    port = free_ports(2, kind="udp")
    fakes = [FakePX4(port + k, sysid=k + 1, north=3.0 * k) for k in range(2)]
    yield port, fakes
    for f in fakes:
        f.close()
    clear_stop()


def _scenario(tmp_path, duration=1.5):
    path = tmp_path / "two.yaml"
    path.write_text(SCENARIO.format(duration=duration))
    return str(path)


def _links(port):
    return [f"udpout:127.0.0.1:{port + k}" for k in range(2)]


def _bridge(tmp_path, port, duration=1.5, **kw):
    from swarmfield.mavlink.bridge import Bridge
    from swarmfield.scenario.load import load_scenario

    return Bridge(load_scenario(_scenario(tmp_path, duration)), _links(port), heartbeat_timeout=10.0, **kw)


def _events(report):
    """The flight's events but its clock slips (real time on a loaded machine: its load, not the flight's)."""
    return [e for e in report["events"] if e["event"] != "clock slip"]


def _when(condition, then, limit=60.0):
    """Run ``then`` once ``condition()`` holds (a watcher thread; gives up after ``limit`` s)."""

    def watch():
        t0 = time.monotonic()
        while not condition() and time.monotonic() - t0 < limit:
            time.sleep(0.005)
        then()

    threading.Thread(target=watch, daemon=True).start()


def _main(tmp_path, port, *extra):
    from swarmfield.cli import main

    log = tmp_path / "log.parquet"
    args = ["fly", _scenario(tmp_path), *[a for link in _links(port) for a in ("--link", link)], "--log", str(log)]
    return main([*args, "--json", "--connect-timeout", "10", *extra])


# -- a stop before the flight -----------------------------------------------------------------------


def test_a_stop_during_arming_arms_nothing_and_sends_the_failsafe(tmp_path, fleet):
    from swarmfield.mavlink.bridge import Bridge

    port, fakes = fleet
    bridge = _bridge(tmp_path, port)
    command = Bridge._command

    def stopped_first(self, *a, **k):  # Ctrl-C while the first mode request waits for its ack
        request_stop(signal.SIGINT)
        return command(self, *a, **k)

    bridge._command = stopped_first.__get__(bridge)
    try:
        bridge.connect()
        with pytest.raises(KeyboardInterrupt) as stop:
            bridge.arm()
    finally:
        bridge.close()
    time.sleep(0.3)
    assert stop.value.signum == signal.SIGINT and "armed" in stop.value.resume
    assert not any(f.armed_ever for f in fakes)
    assert [c for f in fakes for c in f.commands if c[0] == 400] == []  # no arming was sent
    sent = [r for r in bridge.log.rows if r["direction"] == "sent" and r["type"] == "SET_POSITION_TARGET_LOCAL_NED"]
    last = {r["agent"]: json.loads(r["fields"]) for r in sent}
    assert sorted(last) == [0, 1] and all(f["vx"] == f["vy"] == f["vz"] == 0.0 for f in last.values())


def test_a_stop_during_arming_names_the_log_it_kept(tmp_path, fleet, capsys, monkeypatch):
    from swarmfield.mavlink.bridge import Bridge

    port, _ = fleet
    command = Bridge._command

    def stopped_first(self, *a, **k):  # SIGTERM while the first mode request waits for its ack
        request_stop(signal.SIGTERM)
        return command(self, *a, **k)

    monkeypatch.setattr(Bridge, "_command", stopped_first)
    assert _main(tmp_path, port) == 143
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no vehicle was armed" in err[0], err
    assert f"the log so far is in {tmp_path / 'log.parquet'}" in err[0], err  # it was kept, and is said
    assert (tmp_path / "log.parquet").exists()


def test_a_stop_during_the_warm_up_is_exit_130_and_sends_nothing(tmp_path, fleet, capsys, monkeypatch):
    from swarmfield.mavlink.bridge import Bridge

    port, fakes = fleet
    warm = Bridge.warm

    def interrupted(self):
        request_stop(signal.SIGINT)
        warm(self)

    monkeypatch.setattr(Bridge, "warm", interrupted)
    assert _main(tmp_path, port) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted by SIGINT" in err[0] and "nothing was armed" in err[0], err
    assert not any(f.armed_ever for f in fakes) and all(f.commands == [] for f in fakes)
    assert not (tmp_path / "log.parquet").exists()


# -- what a vehicle says during the flight ----------------------------------------------------------


def test_a_vehicle_disarmed_mid_flight_is_named_exit_3_and_no_longer_commanded(tmp_path, fleet, capsys):
    port, fakes = fleet
    taken = {}

    def disarm():  # another ground station, or the pilot, disarms vehicle 0
        time.sleep(0.4)
        taken["at"] = time.monotonic()
        fakes[0].armed = False

    _when(lambda: fakes[1].armed_ever, disarm)
    assert _main(tmp_path, port) == 3
    out = capsys.readouterr()
    report = json.loads(out.out)
    events = [e for e in report["events"] if e["event"] == "taken over"]
    assert [e["agent"] for e in events] == [0] and "disarmed" in events[0]["why"]
    assert report["left_out"] == [0] and "agent 0 (disarmed" in out.err
    # Confirmed by its next three heartbeats (0.2 s apart), it is sent its failsafe once (a brake)
    # and nothing more.
    late = [t for t in fakes[0].setpoints if t > taken["at"] + 0.8]
    assert late == [] and len([t for t in fakes[1].setpoints if t > taken["at"] + 0.8]) > 5
    sent = pq.read_table(tmp_path / "log.parquet").to_pylist()
    last = [json.loads(r["fields"]) for r in sent if r["agent"] == 0 and r["type"] == "SET_POSITION_TARGET_LOCAL_NED"]
    assert last[-1]["vx"] == last[-1]["vy"] == last[-1]["vz"] == 0.0  # its failsafe, not the law's 0.5 m/s


def test_one_forged_disarmed_heartbeat_is_no_take_over(tmp_path, fleet, capsys):
    port, fakes = fleet
    forger = fakes[0].spoofer(1, 1)  # vehicle 0's own system and component

    def forge():
        time.sleep(0.5)
        forger.heartbeat_send(2, 12, 1, 0, 4)  # "disarmed", once

    _when(lambda: fakes[1].armed_ever, forge)
    assert _main(tmp_path, port) == 0
    report = json.loads(capsys.readouterr().out)
    assert _events(report) == [] and report["left_out"] == []


def test_a_vehicle_switched_to_hold_mid_flight_is_taken_over(tmp_path, fleet):
    from swarmfield.mavlink.protocol import px4_custom_mode

    port, fakes = fleet
    bridge = _bridge(tmp_path, port)
    _when(lambda: fakes[1].armed_ever, lambda: (time.sleep(0.4), setattr(fakes[0], "mode", px4_custom_mode(4, 3))))
    try:
        bridge.connect()
        bridge.arm()
        report = bridge.fly()
    finally:
        bridge.close()
    events = [e for e in report["events"] if e["event"] == "taken over"]
    assert [e["agent"] for e in events] == [0] and "left OFFBOARD" in events[0]["why"]
    assert "taken over" not in {e["event"] for e in report["events"] if e["agent"] == 1}


def test_heartbeats_without_state_messages_are_a_lost_link(tmp_path, fleet):
    port, fakes = fleet
    bridge = _bridge(tmp_path, port, link_timeout=0.3)
    _when(lambda: fakes[1].armed_ever, lambda: (time.sleep(0.3), setattr(fakes[0], "send_state", False)))
    try:
        bridge.connect()
        bridge.arm()
        report = bridge.fly()
    finally:
        bridge.close()
    lost = [e for e in report["events"] if e["event"] == "link lost"]
    assert [e["agent"] for e in lost] == [0] and report["left_out"] == [0]


def test_a_stamp_from_the_future_is_not_taken_and_its_vehicle_is_lost(tmp_path, fleet):
    port, fakes = fleet
    # Lockstep: from 0.4 s of the flight vehicle 0 stamps everything 2^32 - 1 ms (a clock gone wrong).
    fakes[0].stamp = lambda last: 2**32 - 1 if last >= 400 else last + 20
    for fake in fakes[1:]:  # lockstep: each state answers the latest setpoint's stamp
        fake.stamp = lambda last: last + 20
    bridge = _bridge(tmp_path, port, lockstep=True, link_timeout=0.2, peer_timeout=0.5)
    try:
        bridge.connect()
        bridge.arm()
        report = bridge.fly()
    finally:
        bridge.close()
    lost = [e for e in report["events"] if e["event"] == "link lost"]
    assert [e["agent"] for e in lost] == [0] and 0.6 - 1e-9 <= lost[0]["t"] <= 0.7 + 1e-9, lost
    assert report["ignored"]["stamp"] > 0 and report["complete"]


def test_a_refused_arming_is_exit_3_naming_it_and_it_is_told_to_disarm(tmp_path, fleet, capsys):
    port, fakes = fleet
    fakes[1].refuse[400] = 4  # MAV_RESULT_FAILED
    assert _main(tmp_path, port) == 3
    out = capsys.readouterr()
    report = json.loads(out.out)
    assert [e["agent"] for e in report["events"] if e["event"] == "refused"] == [1]
    assert report["left_out"] == [1] and "agent 1 (refused arming" in out.err
    tries = [c for c in fakes[1].commands if c[0] == 400]
    assert [c[1] for c in tries] == [1.0, 1.0, 1.0, 0.0]  # three tries, then a disarm


def test_a_vehicle_answering_as_system_id_0_is_refused_in_one_line(tmp_path, capsys):
    port = free_ports(2, kind="udp")
    fakes = [FakePX4(port, sysid=0), FakePX4(port + 1, sysid=2)]
    try:
        assert _main(tmp_path, port) == 2
    finally:
        for f in fakes:
            f.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--link" in err[0] and "system id 0" in err[0], err
    assert all(f.commands == [] for f in fakes)


def test_frames_from_another_component_are_not_the_vehicles_state(tmp_path, fleet):
    port, fakes = fleet
    # The same system's camera (component 100, MAV_AUTOPILOT_INVALID) from the start, and from the
    # arming on a spoofer as component 0 claiming to be the autopilot: neither one's heartbeat nor
    # its position is the vehicle's (its autopilot is the component of its first autopilot HEARTBEAT).
    camera, spoofer = fakes[0].spoofer(1, 100), fakes[0].spoofer(1, 0)

    def spoof(conn):
        if not fakes[0].armed_ever:
            camera.heartbeat_send(30, 8, 0, 0, 4)
            return
        camera.heartbeat_send(30, 8, 0, 0, 4)
        spoofer.heartbeat_send(2, 12, 0, 0, 4)  # "disarmed, no mode"
        for sender in (camera, spoofer):
            sender.local_position_ned_send(fakes[0]._last + 20, 100.0, 100.0, -10.0, 0.0, 0.0, 0.0)

    fakes[0].extra = spoof
    bridge = _bridge(tmp_path, port, duration=1.0)
    try:
        bridge.connect()
        bridge.arm()
        report = bridge.fly()
    finally:
        bridge.close()
    assert _events(report) == [] and report["left_out"] == []
    assert report["ignored"]["other_component"] > 10
    assert all(abs(x[0, 1]) < 1.0 for _, x, _, _ in bridge.samples)  # never at the spoofed north 100 m


# -- the log ----------------------------------------------------------------------------------------


def test_the_log_never_writes_through_a_planted_symlink(tmp_path):
    from swarmfield.mavlink.flightlog import FlightLog

    victim = tmp_path / "victim.txt"
    victim.write_text("the user's")
    (tmp_path / ".log.parquet.part").symlink_to(victim)  # a temporary name an attacker could guess
    log = tmp_path / "log.parquet"
    log.symlink_to(tmp_path / "elsewhere.parquet")  # --log itself a dangling symlink (given --force)
    rows = FlightLog()
    rows.add("sent", 0, 1, "HEARTBEAT", {"type": 6})
    rows.write(log, True, "complete")
    assert victim.read_text() == "the user's" and not (tmp_path / "elsewhere.parquet").exists()
    assert not log.is_symlink() and pq.read_table(log).num_rows == 1
    assert sorted(os.listdir(tmp_path)) == [".log.parquet.part", "log.parquet", "victim.txt"]


def test_a_symlink_at_the_log_path_needs_force(tmp_path, capsys):
    from swarmfield.cli import main

    log = tmp_path / "log.parquet"
    log.symlink_to(tmp_path / "nowhere.parquet")
    assert (
        main(["fly", _scenario(tmp_path), "--link", "udpout:127.0.0.1:40000", "--sysid", "1,2", "--log", str(log)]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0], err
    assert log.is_symlink() and not (tmp_path / "nowhere.parquet").exists()


def test_a_log_folder_that_cannot_be_written_is_refused_before_anything_is_sent(tmp_path, fleet, capsys):
    port, fakes = fleet
    if not os.path.isdir("/proc"):
        pytest.skip("no /proc: no folder nobody can write in")
    assert _main(tmp_path, port, "--log", "/proc/swarmfield-log.parquet") == 2  # no file can be made in /proc
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--log" in err[0] and "cannot write" in err[0], err
    assert all(f.commands == [] for f in fakes)


def test_a_log_that_cannot_be_written_after_the_flight_is_one_line_and_exit_1(tmp_path, fleet, capsys, monkeypatch):
    from swarmfield.mavlink.flightlog import FlightLog

    port, _ = fleet

    def gone(self, path, complete, outcome):  # the folder removed during the flight
        raise FileNotFoundError(2, "No such file or directory")

    monkeypatch.setattr(FlightLog, "write", gone)
    assert _main(tmp_path, port) == 1
    out = capsys.readouterr()
    err = out.err.strip().splitlines()
    assert len(err) == 1 and "--log" in err[0] and "could not be written" in err[0], err
    assert "Traceback" not in out.err and json.loads(out.out)["log"] is None


def test_an_interrupted_flight_still_prints_its_one_json_object(tmp_path, fleet, capsys):
    port, fakes = fleet
    _when(lambda: fakes[1].armed_ever, lambda: (time.sleep(0.3), request_stop(signal.SIGTERM)))
    assert _main(tmp_path, port) == 128 + signal.SIGTERM
    out = capsys.readouterr()
    report = json.loads(out.out)
    assert report["complete"] is False and report["interrupted"] == "SIGTERM"
    assert "interrupted by SIGTERM" in out.err


def test_further_signals_during_the_brake_keep_the_flights_report_and_name_the_latest(tmp_path, fleet, capsys,
                                                                                     monkeypatch):  # fmt: skip
    from swarmfield.mavlink.bridge import Bridge
    from swarmfield.runtime import stop_requested

    port, fakes = fleet
    wind_down = Bridge._wind_down

    def impatient(self, *a, **k):  # Ctrl-C again and then SIGTERM while the interrupted flight brakes
        if stop_requested() is not None:
            request_stop(signal.SIGINT)
            request_stop(signal.SIGTERM)
        return wind_down(self, *a, **k)

    monkeypatch.setattr(Bridge, "_wind_down", impatient)
    _when(lambda: fakes[1].armed_ever, lambda: (time.sleep(0.3), request_stop(signal.SIGINT)))
    assert _main(tmp_path, port) == 128 + signal.SIGTERM
    out = capsys.readouterr()
    report = json.loads(out.out)
    assert report["complete"] is False and report["interrupted"] == "SIGTERM" and report["ticks"] > 0, report
    kinds = [e["event"] for e in report["events"]]
    assert "interrupted" in kinds and "brake cut short" in kinds, kinds
    assert set(report["brake"].values()) <= {"held", "cut short"}, report["brake"]
    assert "interrupted by SIGTERM" in out.err and "SIGINT" not in out.err, out.err
    assert all(f.setpoints for f in fakes)  # every vehicle was sent the brake


def test_a_stop_before_the_flight_still_prints_one_json_object(tmp_path, fleet, capsys, monkeypatch):
    from swarmfield.mavlink.bridge import Bridge

    port, _ = fleet
    warm = Bridge.warm
    monkeypatch.setattr(Bridge, "warm", lambda self: (request_stop(signal.SIGINT), warm(self)))
    assert _main(tmp_path, port) == 130
    report = json.loads(capsys.readouterr().out)
    assert report == {"complete": False, "interrupted": "SIGINT", "started": False, "log": None}


# -- one vehicle per agent --------------------------------------------------------------------------


def test_the_same_link_given_twice_is_refused_up_front(tmp_path, fleet, capsys):
    from swarmfield.cli import main

    port, fakes = fleet
    link = f"udpout:127.0.0.1:{port}"
    args = ["fly", _scenario(tmp_path), "--link", link, "--link", link, "--log", str(tmp_path / "l.parquet")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--link" in err[0] and "more than once" in err[0], err
    assert all(f.commands == [] for f in fakes)


def test_two_spellings_of_one_vehicle_are_refused_at_connect(tmp_path, fleet, capsys):
    from swarmfield.cli import main

    port, fakes = fleet
    links = [f"udpout:127.0.0.1:{port}", f"udpout:localhost:{port}"]  # both reach system 1
    args = ["fly", _scenario(tmp_path), *[x for link in links for x in ("--link", link)]]
    assert main([*args, "--log", str(tmp_path / "l.parquet"), "--connect-timeout", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "agents 0 and 1 are one vehicle" in err[0], err
    assert all(f.commands == [] for f in fakes)


# -- the command protocol ---------------------------------------------------------------------------


def test_an_arming_in_progress_is_waited_for_not_sent_again(tmp_path, fleet, capsys):
    port, fakes = fleet
    fakes[1].in_progress[400] = 0.6  # IN_PROGRESS, then ACCEPTED 0.6 s later
    assert _main(tmp_path, port) == 0
    report = json.loads(capsys.readouterr().out)
    assert _events(report) == [] and report["left_out"] == []
    assert [c[1] for c in fakes[1].commands if c[0] == 400] == [1.0]  # sent once


def test_an_arming_in_progress_with_no_final_answer_is_refused_after_one_try(tmp_path, fleet, capsys):
    port, fakes = fleet
    fakes[1].in_progress[400] = None  # IN_PROGRESS and nothing more
    assert _main(tmp_path, port) == 3
    out = capsys.readouterr()
    refused = [e for e in json.loads(out.out)["events"] if e["event"] == "refused"]
    assert [e["agent"] for e in refused] == [1] and "no final answer" in refused[0]["why"]
    assert [c[1] for c in fakes[1].commands if c[0] == 400] == [1.0, 0.0]  # once, then its disarm


# -- options ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra, field, words",
    [
        (["--failsafe", "0=land", "--failsafe", "0=hold"], "--failsafe", "agent 0 given both land and hold"),
        (["--failsafe", "land", "--failsafe", "hold"], "--failsafe", "given both land and hold"),
        (["--origin", "1e300,0,0"], "--origin", "within 1e6 m"),
    ],
)
def test_conflicting_failsafes_and_a_far_origin_are_refused(tmp_path, capsys, extra, field, words):
    from swarmfield.cli import main

    args = ["fly", _scenario(tmp_path), "--link", "udpout:127.0.0.1:40000", "--sysid", "1,2"]
    assert main([*args, "--log", str(tmp_path / "l.parquet"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and words in err[0], err
    assert not (tmp_path / "l.parquet").exists()


def test_another_ground_stations_ack_is_not_the_answer_to_the_bridges_command(tmp_path, fleet):
    """A vehicle's link sends every peer each COMMAND_ACK; one addressed to another ground station
    (system 200) that accepts an arming is not the bridge's: its own DENIED refuses the vehicle."""
    port, fakes = fleet
    fakes[0].refuse[400] = 1  # MAV_RESULT_TEMPORARILY_REJECTED for the bridge's arming
    real = fakes[0].conn.mav.command_ack_send

    def with_a_foreign_accept(command, result, *rest):
        if command == 400:  # first, the acceptance of another ground station's arming, addressed to it
            real(command, 0, 0, 0, 200, 190)
        real(command, result, 0, 0, 255, 190)

    fakes[0].conn.mav.command_ack_send = with_a_foreign_accept
    bridge = _bridge(tmp_path, port)
    try:
        bridge.connect()
        bridge.arm()
    finally:
        bridge.close()
    assert bridge.agents[0].refused is not None and "arming" in bridge.agents[0].refused, bridge.agents[0].refused
    assert bridge.agents[1].refused is None
    assert bridge.ignored["ack_not_ours"] >= 1

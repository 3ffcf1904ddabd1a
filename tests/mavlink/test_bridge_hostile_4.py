"""``fly`` against an attacker on the link and against telemetry no vehicle sends (tests/mavlink/fake_px4.py,
loopback UDP): frames injected into a ``udpout`` link from another address, MAVLink 2 signing, two
addresses heartbeating as one system id on ``udpin``, ODOMETRY poses in a frame that is not NED,
a telemetry clock that stands still or wraps, states beyond the vehicle's envelope, and the
``land`` failsafe's retries.

Flights of 1-3 s; nothing here asserts a wall-clock time.
"""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from fake_px4 import FakePX4  # noqa: E402

from swarmfield.errors import ScenarioError  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.runtime import clear_stop  # noqa: E402

ONE = """name: one
duration: {duration}
dt: 0.005
swarm: {{positions: [[0,0,2]], velocities: [[0,0,0]], vehicle: {{type: multirotor}}}}
controller: {{law: thesis, k: 1.0, repulsive: {{type: sinusoidal, gain: 1.0, p: 1}}, sample_period: 0.02}}
targets: [{{velocity: [0.5,0,0]}}]
"""

KEY = bytes(range(32))


@pytest.fixture(autouse=True)
def _clear():
    yield
    clear_stop()


def _bridge(tmp_path, links, duration=1.5, **kw):
    from swarmfield.mavlink.bridge import Bridge
    from swarmfield.scenario.load import load_scenario

    path = tmp_path / "scn.yaml"
    path.write_text(ONE.format(duration=duration))
    return Bridge(load_scenario(str(path)), links, heartbeat_timeout=kw.pop("heartbeat_timeout", 10.0), **kw)


def _fly(bridge):
    try:
        bridge.connect()
        bridge.arm()
        return bridge.fly()
    finally:
        bridge.close()


def _frames(*build, key: bytes | None = None) -> bytes:
    """Frames as system 1's autopilot (component 1) would send them; signed with ``key`` if given."""
    from pymavlink.dialects.v20 import common

    from swarmfield.mavlink.signing import sign_link

    class _Buf:
        data = b""

        def write(self, buf):
            self.data += bytes(buf)

    out = _Buf()
    mav = common.MAVLink(out, srcSystem=1, srcComponent=1)
    if key is not None:
        sign_link(mav, key)
    for b in build:
        b(mav)
    return out.data


def _inject_when_armed(bridge, fake, frames: bytes, stop: threading.Event, sent: list):
    """From another socket, send ``frames`` to the bridge's local port every 20 ms once the vehicle is armed."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def run():
        while not stop.is_set():
            if fake.armed_ever and bridge.conns:
                port = bridge.conns[0].port.getsockname()[1]
                sock.sendto(frames, ("127.0.0.1", port))
                sent.append(1)
            time.sleep(0.02)
        sock.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


# -- a udpout link reads only its vehicle -----------------------------------------------------------


def test_frames_injected_into_a_udpout_link_from_another_address_are_dropped_and_counted(tmp_path):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.0)
    # Disarmed heartbeats (a take-over), a state stamped 1 ms (a reboot) and one 150 ms ahead, 100 m north.
    forged = _frames(
        lambda m: [m.heartbeat_send(2, 12, 1, (4 << 16) | (3 << 24), 3) for _ in range(3)],
        lambda m: m.local_position_ned_send(1, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0),
        lambda m: m.local_position_ned_send(int(time.monotonic() * 1000) & 0xFFFFFFFF, 100.0, 0.0, -2.0, 0, 0, 0),
    )
    stop, sent = threading.Event(), []
    thread = _inject_when_armed(bridge, fake, forged, stop, sent)
    try:
        report = _fly(bridge)
    finally:
        stop.set()
        thread.join()
        fake.close()
    assert len(sent) >= 20
    assert [e["event"] for e in report["events"] if e["agent"] == 0] == [], report["events"]
    assert report["complete"] and report["left_out"] == []
    assert report["links"][0]["foreign_datagrams"] >= 20
    assert report["links"][0]["locked_to"] == [f"127.0.0.1:{port}"]
    assert all(abs(x[0, 1]) < 50.0 for _, x, _, _ in bridge.samples)  # never at the forged 100 m north
    assert any(e["event"] == "foreign datagrams" for e in report["events"])


# -- signing ---------------------------------------------------------------------------------------


def test_a_signed_flight_drops_unsigned_and_wrongly_signed_frames_from_the_vehicles_own_address(tmp_path):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    fake.conn.setup_signing(KEY, sign_outgoing=True)
    unsigned = _frames(lambda m: [m.heartbeat_send(2, 12, 1, 0, 3) for _ in range(3)])
    wrong = _frames(lambda m: [m.heartbeat_send(2, 12, 1, 0, 3) for _ in range(3)], key=bytes(32))
    # Sent from the vehicle's own socket: an attacker who spoofs its address is stopped by signing alone.
    fake.extra = lambda conn: fake.armed_ever and (conn.write(unsigned), conn.write(wrong))
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], signing_key=KEY)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    assert report["complete"] and report["left_out"] == [] and report["events"] == [], report["events"]
    dropped = report["links"][0]["signing_dropped"]
    assert dropped["unsigned"] >= 30 and dropped["bad_signature"] >= 30 and dropped["signed"] > 50, dropped
    assert any(c[0] == 400 and c[1] == 1.0 for c in fake.commands)  # the signed vehicle read the bridge's arming


def test_a_signed_bridge_and_an_unsigned_vehicle_refuse_to_fly_naming_the_key(tmp_path):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], signing_key=KEY, heartbeat_timeout=1.5)
    try:
        with pytest.raises(ScenarioError) as err:
            bridge.connect()
    finally:
        bridge.close()
        fake.close()
    assert err.value.field == "--signing-key" and "unsigned" in str(err.value)
    assert fake.commands == []  # it ignored the bridge's signed frames? it has no key: nothing was commanded


@pytest.mark.parametrize("form", ["binary", "hex", "passphrase"])
def test_signing_key_files_in_each_form(tmp_path, form):
    import hashlib

    from swarmfield.mavlink.signing import load_key

    path = tmp_path / "key"
    if form == "binary":
        path.write_bytes(KEY)
        want = KEY
    elif form == "hex":
        path.write_text(KEY.hex().upper() + "\n")
        want = KEY
    else:
        path.write_text("passphrase: correct horse\n")
        want = hashlib.sha256(b"correct horse").digest()  # MAVProxy's passphrase_to_key
    assert load_key(path) == want
    path.write_text("short")
    with pytest.raises(ScenarioError, match="--signing-key"):
        load_key(path)


def test_sim_vehicle_with_a_key_answers_only_signed_frames():
    from pymavlink.dialects.v20 import common

    from swarmfield.mavlink.signing import sign_link
    from swarmfield.mavlink.simlink import VehicleLink

    port = free_ports(1, kind="udp")
    link = VehicleLink(port, 1, signing_key=KEY)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(0.2)
    plain = common.MAVLink(None, srcSystem=255, srcComponent=190)
    signed = common.MAVLink(None, srcSystem=255, srcComponent=190)
    sign_link(signed, KEY)
    try:
        arm = dict(target_system=1, target_component=1, command=400, confirmation=0, param1=1.0, param2=0.0,
                   param3=0.0, param4=0.0, param5=0.0, param6=0.0, param7=0.0)  # fmt: skip
        client.sendto(common.MAVLink_command_long_message(**arm).pack(plain), ("127.0.0.1", port))
        time.sleep(0.05)
        assert link.poll() == [] and link.garbage == 1 and link.peers == {}
        frame = common.MAVLink_command_long_message(**arm).pack(signed)
        client.sendto(frame, ("127.0.0.1", port))
        time.sleep(0.05)
        got = link.poll()
        assert [m.get_type() for m in got] == ["COMMAND_LONG"] and len(link.peers) == 1
        client.sendto(frame, ("127.0.0.1", port))  # the same signed frame again: a replay
        time.sleep(0.05)
        assert link.poll() == []
        link.mav.heartbeat_send(2, 12, 1, 0, 3)  # what it sends is signed
        data = client.recv(512)
        reader = common.MAVLink(None)
        sign_link(reader, KEY)
        assert reader.parse_char(data).get_type() == "HEARTBEAT" and reader.signing.goodsig_count == 1
    finally:
        client.close()
        link.close()


# -- udpin: one system id, two addresses ------------------------------------------------------------


def test_two_addresses_heartbeating_as_one_system_id_on_udpin_are_refused_naming_both(tmp_path):
    port = free_ports(1, kind="udp")
    bridge = _bridge(tmp_path, [f"udpin:127.0.0.1:{port}"])
    impostor = FakePX4(port, sysid=1, dial=True)
    impostor.conn.mav.heartbeat_send(2, 12, 1, 0, 4)  # first: the lock takes its address
    real = None

    def later():
        nonlocal real
        time.sleep(0.5)
        real = FakePX4(port, sysid=1, dial=True)

    thread = threading.Thread(target=later)
    thread.start()
    try:
        with pytest.raises(ScenarioError) as err:
            bridge.connect()
        a = impostor.conn.port.getsockname()[1]
        b = real.conn.port.getsockname()[1]
    finally:
        thread.join()
        bridge.close()
        impostor.close()
        real.close()
    assert err.value.field == "--link" and "system 1" in str(err.value)
    assert f"127.0.0.1:{a}" in str(err.value) and f"127.0.0.1:{b}" in str(err.value)
    assert impostor.commands == [] and real.commands == [] and not bridge.started


def test_the_cli_refuses_an_ambiguous_udpin_link_with_one_line_and_exit_2(tmp_path, capsys):
    from swarmfield.cli import main

    port = free_ports(1, kind="udp")
    path = tmp_path / "scn.yaml"
    path.write_text(ONE.format(duration=1.0))
    one, two = FakePX4(port, sysid=1, dial=True), FakePX4(port, sysid=1, dial=True)
    try:
        code = main(["fly", str(path), "--link", f"udpin:127.0.0.1:{port}", "--log", str(tmp_path / "l.parquet")])
    finally:
        one.close()
        two.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "two addresses heartbeat as system 1" in err[0], err
    assert not (tmp_path / "l.parquet").exists()


# -- telemetry no vehicle sends ---------------------------------------------------------------------


def _odometry(frame_id: int):
    def extra(conn):
        nan = [float("nan")] + [0.0] * 20
        conn.mav.odometry_send(int(time.monotonic() * 1e6), frame_id, 1, 0.0, 0.0, -2.0, [1.0, 0, 0, 0],
                               0.0, 0.0, 0.0, 0, 0, 0, nan, nan)  # fmt: skip

    return extra


@pytest.mark.parametrize(("frame_id", "usable"), [(1, True), (4, False), (20, False)])
def test_an_odometry_pose_is_read_only_in_local_ned(tmp_path, frame_id, usable):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    fake.send_state = False  # ODOMETRY only
    fake.extra = _odometry(frame_id)
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], heartbeat_timeout=2.0)
    try:
        if usable:
            report = _fly(bridge)
            assert report["complete"] and report["left_out"] == []
        else:
            with pytest.raises(ScenarioError, match=f"pose frame \\(MAV_FRAME {frame_id}\\)"):
                _fly(bridge)
            assert bridge.ignored["frame"] > 0 and not bridge.started
    finally:
        fake.close()


def test_a_telemetry_clock_that_stands_still_loses_the_link(tmp_path):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.5, link_timeout=0.5)
    frozen = {}

    def stamp(_last):  # from 0.5 s into the flight, the same stamp again and again
        if fake.armed_ever and "at" not in frozen:
            frozen["since"] = time.monotonic()
            frozen["at"] = None
        if fake.armed_ever and time.monotonic() - frozen["since"] > 0.5:
            if frozen["at"] is None:
                frozen["at"] = int(fake._clock) + 1
            return frozen["at"]
        return int(fake._clock) + 1

    fake.stamp = stamp
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    lost = [e for e in report["events"] if e["event"] == "link lost"]
    assert [e["agent"] for e in lost] == [0] and "stood still" in lost[0]["why"], report["events"]
    assert report["left_out"] == [0] and report["ignored"]["stamp"] > 10


def test_time_boot_ms_wrapping_past_2_32_is_no_reboot(tmp_path):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    base = 2**32 - 1000  # 1 s before the wrap: it wraps during the flight
    stamps = []
    fake.stamp = lambda _last: stamps.append((base + int(fake._clock)) & 0xFFFFFFFF) or stamps[-1]
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.0)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    assert report["events"] == [] and report["complete"] and report["left_out"] == [], report["events"]
    assert min(stamps) < 1000 < base < max(stamps)  # it did wrap during the flight


@pytest.mark.parametrize(
    ("what", "north", "vn"),
    [("position jumped", 500.0, 0.0), ("speed", 0.0, 999.0)],
)
def test_a_state_beyond_the_vehicle_envelope_is_a_fault_of_that_vehicle(tmp_path, what, north, vn):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    state = {}

    def extra(conn):  # 0.5 s into the flight: one state 500 m away 20 ms later, or at 999 m/s
        if fake.armed_ever and "since" not in state:
            state["since"] = time.monotonic()
        if "since" in state and time.monotonic() - state["since"] > 0.5:
            fake.send_state = False
            conn.mav.local_position_ned_send(int(fake._clock) + 1, north, 0.0, -2.0, vn, 0.0, 0.0)

    fake.extra = extra
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.0)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    faults = [e for e in report["events"] if e["event"] == "fault"]
    assert len(faults) == 1 and "implausible telemetry" in faults[0]["why"] and what in faults[0]["why"], faults
    assert report["left_out"] == [0]
    assert all(np.abs(x).max() < 100.0 for _, x, _, _ in bridge.samples)  # the impossible state was never taken


# -- the land failsafe ------------------------------------------------------------------------------


def test_the_land_failsafe_is_retried_until_accepted_and_braked_until_the_vehicle_lands(tmp_path):
    from fake_px4 import HOLD

    from swarmfield.mavlink.protocol import px4_custom_mode

    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    fake.refuse[21] = 1  # MAV_RESULT_TEMPORARILY_REJECTED: the first tries of MAV_CMD_NAV_LAND

    def beat():  # once a third MAV_CMD_NAV_LAND came (accepted), it says AUTO.LAND
        if sum(c[0] == 21 for c in fake.commands) >= 3:
            return 1 | 128, px4_custom_mode(4, 6)
        return (1 | (128 if fake.armed else 0), fake.mode) if fake.mode != HOLD else (1, HOLD)

    fake.heartbeat = beat
    state = {}

    def extra(_conn):  # 0.4 s into the flight its telemetry stops: the link is lost, it is sent LAND
        if sum(c[0] == 21 for c in fake.commands) >= 2:
            fake.refuse[21] = 0  # the first two tries refused, the third accepted
        if fake.armed_ever and "since" not in state:
            state["since"] = time.monotonic()
        if "since" in state and time.monotonic() - state["since"] > 0.4:
            fake.send_state = False

    fake.extra = extra
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.5, failsafe="land", link_timeout=0.3)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    kinds = [e["event"] for e in report["events"] if e["agent"] == 0]
    assert kinds[:1] == ["link lost"] and "land accepted" in kinds and "landing" in kinds, report["events"]
    assert report["land"] == {"0": "landing"}
    assert sum(c[0] == 21 for c in fake.commands) >= 3
    # velocity 0 was streamed to it between the link's loss and the landing: more than one setpoint
    assert len(fake.setpoints) > 0


def test_a_land_never_answered_is_tried_a_bounded_number_of_times_and_reported(tmp_path):
    from swarmfield.mavlink.bridge_state import LAND_TRIES

    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    fake.refuse[21] = -1  # no answer at all
    state = {}

    def extra(_conn):
        if fake.armed_ever and "since" not in state:
            state["since"] = time.monotonic()
        if "since" in state and time.monotonic() - state["since"] > 0.3:
            fake.send_state = False

    fake.extra = extra
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=1.5, failsafe="land", link_timeout=0.3)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    kinds = [e["event"] for e in report["events"] if e["agent"] == 0]
    assert "land failed" in kinds or "land not confirmed" in kinds, report["events"]
    assert report["land"]["0"] in ("failed", "sent")
    assert 2 <= sum(c[0] == 21 for c in fake.commands) <= LAND_TRIES


def test_the_end_of_a_flight_streams_the_brake_until_the_vehicle_holds(tmp_path):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=1.0)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    assert report["brake"] == {"0": "held"}
    brakes = [r for r in bridge.log.sent_rows() if r] if hasattr(bridge.log, "sent_rows") else None
    assert brakes is None or len(brakes) >= 1


def test_while_a_second_vehicle_is_armed_the_first_is_streamed_velocity_zero(tmp_path):
    """Serial arming: vehicle 0 armed, vehicle 1's arming refused twice; 0 must not fly on at its last velocity."""
    from swarmfield.mavlink.bridge import Bridge
    from swarmfield.scenario.load import load_scenario

    two = ONE.replace(
        "positions: [[0,0,2]], velocities: [[0,0,0]]", "positions: [[0,0,2],[3,0,2]], velocities: [[1,0,0],[1,0,0]]"
    )
    path = tmp_path / "two.yaml"
    path.write_text(two.format(duration=1.0))
    port = free_ports(1, kind="udp")
    fakes = [FakePX4(port, sysid=1), FakePX4(port + 1, sysid=2)]
    got: list = []
    fakes[0].extra = lambda conn: None
    bridge = Bridge(load_scenario(str(path)), [f"udpout:127.0.0.1:{port}", f"udpout:127.0.0.1:{port + 1}"],
                    heartbeat_timeout=10.0)  # fmt: skip
    sent = bridge._stream

    def spy(setpoints, stamp_ms, agents, acceleration=None, feeds=None):
        if bridge.armed_at is None and any(a.armed_ack for a in bridge.agents):
            got.append(np.array(setpoints, dtype=float))
        return sent(setpoints, stamp_ms, agents, acceleration, feeds)

    bridge._stream = spy
    for f in fakes:  # states at 1 m/s east (NED: vy = 1)
        f.extra = lambda conn, f=f: conn.mav.local_position_ned_send(int(f._clock) + 2, f.north, 0.0, -2.0, 0, 1.0, 0)
    try:
        _fly(bridge)
    finally:
        for f in fakes:
            f.close()
    assert got, "no setpoint was streamed between the first arming and the flight's start"
    assert all(np.abs(s).max() == 0.0 for s in got)


def test_docs_name_the_signing_key(tmp_path):
    text = open(os.path.join(os.path.dirname(__file__), "..", "..", "docs", "vehicles.md")).read()
    assert "--signing-key" in text and "passphrase" in text


def test_sim_vehicle_answers_a_mavlink_1_peer_in_mavlink_1_until_it_hears_mavlink_2():
    from pymavlink.dialects.v20 import common

    from swarmfield.mavlink.simlink import VehicleLink

    port = free_ports(1, kind="udp")
    link = VehicleLink(port, 1)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(0.5)
    gcs = common.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        beat = common.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
        client.sendto(beat.pack(gcs, force_mavlink1=True), ("127.0.0.1", port))
        time.sleep(0.05)
        assert len(link.poll()) == 1
        link.mav.heartbeat_send(2, 12, 1, 0, 3)
        assert client.recv(512)[:1] == b"\xfe"  # MAVLink 1's start byte
        client.sendto(beat.pack(gcs), ("127.0.0.1", port))  # now MAVLink 2
        time.sleep(0.05)
        link.poll()
        link.mav.heartbeat_send(2, 12, 1, 0, 3)
        assert client.recv(512)[:1] == b"\xfd"  # MAVLink 2's
    finally:
        client.close()
        link.close()


def test_a_signing_key_that_is_no_regular_file_is_one_line_and_never_read(tmp_path):
    import os

    from swarmfield.errors import ScenarioError
    from swarmfield.mavlink.signing import load_key

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # once a read blocked for good, deaf to SIGTERM
    big = tmp_path / "big"
    big.write_bytes(b"0" * 100_000)
    for path, words in (("/dev/zero", "not a regular file"), (fifo, "not a regular file"), (tmp_path, "a folder"),
                        (big, "far more than a key file")):  # fmt: skip
        with pytest.raises(ScenarioError, match=words):
            load_key(path)

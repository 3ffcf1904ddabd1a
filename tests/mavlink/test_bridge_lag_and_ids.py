"""``fly`` against links that lag and links that carry two vehicles: five loopback vehicles (``sim-vehicle``),
vehicle 0 behind a relay on a thread of the test (a radio that buffers its datagrams, a router that
carries vehicles 0 and 1 and holds vehicle 0's frames back).

Telemetry that falls behind the wall clock is a fault of its vehicle (bridge_telemetry ``_fresh``,
``STATE_LAG``); a link on which two autopilots answer without ``--sysid``, and two agents that answer
as one system id, are refused at connect with nothing sent. Nothing here asserts a wall-clock time.
"""

from __future__ import annotations

import collections
import json
import os
import select
import socket
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("pymavlink")

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as dialect  # noqa: E402

from swarmfield.ports import free_ports  # noqa: E402

PLANT = ["--set", "swarm.vehicle=multirotor", "--set", "controller.sample_period=0.02"]


def _cli(*args):
    return [sys.executable, "-m", "swarmfield", *args]


class _Relay(threading.Thread):
    """127.0.0.1:``listen`` relays the bridge to the vehicles at ``vehicles`` (ports) and back.

    ``delay(stamp_s)`` is how late (s) a datagram of the first vehicle is delivered to the bridge once
    its LOCAL_POSITION_NED is stamped ``stamp_s`` (in order, nothing lost); the first vehicle's frames
    are dropped for ``hold`` s from the bridge's first datagram. It counts the commands and setpoints
    the bridge sent (``commands``).
    """

    def __init__(self, listen: int, vehicles: list[int], delay=None, hold: float = 0.0):
        super().__init__(daemon=True)
        self.bridge_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_side.bind(("127.0.0.1", listen))
        self.vehicle_sides = []
        for port in vehicles:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.connect(("127.0.0.1", port))
            self.vehicle_sides.append(s)
        self.delay, self.hold = delay, hold
        self.commands = 0
        self.done = threading.Event()

    def run(self) -> None:
        parser, to_vehicle = dialect.MAVLink(None), dialect.MAVLink(None)
        parser.robust_parsing = to_vehicle.robust_parsing = True
        queue: collections.deque = collections.deque()
        bridge, first, lag = None, None, 0.0
        while not self.done.is_set():
            ready, _, _ = select.select([self.bridge_side, *self.vehicle_sides], [], [], 0.002)
            now = time.monotonic()
            while queue and queue[0][0] <= now:
                self.bridge_side.sendto(queue.popleft()[1], bridge)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.bridge_side:
                    bridge, first = addr, first or now
                    for m in to_vehicle.parse_buffer(data) or []:
                        self.commands += m.get_type() in ("COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED")
                    for v in self.vehicle_sides:
                        try:
                            v.send(data)
                        except OSError:
                            pass
                    continue
                if bridge is None or sock is not self.vehicle_sides[0]:
                    if bridge is not None:
                        self.bridge_side.sendto(data, bridge)
                    continue
                if now - first < self.hold:
                    continue
                if self.delay is not None:
                    for m in parser.parse_buffer(data) or []:
                        if m.get_type() == "LOCAL_POSITION_NED":
                            lag = max(lag, self.delay(m.time_boot_ms / 1000.0))  # in order: never less
                if lag > 0:
                    queue.append((now + lag, data))
                else:
                    self.bridge_side.sendto(data, bridge)


def _run(tmp_path, relay_of, duration: float = 3.0, fly_args=()):
    """Fly Case I with vehicle 0's link through ``relay_of(listen, port)``; the fly run, its report, the relay."""
    port = free_ports(6, kind="udp")
    sim = subprocess.Popen(
        _cli("sim-vehicle", "case1", *PLANT, "--set", f"duration={duration}", "--port", str(port)),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    relay = relay_of(port + 5, port)
    relay.start()
    links = [f"udpout:127.0.0.1:{port + 5}", *[f"udpout:127.0.0.1:{port + k}" for k in range(1, 5)]]
    log = tmp_path / "log.parquet"
    try:
        fly = subprocess.run(
            _cli("fly", "case1", *PLANT, "--set", f"duration={duration}", *[x for a in links for x in ("--link", a)],
                 "--json", "--log", str(log), "--connect-timeout", "20", *fly_args),
            capture_output=True, text=True, timeout=240,
        )  # fmt: skip
    finally:
        relay.done.set()
        sim.kill()
        sim.wait()
    assert "Traceback" not in fly.stderr, fly.stderr
    report = json.loads(fly.stdout) if fly.returncode != 2 else None
    return fly, report, relay, log


# -- telemetry that falls behind ----------------------------------------------------------------------


def _lag_fault(fly, report):
    assert fly.returncode == 3 and "agent 0" in fly.stderr, (fly.returncode, fly.stderr)
    faults = [e for e in report["events"] if e["event"] == "fault"]
    assert [e["agent"] for e in faults] == [0], report["events"]
    assert "behind the wall clock" in faults[0]["why"] and faults[0]["failsafe"] == "brake", faults
    lag = float(faults[0]["why"].split("telemetry ")[1].split(" s")[0])
    assert lag > 0.25, faults  # STATE_LAG, plus a control period
    lost = [e for e in report["events"] if e["event"] == "link lost"]
    assert all(e["agent"] == 0 and e["t"] >= faults[0]["t"] for e in lost), report["events"]  # a fault, not silence
    assert report["left_out"] == [0]  # the other four flew on, to the end
    assert report["complete"]


@pytest.mark.heavy
def test_telemetry_delayed_by_a_buffering_radio_is_that_vehicles_fault(tmp_path):
    """From t = 1 s every datagram of vehicle 0 arrives 0.8 s late, in order, none lost: its states are
    0.8 s old when taken. A fault of vehicle 0 (its failsafe), not a flight on second-old states."""
    fly, report, _, _ = _run(tmp_path, lambda listen, port: _Relay(listen, [port], lambda t: 0.8 if t >= 1.0 else 0))
    _lag_fault(fly, report)


@pytest.mark.heavy
def test_a_latency_that_builds_up_is_caught_whatever_the_link_timeout(tmp_path):
    """From t = 1 s the radio's buffer fills: each datagram 0.3 s later per second of its stamp. No gap
    between states is longer than a few ticks, so even a link timeout of 0.3 s never fires; the lag does."""
    fly, report, _, _ = _run(
        tmp_path,
        lambda listen, port: _Relay(listen, [port], lambda t: max(0.0, 0.3 * (t - 1.0))),
        fly_args=["--link-timeout", "0.3"],
    )
    _lag_fault(fly, report)


@pytest.mark.heavy
def test_a_constant_latency_is_no_lag(tmp_path):
    """Vehicle 0's datagrams 0.4 s late from its first state on, before the flight: a constant offset between
    its clock and the wall's (the link's own latency) is learned from the best samples, not a fault."""
    fly, report, _, _ = _run(tmp_path, lambda listen, port: _Relay(listen, [port], lambda t: 0.4))
    assert [e for e in report["events"] if e["event"] in ("fault", "link lost")] == [], report["events"]
    assert report["complete"] and report["left_out"] == []


# -- one vehicle per agent, one agent per vehicle -------------------------------------------------------


def _refused(fly, relay, log, words):
    assert fly.returncode == 2, (fly.returncode, fly.stderr)
    err = fly.stderr.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert relay.commands == 0  # no mode request, no arming, no setpoint to either vehicle of the router
    assert not log.exists()  # the log is written once commands are sent: none were


@pytest.mark.heavy
def test_a_link_on_which_two_autopilots_answer_needs_sysid(tmp_path):
    """A router carrying vehicles 0 and 1 (vehicle 0's frames held back 1.2 s, so vehicle 1 answers first)
    and four links of their own: without --sysid, which of the two is agent 0? Refused, naming --sysid."""
    fly, _, relay, log = _run(tmp_path, lambda listen, port: _Relay(listen, [port, port + 1], hold=1.2))
    _refused(fly, relay, log, ["--sysid", "[1, 2]", "answer on this link"])


@pytest.mark.heavy
def test_two_agents_answering_as_one_system_id_are_refused(tmp_path):
    """The router's vehicle 0 never answers: agent 0 resolves to system 2, which agent 1's own link reaches too
    (another address, so no duplicate endpoint). Two agents, one vehicle: refused before any command."""
    fly, _, relay, log = _run(tmp_path, lambda listen, port: _Relay(listen, [port, port + 1], hold=1e9))
    _refused(fly, relay, log, ["--link", "agents 0 and 1 both answer as system 2"])

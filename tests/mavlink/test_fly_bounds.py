"""Small refusals and exit codes of ``fly`` and ``sim-vehicle``: a vehicle answering as the bridge's own
system id, absurd timeouts, a TCP link nobody listens on, ``--port 0``, sim-vehicle stopped by a signal,
and two signals in a row."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink")

from fake_px4 import FakePX4  # noqa: E402

from swarmfield.ports import free_ports  # noqa: E402

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
ONE = """name: one
duration: 1.0
dt: 0.005
swarm: {positions: [[0,0,2]], velocities: [[0,0,0]], vehicle: {type: multirotor}}
controller: {law: thesis, k: 1.0, repulsive: {type: sinusoidal, gain: 1.0, p: 1}, sample_period: 0.02}
targets: [{velocity: [0.5,0,0]}]
"""


def _fly(tmp_path, *args):
    from swarmfield.cli import main

    scn = tmp_path / "one.yaml"
    scn.write_text(ONE)
    return main(["fly", str(scn), "--log", str(tmp_path / "log.parquet"), *args])


def test_a_vehicle_answering_as_system_id_255_is_refused(tmp_path, capsys):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port, sysid=255)
    try:
        code = _fly(tmp_path, "--link", f"udpout:127.0.0.1:{port}", "--connect-timeout", "2")
    finally:
        fake.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "system id 255" in err[0], err
    assert fake.commands == []
    assert _fly(tmp_path, "--link", f"udpout:127.0.0.1:{port}", "--sysid", "255") == 2
    assert "1 to 254" in capsys.readouterr().err


@pytest.mark.parametrize("option", ["--link-timeout", "--connect-timeout", "--peer-timeout"])
def test_absurd_timeouts_are_refused(tmp_path, capsys, option):
    assert _fly(tmp_path, "--link", "udpout:127.0.0.1:14540", option, "1e308") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0] and "at most" in err[0], err


def test_a_tcp_link_nobody_listens_on_is_one_line(tmp_path):
    port = free_ports(1)
    scn = tmp_path / "one.yaml"
    scn.write_text(ONE)
    proc = subprocess.run(
        [sys.executable, "-m", "swarmfield", "fly", str(scn), "--link", f"tcp:127.0.0.1:{port}",
         "--log", str(tmp_path / "log.parquet")],
        capture_output=True, text=True, env=ENV, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and proc.stdout == "", proc.stdout
    assert len(proc.stderr.strip().splitlines()) == 1 and "cannot open" in proc.stderr, proc.stderr


def test_sim_vehicle_port_0_says_what_a_port_is(capsys):
    from swarmfield.cli import main

    assert main(["sim-vehicle", "case1", "--set", "swarm.vehicle=multirotor", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "1 to 65535" in err and "room" not in err, err


@pytest.mark.parametrize("speed", ["2", "1"])
def test_sim_vehicle_refuses_speed_with_lockstep_in_one_line(capsys, monkeypatch, speed):
    from swarmfield.cli import main
    from swarmfield.mavlink import simvehicle

    def served(*_a, **_k):  # refused before any vehicle is served: this is never reached
        raise AssertionError("the vehicles were served")

    monkeypatch.setattr(simvehicle, "SimFleet", served)

    port = free_ports(5, kind="udp")
    args = ["sim-vehicle", "case1", "--set", "swarm.vehicle=multirotor", "--port", str(port), "--lockstep"]
    assert main([*args, "--speed", speed]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--speed" in err[0] and "--lockstep" in err[0], err


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sim_vehicle_stopped_by_a_signal_exits_128_plus_it(tmp_path, sig, code):
    port = free_ports(5, kind="udp")
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmfield", "sim-vehicle", "case1", "--set", "swarm.vehicle=multirotor",
         "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    time.sleep(4.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert signal.Signals(sig).name in err


def test_a_second_signal_is_the_one_said_and_the_exit_codes():
    from swarmfield.runtime import clear_stop, request_stop, stop_requested

    try:
        request_stop(signal.SIGINT)
        with pytest.raises(KeyboardInterrupt) as exc:
            request_stop(signal.SIGTERM)
        assert exc.value.signum == signal.SIGTERM and stop_requested() == signal.SIGTERM
    finally:
        clear_stop()


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (
            ["--link", "udpout:127.0.0.1:39999", "--link", "udpout:localhost:39999"],
            "--link: agents 0 and 1 are one vehicle",
        ),
        (
            ["--link", "udpout:127.0.0.1:39999", "--link", "udpout:127.0.0.1:39998", "--signing-key", "nonexist"],
            "--signing-key",
        ),
        (
            ["--link", "udpout:127.0.0.1:39999", "--link", "udpout:127.0.0.1:39998", "--failsafe", "5=land"],
            "--failsafe: agent 5",
        ),
    ],
)
def test_a_dry_run_refuses_what_the_flight_would(tmp_path, capsys, args, field):
    """A dry run applies the real run's checks: a vehicle under two addresses, an unreadable signing
    key, a failsafe for an agent the scenario does not have."""
    from swarmfield.cli import main

    code = main(["fly", "case1", "--set", "swarm.formation.ring.count=2", *args, "--dry-run"])
    err = capsys.readouterr().err
    assert code == 2 and field in err and len(err.strip().splitlines()) == 1


def test_the_same_dry_run_with_good_input_prints_the_plan(capsys):
    from swarmfield.cli import main

    links = ["--link", "udpout:127.0.0.1:39999", "--link", "udpout:127.0.0.1:39998"]
    assert main(["fly", "case1", "--set", "swarm.formation.ring.count=2", *links, "--dry-run"]) == 0
    assert "2 agents" in capsys.readouterr().out


def test_the_warm_up_flies_a_few_seconds_of_a_long_scenario_not_its_whole_duration(tmp_path, monkeypatch):
    from swarmfield.mavlink import bridge_arming
    from swarmfield.mavlink.bridge import Bridge
    from swarmfield.scenario.load import load_scenario

    scn = load_scenario("case1", ["swarm.vehicle=multirotor", "controller.sample_period=0.02", "duration=1000"])
    calls = []
    real = bridge_arming.Controller

    class Counted(real):
        def command(self, *a, **k):
            calls.append(1)
            return super().command(*a, **k)

    monkeypatch.setattr(bridge_arming, "Controller", Counted)
    bridge = Bridge(scn, [f"udpout:127.0.0.1:{39990 + i}" for i in range(5)])
    try:
        bridge.warm()
    finally:
        bridge.close()
    assert 0 < len(calls) <= 1500, len(calls)  # a few seconds' ticks, at most 30 s of the 1000 s at 50 Hz


def test_a_stop_signal_after_the_command_said_its_line_is_ignored_by_the_exiting_process(tmp_path):
    # The flight's line names one signal and the exit code is 128 + it: a further signal that came
    # after the command's end must not end the process through the default handler (another code).
    from swarmfield.cli import main

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert main(["recover-log", str(tmp_path / "none.inflight.arrows")], exiting=True) == 2
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert main(["recover-log", str(tmp_path / "none.inflight.arrows")]) == 2  # in-process: handlers given back
    assert signal.getsignal(signal.SIGTERM) == saved[signal.SIGTERM]

"""``swarmfield agents`` stopped by a signal, killed outright, and given a scenario name no Zenoh key takes
(real processes over loopback Zenoh)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
LONG = ["--set", "swarm.formation.ring.count=2", "--set", "duration=60", "--set", "controller.sample_period=0.05"]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _start(tmp: Path, *extra: str):
    env = {**ENV, "TMPDIR": str(tmp)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmfield", "agents", "case1", *LONG, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    kids: list[int] = []
    for _ in range(600):  # up to 120 s on a busy machine: the kernels compile first
        kids = _children(proc.pid)
        if len(kids) >= 2:
            break
        time.sleep(0.2)
    assert len(kids) >= 2, "the agent processes never started"
    time.sleep(3.0)  # the swarm meets and flies
    return proc, kids


def _gone(pids: list[int], within: float = 10.0) -> bool:
    end = time.monotonic() + within
    while time.monotonic() < end:
        if not any(Path(f"/proc/{p}").exists() and "zombie" not in _state(p) for p in pids):
            return True
        time.sleep(0.2)
    return False


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split("\n")[0].lower()
    except (OSError, IndexError):
        return "zombie"


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_a_signal_to_the_command_alone_stops_the_agents_and_exits_128_plus_it(tmp_path, sig, code):
    proc, kids = _start(tmp_path)
    proc.send_signal(sig)  # the command only, as a service manager or kill does: not the process group
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("one signal did not stop `swarmfield agents` within 30 s")
    assert proc.returncode == code, err
    assert len(err.strip().splitlines()) == 1 and "stopped" in err, err
    assert _gone(kids), "agent processes outlived the command"
    assert list(tmp_path.glob("swarmfield-agents-*")) == []


def test_agents_killed_outright_die_with_it_and_the_next_run_removes_its_folder(tmp_path):
    from swarmfield.fleet.orchestrate import clean_stale_folders

    proc, kids = _start(tmp_path)
    proc.kill()  # SIGKILL: nothing runs in the command
    proc.communicate()
    assert _gone(kids, within=15.0), "agent processes flew on as orphans"
    left = list(tmp_path.glob("swarmfield-agents-*"))
    assert len(left) == 1  # the credentials' folder: left by the kill ...
    old = tempfile.tempdir
    tempfile.tempdir = str(tmp_path)
    try:
        assert clean_stale_folders() == left  # ... and removed by the next run
    finally:
        tempfile.tempdir = old
    assert list(tmp_path.glob("swarmfield-agents-*")) == []


@pytest.mark.parametrize("name", ["a#b", "what?", "star*", "dollar$x", "a/b"])
def test_a_scenario_name_no_zenoh_key_takes_flies_under_a_sanitized_key(tmp_path, capsys, name):
    from swarmfield.cli import main
    from swarmfield.fleet.wire import swarm_chunk

    chunk = swarm_chunk(name)
    assert all(c not in chunk for c in "#?*$/") and chunk
    scn = tmp_path / "scn.yaml"
    scn.write_text(
        f"name: '{name}'\nduration: 0.3\ndt: 0.01\n"
        "swarm: {positions: [[0,0,0],[3,0,0]], velocities: [[0,0,0],[0,0,0]]}\n"
        "controller: {law: thesis, k: 1.0, repulsive: {type: sinusoidal, gain: 1.0, p: 1}, sample_period: 0.05}\n"
        "targets: [{velocity: [0.5,0,0]}]\n"
    )
    assert main(["validate", str(scn)]) == 0
    code = main(["agents", str(scn), "--lockstep", "--json"])
    err = capsys.readouterr().err
    assert code == 0 and "Traceback" not in err and "key" not in err.lower(), err


def test_connect_to_nothing_and_an_all_interfaces_host_are_said(tmp_path, capsys):
    from swarmfield.cli.agents import _agents_warnings
    from swarmfield.ports import free_ports

    port = free_ports(1)
    _agents_warnings("0.0.0.0", (f"tcp/127.0.0.1:{port}",))
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "every network interface" in err[0], err
    assert "credentials and access control are off" in err[1] and "nothing answers" in err[2], err
    _agents_warnings("127.0.0.1", ("tls/127.0.0.1:1", "quic/127.0.0.1:1"))  # once said nothing at all
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "access control are off" in err[0], err
    assert all("is not checked before the run" in line for line in err[1:]), err
    _agents_warnings("127.0.0.1", ())
    assert capsys.readouterr().err == ""

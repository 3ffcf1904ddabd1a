"""One process per agent over Zenoh: lockstep equals the simulator, a killed agent is lost, free running measures."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("zenoh")

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.fleet.orchestrate import run_agents  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.scenario.load import load_scenario  # noqa: E402


def _listening(port: int) -> socket.socket:
    sock = socket.socket()
    sock.bind(("127.0.0.1", port))
    sock.listen()
    return sock


@pytest.mark.heavy
def test_lockstep_case1_with_five_processes_is_swarmfield_run(monkeypatch):
    """Also: the first draw of ports has one taken (as an outgoing connection can take it between
    the draw and the bind); the agents start again on a second draw."""
    import swarmfield.fleet.orchestrate as orchestrate

    draws, held = [], []

    def draw(count, host):
        base = free_ports(count, host)
        if not draws:
            held.append(_listening(base + count - 1))  # the observer's
        draws.append(base)
        return base

    monkeypatch.setattr(orchestrate, "free_ports", draw)
    sets = ["controller.sample_period=0.01"]
    try:
        fleet = run_agents(load_scenario("case1", sets), lockstep=True)
    finally:
        for sock in held:
            sock.close()
    assert len(draws) == 2
    ref = simulate(load_scenario("case1", sets))
    np.testing.assert_allclose(fleet.result.positions, ref.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fleet.result.velocities, ref.velocities, rtol=0, atol=1e-9)
    assert len(fleet.agents) == 5 and not fleet.killed and all(not a["events"] for a in fleet.agents)


@pytest.mark.heavy
def test_agents_lockstep_json_prints_the_scalar_keys_of_run(tmp_path):
    sets = ["--set", "controller.sample_period=0.01", "--set", "duration=2"]
    got = subprocess.run(
        [sys.executable, "-m", "swarmfield", "agents", "case1", "--transport", "zenoh", "--lockstep", "--json", *sets],
        capture_output=True, text=True, timeout=300, check=True, cwd=tmp_path,
    )  # fmt: skip
    ref = subprocess.run(
        [sys.executable, "-m", "swarmfield", "run", "case1", "--json", *sets],
        capture_output=True, text=True, timeout=300, check=True, cwd=tmp_path,
    )  # fmt: skip
    mine, theirs = json.loads(got.stdout), json.loads(ref.stdout)
    assert mine.keys() == theirs.keys()
    for key, value in theirs.items():
        if isinstance(value, float):
            assert mine[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
        else:
            assert mine[key] == value, key


@pytest.mark.heavy
def test_a_killed_agent_is_lost_to_its_neighbours_and_the_others_go_on():
    scn = load_scenario("case1", ["controller.sample_period=0.01", "duration=2"])
    # 5 s of silence is a lost link: the killed agent's is, and a live agent stalled for a second or
    # two on a loaded machine is not (CI once saw agent 0 lose a live neighbour at 2 s)
    fleet = run_agents(scn, lockstep=True, kill={3: 0.5}, timeout=5.0)
    assert set(fleet.killed) == {3} and fleet.killed[3] >= 0.5
    assert sorted(a["agent"] for a in fleet.agents) == [0, 1, 2, 4]
    for a in fleet.agents:
        lost = [e for e in a["events"] if e["event"] == "neighbour lost"]
        assert [e["neighbour"] for e in lost] == [3] and 0.5 <= lost[0]["t"] <= fleet.killed[3] + 0.1
    end = fleet.result.positions[-1]
    assert np.isfinite(end).all() and np.linalg.norm(fleet.result.velocities[-1, [0, 1, 2, 4]], axis=1).min() > 1.0


@pytest.mark.heavy
def test_free_running_twenty_agents_record_their_information_age():
    scn = load_scenario(
        "case1",
        ["controller.sample_period=0.05", "duration=1", "swarm.formation.ring.count=20",
         "swarm.formation.ring.radius=20"],
    )  # fmt: skip
    fleet = run_agents(scn, lockstep=False)
    m = fleet.measured
    assert len(fleet.agents) == 20 and m["states_used"] > 0
    assert 0 < m["info_age_p50"] <= m["info_age_p95"] <= m["info_age_max"]
    assert 0.0 <= m["loss"] < 1.0
    assert m["sensing"]["latency"] == round(m["info_age_p50"] / 0.05) and m["sensing"]["loss"] == round(m["loss"], 6)


@pytest.mark.parametrize(
    "args, field",
    [
        (["--transport", "dds"], "--transport"),
        (["--connect", "tcp/127.0.0.1"], "--connect"),
        (["--connect", "carrier-pigeon"], "--connect"),
        (["--host", "not a host"], "--host"),
        (["--kill", "3"], "--kill"),
        (["--kill", "9@1"], "--kill"),
        (["--set", "swarm.vehicle=multirotor"], "swarm.vehicle"),
        (["--timeout", "0"], "--timeout"),
    ],
)
def test_bad_agents_input_is_one_line_and_starts_nothing(tmp_path, capsys, monkeypatch, args, field):
    from swarmfield.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["agents", "case1", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.heavy
def test_a_port_in_use_given_with_port_is_one_line(tmp_path, capsys, monkeypatch):
    from swarmfield.cli import main

    monkeypatch.chdir(tmp_path)
    base = free_ports(6)
    sock = _listening(base + 2)  # agent 2's: its process starts, finds it taken and exits
    try:
        assert main(["agents", "case1", "--port", str(base)]) == 2
    finally:
        sock.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--port" in err[0] and f"agent 2's tcp/127.0.0.1:{base + 2} is in use" in err[0], err
    assert list(tmp_path.iterdir()) == []

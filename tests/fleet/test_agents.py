"""One process per agent over Zenoh: lockstep equals the simulator, a killed agent is lost, free running measures."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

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


def _ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as sock:
            sock.bind(("::1", 0))
    except OSError:
        return False
    return True


@pytest.mark.heavy
@pytest.mark.skipif(not _ipv6_loopback(), reason="this machine has no IPv6 loopback (::1)")
@pytest.mark.parametrize("host", ["::1", "[::1]"])
def test_agents_over_ipv6_loopback_are_swarmfield_run(tmp_path, host):
    """--host ::1: every agent listens on tcp/[::1]:PORT (Zenoh's form of an IPv6 endpoint) over the
    real loopback, and the lockstep trajectory is the simulator's, as over IPv4."""
    sets = ["--set", "controller.sample_period=0.01", "--set", "duration=1"]
    got = subprocess.run(
        [sys.executable, "-m", "swarmfield", "agents", "case1", "--lockstep", "--host", host, "--json", *sets],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert got.returncode == 0, got.stderr
    ref = subprocess.run(
        [sys.executable, "-m", "swarmfield", "run", "case1", "--json", *sets],
        capture_output=True, text=True, timeout=300, check=True, cwd=tmp_path,
    )  # fmt: skip
    mine, theirs = json.loads(got.stdout), json.loads(ref.stdout)
    assert mine["min_distance"] == pytest.approx(theirs["min_distance"], rel=1e-9, abs=1e-9)
    assert mine["convergence_time"] == theirs["convergence_time"]


def test_an_ipv6_endpoint_is_bracketed_as_zenoh_takes_it():
    from swarmfield.fleet.wire import check_endpoint, endpoint

    assert endpoint("::1", 7447) == "tcp/[::1]:7447" == check_endpoint("tcp/[::1]:7447")
    assert endpoint("127.0.0.1", 7447) == "tcp/127.0.0.1:7447"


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
def test_a_killed_agent_is_lost_to_its_neighbours_and_the_others_go_on(capsys, monkeypatch, tmp_path):
    """Also: --json carries the drill and every lost neighbour (events, killed), and a drill is
    not a failure (exit 0, nothing on stderr, no lockstep_lost: the neighbour lost was killed)."""
    import swarmfield.fleet.orchestrate as orchestrate
    from swarmfield.cli import main

    flown = []
    real = orchestrate.run_agents

    def run(*args, **kwargs):
        flown.append(real(*args, **kwargs))
        return flown[-1]

    monkeypatch.setattr(orchestrate, "run_agents", run)
    monkeypatch.chdir(tmp_path)
    # 5 s of silence is a lost link: the killed agent's is, and a live agent stalled for a second or
    # two on a loaded machine is not (CI once saw agent 0 lose a live neighbour at 2 s)
    # the drill kills agent 3 when this observer has seen its record reach 0.5 s: on a loaded machine
    # that is late, so the flight is long enough for the kill to fall inside it, neighbours still flying
    code = main(["agents", "case1", "--lockstep", "--json", "--kill", "3@0.5", "--timeout", "5",
                 "--set", "controller.sample_period=0.01", "--set", "duration=5"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0 and err == "", err
    (fleet,) = flown
    got = json.loads(out)
    assert got["killed"] == {"3": fleet.killed[3]} and "lockstep_lost" not in got and "died" not in got
    assert {"t": fleet.killed[3], "agent": 3, "event": "killed"} in got["events"]
    lost = [e for e in got["events"] if e["event"] == "neighbour lost"]
    assert sorted((e["agent"], e["neighbour"]) for e in lost) == [(0, 3), (1, 3), (2, 3), (4, 3)]
    assert [e["t"] for e in got["events"]] == sorted(e["t"] for e in got["events"])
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
        (["--host", ""], "--host: is empty"),  # once listened on every interface, named tcp/:7447
        (["--host", "8.8.8.8"], "--host: '8.8.8.8' is not an address of this machine"),  # once a traceback
        (["--host", "fe80::1%lo"], "--host: 'fe80::1%lo' has a zone"),
        (["--host", "2001:db8::1"], "--host: '2001:db8::1' is not an address of this machine"),  # IPv6, not ours
        (["--kill", "3"], "--kill"),
        (["--kill", "9@1"], "--kill"),
        (["--set", "swarm.vehicle=multirotor"], "swarm.vehicle"),
        (["--timeout", "0"], "--timeout"),
        (["--timeout", "inf"], "--timeout"),  # a lost agent would then be waited for until the wall limit
        (["--timeout", "nan"], "--timeout"),
        (["--timeout", "61"], "--timeout"),
        (["--kill", "2@nan"], "--kill"),  # once accepted, and nothing was killed
        (["--kill", "2@1e400"], "--kill"),  # infinite
        (["--kill", "2@-1"], "--kill"),  # once killed at the first record
        (["--kill", "2@20.5"], "--kill"),  # after the flight's 20 s
        (["--kill", "1@0.1", "--kill", "1@0.15"], "--kill: agent 1 is given twice"),  # the first was dropped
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


HOSTILE = Path(__file__).with_name("hostile_peer.py")


@contextmanager
def _hostile_peer(swarm: str, seconds: float = 300.0, connect: tuple[str, ...] = ()):
    """A hostile Zenoh peer on loopback (hostile_peer.py) publishing bad messages; its endpoint."""
    port = free_ports(1)
    proc = subprocess.Popen(
        [sys.executable, str(HOSTILE), swarm, str(port), str(seconds), *connect], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        yield f"tcp/127.0.0.1:{port}"
    finally:
        proc.kill()
        proc.wait(timeout=10)


#: What the hostile peer sends, by the reason each is dropped.
HOSTILE_REASONS = {
    "wrong shape",
    "not JSON",
    "unknown key",
    "not the schema",
    "spoofed id",
    "not finite",
    "out of range",
    "duplicate key",
    "other run",  # the spoofed ready beacons and go, well formed but without the run's token
    "too large",
}


@pytest.mark.heavy
def test_a_hostile_peer_in_a_lockstep_run_changes_nothing_and_is_counted(tmp_path, capsys, monkeypatch):
    """Bad messages on every agent's key (a 2-component position once killed four of five agents,
    non-JSON and unknown ids printed thousands of traceback lines; a duplicated id, spoofed ready
    beacons and oversized payloads once had agents lose live neighbours at t = 0): each is dropped
    and counted, the five processes fly the simulator's trajectory with no event (the keys of run
    --json and dropped, nothing else), and the JSON says what was dropped, once."""
    from swarmfield.cli import main
    from swarmfield.metrics.summary import split_per_agent, summary

    monkeypatch.chdir(tmp_path)
    sets = ["controller.sample_period=0.01", "duration=1"]
    with _hostile_peer("case1") as endpoint:
        code = main(["agents", "case1", "--lockstep", "--json", "--connect", endpoint,
                     *(a for s in sets for a in ("--set", s))])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0 and "Traceback" not in err and "callback error" not in err, err
    got = json.loads(out)
    dropped = got.pop("dropped")
    assert set(dropped["by_reason"]) == HOSTILE_REASONS, dropped
    assert set(dropped["by_receiver"]) == {f"agent {i}" for i in range(5)} | {"observer"}
    assert dropped["total"] == sum(dropped["by_reason"].values()) == sum(dropped["by_receiver"].values())
    ref = split_per_agent(summary(simulate(load_scenario("case1", sets))))[0]
    assert got.keys() == ref.keys()
    for key, value in ref.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
        else:
            assert got[key] == value, key


@pytest.mark.heavy
def test_an_agent_that_dies_free_running_is_lost_to_its_neighbours_and_fails_the_command(tmp_path, capsys, monkeypatch):
    """Agent 2's process is killed from outside (not a --kill drill) 0.2 s into a free-running flight
    with a hostile peer on the network: the four others report it lost, the dropped messages are one
    line of the output, and the command exits 1 with one line naming agent 2."""
    import swarmfield.fleet.orchestrate as orchestrate
    from swarmfield.cli import main
    from swarmfield.fleet import wire

    procs: list[subprocess.Popen] = []
    real_popen, real_decode = subprocess.Popen, wire.decode_record

    def popen(*args, **kwargs):
        procs.append(real_popen(*args, **kwargs))
        return procs[-1]

    def decode(*args, **kwargs):
        got = real_decode(*args, **kwargs)
        if got.problem is None and got.agent == 2 and got.msg["k"] >= 10 and procs[2].poll() is None:
            procs[2].kill()  # as the system's OOM killer or a crash would
        return got

    monkeypatch.chdir(tmp_path)
    with _hostile_peer("case1") as endpoint:
        monkeypatch.setattr(orchestrate.subprocess, "Popen", popen)
        monkeypatch.setattr(wire, "decode_record", decode)
        # 2 s of silence is lost: well before the end of the 4 s flight (a live agent stalled that long
        # on a loaded machine is lost too, and this test does not mind)
        code = main(["agents", "case1", "--timeout", "2", "--connect", endpoint,
                     "--set", "controller.sample_period=0.02", "--set", "duration=4"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 1
    lines = [line for line in err.strip().splitlines() if not line.startswith("swarmfield: warning: --connect")]
    assert len(lines) == 1 and lines[0].startswith("swarmfield: error:") and "agent 2 (exit code -9" in lines[0], err
    for i in (0, 1, 3, 4):
        assert re.search(rf"agent {i}: neighbour lost 2 at t = ", out), out
    print(out)
    assert len([ln for ln in out.splitlines() if ln.startswith("dropped ")]) == 1, out


def test_the_run_credentials_keep_out_strangers_and_bind_each_key_to_its_agent(tmp_path):
    """The sessions' guard (wire.session_config with wire.guard_config): a peer without the run's
    credentials cannot join; agent 1, with its own, is heard on its keys and not on agent 0's or the go key."""
    import time

    import zenoh

    from swarmfield.fleet import wire

    users = [wire.user_of(j) for j in range(3)] + [wire.user_of(None)]
    passwords = {user: f"pw-{user}" for user in users}
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    port = free_ports(1)
    listen = [f"tcp/127.0.0.1:{port}"]
    got: list[str] = []
    agent0 = zenoh.open(wire.session_config(listen, [], wire.guard_config("s", 3, str(dictionary), passwords, 0)))
    sessions = [agent0]
    try:
        agent0.declare_subscriber("swarmfield/s/**", lambda sample: got.append(str(sample.key_expr)))
        agent1 = zenoh.open(wire.session_config([], listen, wire.guard_config("s", 3, str(dictionary), passwords, 1)))
        stranger = zenoh.open(wire.session_config([], listen))
        wrong = dict(wire.guard_config("s", 3, str(dictionary), passwords, 2), password="guessed")
        guesser = zenoh.open(wire.session_config([], listen, wrong))
        sessions += [agent1, stranger, guesser]
        deadline = time.monotonic() + 20
        while "swarmfield/s/agent/1/state" not in got and time.monotonic() < deadline:
            agent1.put(wire.state_key("s", 1), b"own")
            time.sleep(0.1)
        for _ in range(10):
            agent1.put(wire.state_key("s", 0), b"as agent 0")
            agent1.put(wire.go_key("s"), b"go")
            stranger.put(wire.state_key("s", 2), b"stranger")
            guesser.put(wire.state_key("s", 2), b"guesser")
            time.sleep(0.05)
        time.sleep(0.5)
    finally:
        for session in sessions:
            session.close()
    assert set(got) == {"swarmfield/s/agent/1/state"}, got


@pytest.mark.heavy
def test_a_hostile_peer_that_connects_to_the_agents_is_kept_out():
    """Without --connect the sessions hold the run's credentials: a hostile peer dialling every
    agent's and the observer's endpoint gets nothing in (nothing is dropped, for nothing arrives)."""
    sets = ["controller.sample_period=0.01", "duration=1"]
    base = free_ports(6)
    ends = tuple(f"tcp/127.0.0.1:{base + i}" for i in range(6))
    with _hostile_peer("case1", connect=ends):
        fleet = run_agents(load_scenario("case1", sets), lockstep=True, base_port=base)
    assert fleet.dropped == {} and not fleet.died and len(fleet.agents) == 5
    assert all(a["dropped"] == {} for a in fleet.agents)
    ref = simulate(load_scenario("case1", sets))
    np.testing.assert_allclose(fleet.result.positions, ref.positions, rtol=0, atol=1e-9)


def _fleet_that_lost(lockstep: bool, lost: int, killed: dict | None = None):
    """A FleetRun as a lockstep run whose barrier timed out on agent ``lost`` (alive) would give."""
    from swarmfield.engine.run import simulate
    from swarmfield.fleet.orchestrate import FleetRun

    result = simulate(load_scenario("case1", ["duration=0.1"]))
    events = [{"t": 0.0, "agent": 0, "event": "neighbour lost", "neighbour": lost}]
    agents = [{"agent": i, "events": events if i == 0 else [], "dropped": {}} for i in range(5)]
    return FleetRun(result, agents, killed or {}, None, lockstep=lockstep)


@pytest.mark.parametrize("as_json", [True, False])
def test_a_lockstep_run_that_lost_a_live_neighbour_says_so_and_fails(capsys, monkeypatch, tmp_path, as_json):
    """Its trajectory is not the simulator's: the output says so (lockstep_lost in --json, a line in
    the summary) and the command exits 1, with one line on stderr. Free running, a lost neighbour is
    what it measures (exit 0); in lockstep a --kill drill's is expected (exit 0)."""
    import swarmfield.fleet.orchestrate as orchestrate
    from swarmfield.cli import main

    monkeypatch.chdir(tmp_path)
    runs = {"now": _fleet_that_lost(True, 2)}
    monkeypatch.setattr(orchestrate, "run_agents", lambda *a, **k: runs["now"])
    args = ["agents", "case1", "--lockstep", *(["--json"] if as_json else [])]
    assert main(args) == 1
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "lockstep lost live neighbours (agent 0 lost 2 at t = 0.000 s)" in lines[0], err
    if as_json:
        got = json.loads(out)
        assert (
            got["lockstep_lost"] == got["events"] == [{"t": 0.0, "agent": 0, "event": "neighbour lost", "neighbour": 2}]
        )
    else:
        assert "agent 0: neighbour lost 2 at t = 0.000 s" in out and "not the simulator's" in out, out
    runs["now"] = _fleet_that_lost(True, 2, killed={2: 0.0})
    assert main(args) == 0 and capsys.readouterr().err == ""
    runs["now"] = _fleet_that_lost(False, 2)
    assert main(["agents", "case1", *(["--json"] if as_json else [])]) == 0 and capsys.readouterr().err == ""


@pytest.mark.heavy
def test_an_agent_killed_before_the_swarm_met_fails_the_run_not_the_input(tmp_path, capsys, monkeypatch):
    """Exit 1 (a failed run), not 2 (bad input), with one line naming the agent."""
    import swarmfield.fleet.orchestrate as orchestrate
    from swarmfield.cli import main

    real_popen = subprocess.Popen

    def popen(*args, **kwargs):
        proc = real_popen(*args, **kwargs)
        if len(popens) == 1:  # agent 1: killed from outside as it starts
            proc.kill()
        popens.append(proc)
        return proc

    popens: list[subprocess.Popen] = []
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(orchestrate.subprocess, "Popen", popen)
    code = main(["agents", "case1", "--lockstep", "--set", "duration=0.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1, err
    assert len(err) == 1 and "agent 1 exited with code -9 before the swarm met" in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_an_agent_drops_what_is_not_of_its_run_and_never_reports_a_negative_age():
    """Free running, the age of a state is now less its sent time: a sent of 0 once gave an age of
    1.8e9 s, a future one a negative age. The agent's decoder holds sent to the run's start and its
    now (within wire.CLOCK_SKEW), the run's token and the tick's time; an age is never below 0."""
    import time
    from types import SimpleNamespace

    from swarmfield.fleet import wire
    from swarmfield.fleet.agent import Agent

    now = time.time()
    agent = Agent({"index": 0, "swarm": "case1", "lockstep": False, "timeout": 2.0, "scenario": "case1",
                   "run": "tok", "started": now})  # fmt: skip
    t1 = (1 * agent.hold) * agent.scn.dt

    def hear(j, **change):
        msg = {"id": j, "k": 1, "t": t1, "x": [1.0, 2.0, 0.0], "v": [0.0, 0.0, 0.0], "sent": now, "run": "tok"}
        msg.update(change)
        agent._on_state(SimpleNamespace(key_expr=wire.state_key("case1", j), payload=wire.dumps(msg)))

    hear(1, sent=0.0)
    hear(2, sent=time.time() + 60.0)
    hear(3, run="other")
    hear(4, t=t1 + agent.scn.dt)
    hear(4, sent=now - 2 * wire.CLOCK_SKEW)
    assert agent.dropped == {"implausible time": 3, "other run": 1, "out of range": 1} and agent.latest == {}
    hear(1, sent=time.time() + 0.9 * wire.CLOCK_SKEW)  # another machine's clock, a little ahead
    hear(2)
    assert set(agent.latest) == {1, 2}
    agent._view(1, t1)
    assert len(agent.ages) == 2 and min(agent.ages) == 0.0 and max(agent.ages) < 60.0


def test_a_lockstep_barrier_waits_for_a_neighbour_it_hears_and_repeats_its_own_states():
    """A drill once cascaded: the killed agent's last state reached some agents and not others;
    those that missed it waited out the timeout a tick behind, and the ones ahead lost them, live.
    Now a barrier loses only a neighbour silent for the timeout, and a waiting agent repeats its
    states so that it is heard (and a state of its lost in the network comes again)."""
    import threading
    import time
    from types import SimpleNamespace

    from swarmfield.fleet import wire
    from swarmfield.fleet.agent import Agent

    timeout = 0.4
    agent = Agent({"index": 0, "swarm": "case1", "lockstep": True, "timeout": timeout, "scenario": "case1",
                   "run": "tok", "started": time.time()})  # fmt: skip
    sent: list[bytes] = []
    agent.pub_state = SimpleNamespace(put=sent.append)
    agent.heard[:] = time.time()
    dt, hold = agent.scn.dt, agent.hold

    def hear(j, k):
        msg = {"id": j, "k": k, "t": (k * hold) * dt, "x": [float(j), 0.0, 0.0], "v": [0.0, 0.0, 0.0],
               "sent": time.time(), "run": "tok"}  # fmt: skip
        agent._on_state(SimpleNamespace(key_expr=wire.state_key("case1", j), payload=wire.dumps(msg)))

    def neighbours():
        # agents 1..3 are at tick 5; agent 4 waits a tick behind for 2.5 timeouts, saying its tick 4
        for j in (1, 2, 3):
            hear(j, 5)
        end = time.monotonic() + 2.5 * timeout
        while time.monotonic() < end:
            hear(4, 4)
            time.sleep(0.05)
        hear(4, 5)

    agent._publish_state(4, (4 * hold) * dt)
    agent._publish_state(5, (5 * hold) * dt)
    thread = threading.Thread(target=neighbours)
    start = time.monotonic()
    thread.start()
    agent._barrier(5)
    waited = time.monotonic() - start
    x, _ = agent._view(5, (5 * hold) * dt)  # what the agent flies on, as soon as the barrier opens
    thread.join()
    assert agent.lost == {} and agent.events == [] and x[4, 0] == 4.0, agent.events
    assert waited > 2 * timeout  # it waited for agent 4, heard all along
    assert len(sent) > 2 and set(sent[2:]) == set(sent[:2])  # its states of ticks 4 and 5, again
    # a neighbour silent for the timeout is lost: agent 4 says nothing of tick 6
    for j in (1, 2, 3):
        hear(j, 6)
    start = time.monotonic()
    agent._barrier(6)
    assert timeout <= time.monotonic() - start < 10 * timeout
    agent._view(6, (6 * hold) * dt)
    assert list(agent.lost) == [4] and agent.events[0]["neighbour"] == 4


RING3 = """\
name: ring3
duration: 0.3
dt: 0.01
swarm:
  formation:
    ring: {count: 3, radius: 8.0, speed: 10.0}
  security_distance: 1.0
  max_acceleration: 10.0
controller: {law: thesis, k: 5.0, sample_period: 0.01}
targets:
  - velocity: [-5, -1, 0]
"""


def test_a_record_from_the_network_after_the_agents_own_file_is_dropped(tmp_path, monkeypatch):
    """Agent 0's own summary file is what it flew: a well-formed record of agent 0 with the run's token
    (a --connect peer that read the token off the wire, or a late message) delivered after the file was
    read once replaced the file's record and set the metrics (agent 0 on top of agent 1, min_distance 0).
    It is dropped and counted (``after its file``; the agent's own late copy of a record is dropped
    uncounted), and the run is the simulator's."""
    import zenoh

    import swarmfield.fleet.orchestrate as orchestrate
    from swarmfield.fleet import wire

    callbacks: dict[str, object] = {}
    real_open, real_read = zenoh.open, orchestrate._read_summary

    class Session:  # the observer's session, whose record subscriber the test can call
        def __init__(self, inner):
            self._inner = inner

        def declare_subscriber(self, key, handler):
            callbacks[str(key)] = handler
            return self._inner.declare_subscriber(key, handler)

        def __getattr__(self, name):
            return getattr(self._inner, name)

    class Sample:
        def __init__(self, key, payload):
            self.key_expr, self.payload = key, payload

    forged = []

    def read_summary(path, j, records, done):
        real_read(path, j, records, done)
        if j == 0:
            token = json.loads((path.parent / "agent-0.spec.json").read_text())["run"]
            last = max(records[0])
            other = records[1][max(records[1])] if records[1] else records[0][last]
            rec = {**records[0][last], "x": other["x"][-1:] * len(records[0][last]["x"]), "run": token}
            forged.append(rec)
            key = next(k for k in callbacks if k.endswith("record"))
            own = {**records[0][last], "run": token}  # the agent's own late copy: not a bad message
            for msg in (own, rec):
                callbacks[key](Sample(f"swarmfield/{scn.name}/agent/0/record", wire.dumps(msg)))

    monkeypatch.setattr(zenoh, "open", lambda *a, **k: Session(real_open(*a, **k)))
    monkeypatch.setattr(orchestrate, "_read_summary", read_summary)
    (tmp_path / "ring3.yaml").write_text(RING3)
    scn = load_scenario(str(tmp_path / "ring3.yaml"))
    fleet = run_agents(scn, lockstep=True)
    assert forged, "agent 0's file was never read"
    ref = simulate(scn)
    np.testing.assert_allclose(fleet.result.positions, ref.positions, rtol=1e-9, atol=1e-9)
    assert fleet.dropped["by_reason"].get("after its file") == 1, fleet.dropped


@pytest.mark.parametrize(
    ("count", "words"),
    [(1001, "more than the 1,000 it starts"), (400, "agents need about")],
)
def test_a_swarm_agents_cannot_start_is_one_line_before_anything_starts(tmp_path, capsys, monkeypatch, count, words):
    from swarmfield.cli import main
    from swarmfield.fleet import orchestrate

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(orchestrate, "machine_memory", lambda: 24 * 10**9)  # 400 processes do not fit in 24 GB
    assert main(["agents", "case1", "--set", f"swarm.formation.ring.count={count}", "--set", "duration=0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "swarm: agents starts one process" in err[0] and words in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_a_replayed_state_keeps_no_silent_neighbour_alive_and_a_stall_judges_nobody():
    """A peer that republishes a dead agent's old states (its ``sent`` older than the timeout) does
    not reset its silence: it is lost on time. A neighbour heard again with a newer state is back."""
    import time
    from types import SimpleNamespace

    from swarmfield.fleet import wire
    from swarmfield.fleet.agent import Agent

    start = time.time()
    agent = Agent({"index": 0, "swarm": "case1", "lockstep": False, "timeout": 0.5, "scenario": "case1",
                   "run": "tok", "started": start - 10.0})  # fmt: skip
    dt, hold = agent.scn.dt, agent.hold

    def hear(j, k, sent):
        msg = {"id": j, "k": k, "t": k * hold * dt, "x": [1.0, 2.0, 0.0], "v": [0.0, 0.0, 0.0], "sent": sent,
               "run": "tok"}  # fmt: skip
        agent._on_state(SimpleNamespace(key_expr=wire.state_key("case1", j), payload=wire.dumps(msg)))

    agent.heard[:] = start - 5.0  # everyone last heard 5 s ago
    for j in range(1, agent.n):
        hear(j, 3, time.time())  # fresh states of all four
    hear(2, 1, start - 4.0)  # a replay of agent 2's state sent 4 s ago
    assert agent.heard[2] >= start  # the fresh one counts, the replay does not move it back
    agent.heard[2] = start - 3.0
    hear(2, 1, start - 4.0)  # only replays since: still silent
    agent._viewed = time.time()
    agent._view(4, 4 * hold * dt)
    assert [e["neighbour"] for e in agent.events if e["event"] == "neighbour lost"] == [2]
    hear(2, 5, time.time())  # heard again with a newer tick: sensed again
    agent._viewed = time.time()
    agent._view(5, 5 * hold * dt)
    assert agent.events[-1]["event"] == "neighbour back" and 2 not in agent.lost
    # a view long after the last one (this process was stopped) judges nobody
    agent.heard[:] = time.time() - 5.0
    agent._viewed = time.time() - 5.0
    agent._view(6, 6 * hold * dt)
    assert agent.events[-1]["event"] == "neighbour back"

"""An agent process stopped by a signal (SIGSTOP) mid-flight: its neighbours lose it, sense it again
once it is heard again, and one that never wakes is stopped and named once the others are done,
not waited for until the wall limit (real processes over loopback Zenoh)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

import pytest

from swarmfield.fleet import orchestrate, wire
from swarmfield.scenario.load import load_scenario

pytest.importorskip("zenoh")


def _stop_in_flight(monkeypatch, victim: int, resume_after: float | None):
    """SIGSTOP agent ``victim``'s process once the observer has a record of tick 5 (the swarm is
    flying), and SIGCONT it ``resume_after`` s later (never: None)."""
    flying = threading.Event()
    decode = wire.decode_record

    def spy(*args, **kwargs):
        got = decode(*args, **kwargs)
        if got.msg and got.msg["k"] >= 5:
            flying.set()
        return got

    monkeypatch.setattr(wire, "decode_record", spy)

    def stop():
        flying.wait()
        out = subprocess.run(
            ["pgrep", "-P", str(os.getpid()), "-f", f"agent-{victim}.spec.json"], capture_output=True, text=True
        ).stdout.split()
        pid = int(out[0])
        os.kill(pid, signal.SIGSTOP)
        if resume_after is not None:
            time.sleep(resume_after)
            os.kill(pid, signal.SIGCONT)

    threading.Thread(target=stop, daemon=True).start()


def test_an_agent_that_never_wakes_is_stopped_and_named_once_the_others_are_done(monkeypatch, tmp_path):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    _stop_in_flight(monkeypatch, victim=2, resume_after=None)
    scn = load_scenario("case1", ["duration=1.5", "controller.sample_period=0.02"])
    fleet = orchestrate.run_agents(scn, lockstep=True, timeout=1.0, wall_limit=300)
    assert set(fleet.died) == {2}, fleet.died
    assert "silent for" in fleet.died[2]["said"] and fleet.died[2]["code"] == -signal.SIGKILL
    assert {a["agent"] for a in fleet.agents} == {0, 1, 3, 4}  # the four others flew the whole flight
    lost = [e for e in fleet.events if e["event"] == "neighbour lost"]
    assert {e["agent"] for e in lost} == {0, 1, 3, 4} and {e["neighbour"] for e in lost} == {2}
    assert "agent 2" in fleet.died_line() and fleet.lockstep_lost == []


def test_a_neighbour_heard_again_after_a_stall_is_sensed_again(monkeypatch, tmp_path):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    _stop_in_flight(monkeypatch, victim=2, resume_after=2.5)
    scn = load_scenario("case1", ["duration=6", "controller.sample_period=0.02"])
    fleet = orchestrate.run_agents(scn, lockstep=False, timeout=1.0, wall_limit=300)
    assert not fleet.died and not fleet.killed
    events = fleet.events
    for j in (0, 1, 3, 4):
        mine = [e for e in events if e["agent"] == j and e.get("neighbour") == 2]
        kinds = [e["event"] for e in mine]
        assert kinds[0] == "neighbour lost" and "neighbour back" in kinds, (j, mine)
    # the stalled agent flew its owed ticks on its last command and was back at the wall clock's tick
    # while the others still flew: it lost nobody (racing through those ticks on old states kept it
    # seconds behind, until the others had finished and fell silent, and it lost every one)
    assert not [e for e in events if e["agent"] == 2 and e["event"] == "neighbour lost"], events
    stalls = [e for e in events if e["agent"] == 2 and e["event"] == "stalled"]
    assert len(stalls) == 1 and "flown on the last command" in stalls[0]["why"], stalls
    held = {a["agent"]: a["held_ticks"] for a in fleet.agents}
    assert held[2] >= 2.0 / 0.02 and all(held[j] == 0 for j in (0, 1, 3, 4)), held
    assert {e["neighbour"] for e in fleet.live_lost} == {2}

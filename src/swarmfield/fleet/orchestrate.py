"""``swarmfield agents``: start one process per agent over Zenoh, watch them fly, and measure the flight.

The command writes the validated scenario to a temporary file, starts N agent processes
(:mod:`swarmfield.fleet.agent`) and opens its own Zenoh peer as an observer: it sees every agent's
per-period record (:mod:`swarmfield.fleet.wire`), not as a neighbour but as the flight's log. Once
every agent has said it is ready, it says go; at the end it rebuilds the run's record from the
agents' records and computes the metrics as ``swarmfield run`` does
(:class:`~swarmfield.engine.stepper.Replay`), so ``--lockstep --json`` prints the same scalar keys.

Free-running, it also gathers what the agents measured: the age of every neighbour state they
used and the states that never came, as the ``sensing`` section would model them
(``latency`` in control periods, ``loss`` a probability).

A killed agent (``kill``: {agent: t}, or a process that dies) stops where it was: the record
keeps its last state, at rest, from then on, which is also how its neighbours sense it. A process
that dies of itself (not a drill) is named in :attr:`FleetRun.died`, with its exit code and the last
line it wrote on stderr, and the command exits non-zero for it.

Every message the observer and the agents receive is decoded by :mod:`swarmfield.fleet.wire`,
which drops what is not the schema or not of this run (its token); :attr:`FleetRun.dropped` counts
them by reason and by receiver. :attr:`FleetRun.events` is what happened, by time, and
:attr:`FleetRun.lockstep_lost` the live neighbours a lockstep run lost (its trajectory is then not
the simulator's: the command exits 1).
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.budget import machine_memory, step_count
from swarmfield.engine.stepper import Controller, Replay, sampled
from swarmfield.errors import ScenarioError, SwarmfieldError, one_line
from swarmfield.extras import require
from swarmfield.fleet import wire
from swarmfield.fleet.agent import PORT_TAKEN
from swarmfield.ports import free_ports
from swarmfield.record.result import SimulationResult
from swarmfield.runtime import pid_alive, stop_requested
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import scenario_to_yaml

__all__ = ["FleetRun", "FleetError", "run_agents", "TRANSPORTS", "LAUNCH_TRIES"]

#: The transports ``swarmfield agents`` knows.
TRANSPORTS = ("zenoh",)

#: How many times the agents are started on fresh ports when one of theirs was taken meanwhile.
LAUNCH_TRIES = 4


class FleetError(SwarmfieldError):
    """The agents could not fly: one failed to start, or not every one finished in time (one line).

    A failed run, not bad input: the command exits 1 (docs/agents.md, "Exit codes")."""

    exit_code = 1


class _PortTaken(Exception):
    """A listening port was taken between the draw and the bind."""


@dataclass
class FleetRun:
    """What the agents flew: the record (as a run's result), each agent's summary, and the measurements."""

    result: SimulationResult
    agents: list[dict]
    killed: dict[int, float]
    measured: dict | None
    #: the agents whose process died of itself: {agent: {"t": s, "code": exit code, "said": last stderr line}}
    died: dict[int, dict] = field(default_factory=dict)
    #: messages dropped as not the schema: {"total", "by_reason": {reason: count}, "by_receiver": {who: count}}
    dropped: dict = field(default_factory=dict)
    lockstep: bool = False

    @property
    def events(self) -> list[dict]:
        """Everything that happened to the swarm, by time: the agents' lost neighbours, the
        ``--kill`` drills (``killed``) and the processes that died of themselves (``died``)."""
        out = [dict(e) for ag in self.agents for e in ag["events"]]
        out += [{"t": t, "agent": j, "event": "killed"} for j, t in self.killed.items()]
        out += [{"t": d["t"], "agent": j, "event": "died", "code": d["code"], "said": d["said"]}
                for j, d in self.died.items()]  # fmt: skip
        return sorted(out, key=lambda e: (e["t"], e["agent"], e.get("neighbour", -1)))

    @property
    def live_lost(self) -> list[dict]:
        """The neighbours lost that were neither killed nor dead (silent for ``--timeout`` while alive:
        a stall, a partition); each is sensed at rest until heard again (``neighbour back``)."""
        gone = set(self.killed) | set(self.died)
        return [e for e in self.events if e["event"] == "neighbour lost" and e["neighbour"] not in gone]

    @property
    def lockstep_lost(self) -> list[dict]:
        """Lockstep: :attr:`live_lost` (a barrier that timed out on a live agent). Any one of them
        makes the trajectory other than the simulator's."""
        return self.live_lost if self.lockstep else []

    def lockstep_line(self) -> str | None:
        """One line saying a lockstep run lost live neighbours, or None."""
        lost = self.lockstep_lost
        if not lost:
            return None
        first = ", ".join(f"agent {e['agent']} lost {e['neighbour']} at t = {e['t']:.3f} s" for e in lost[:3])
        more = f" and {len(lost) - 3} more" if len(lost) > 3 else ""
        return (f"agents: lockstep lost live neighbours ({first}{more}): this trajectory is not the "
                "simulator's")  # fmt: skip

    def died_line(self) -> str | None:
        """One line naming every agent whose process died of itself, or None."""
        if not self.died:
            return None
        parts = []
        for j, d in sorted(self.died.items()):
            said = f": {d['said']}" if d.get("said") else ""
            parts.append(f"agent {j} (exit code {d['code']}, at t = {d['t']:.3f} s{said})")
        return "agents: the process of " + "; ".join(parts) + " died; its neighbours flew on without it"


def _check(scn: Scenario) -> None:
    if not scn.point_masses_in_still_air:
        raise ScenarioError("swarm.vehicle", "agents: each process integrates a point mass in still air")
    if scn.sensing is not None:
        raise ScenarioError("sensing", "agents: the processes' own links are the sensing (leave the section out)")
    if scn.n_agents < 2:
        raise ScenarioError("swarm", "agents: needs at least two agents")
    n = scn.n_agents
    if n > MAX_AGENTS:
        raise ScenarioError(
            "swarm",
            f"agents starts one process and one port per agent: {n:,} agents is more than the {MAX_AGENTS:,} it "
            "starts (swarmfield run simulates any size)",
        )
    memory = machine_memory()
    if memory is not None and n * AGENT_BYTES > memory:
        raise ScenarioError(
            "swarm",
            f"agents starts one process per agent, about {AGENT_BYTES / 1e6:.0f} MB each: {n:,} agents need about "
            f"{n * AGENT_BYTES / 1e9:.3g} GB, and this machine has {memory / 1e9:.3g} GB available; fly fewer agents "
            "(swarmfield run simulates any size)",
        )


#: The most agent processes a run starts: each also takes a port of a run of free ones.
MAX_AGENTS = 1000
#: What an agent process holds of its own (bytes): Python, numpy, numba, Zenoh and the scenario's
#: kernels, measured at about 100 MB unique per process, with room.
AGENT_BYTES = 128 * 10**6


def run_agents(
    scn: Scenario,
    lockstep: bool = True,
    host: str = "127.0.0.1",
    base_port: int | None = None,
    connect: tuple[str, ...] = (),
    timeout: float = 2.0,
    kill: dict[int, float] | None = None,
    swarm: str | None = None,
    wall_limit: float = 600.0,
) -> FleetRun:
    """Fly ``scn`` as one process per agent (module docstring). ``host``: IPv4, a name, or IPv6 (``::1``
    or ``[::1]``)."""
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]  # a socket binds ::1; the endpoints put the brackets back (wire.endpoint)
    require("zenoh", "agents")  # before the kernels compile: a missing extra is said at once
    scn = sampled(scn)
    _check(scn)
    connect = tuple(wire.check_endpoint(e) for e in connect)
    n = scn.n_agents
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and 0 < timeout <= MAX_TIMEOUT):
        raise ScenarioError("--timeout", f"must be a number of seconds in (0, {MAX_TIMEOUT:g}], got {timeout}")
    for j, t_kill in (kill or {}).items():
        if not 0 <= j < n:
            raise ScenarioError("--kill", f"agent {j} is not in 0..{n - 1}")
        if not (isinstance(t_kill, (int, float)) and math.isfinite(t_kill) and 0 <= t_kill <= scn.duration):
            raise ScenarioError(
                "--kill", f"agent {j}'s time must be within 0..{scn.duration:g} s (the flight), got {t_kill}"
            )
    swarm = wire.swarm_chunk(swarm or scn.name)
    arrays = build_swarm(scn)
    # the agents' kernels compiled once, here, into the cache they load (N compiling at once would
    # take the cores for minutes on a cold cache)
    Controller(scn, arrays.positions, arrays.velocities).command(arrays.positions, arrays.velocities, 0.0)
    clean_stale_folders()
    with tempfile.TemporaryDirectory(prefix=FOLDER_PREFIX) as folder:
        (Path(folder) / OWNER).write_text(str(os.getpid()))
        path = Path(folder) / "scenario.yaml"
        path.write_text(scenario_to_yaml(scn))
        for attempt in range(LAUNCH_TRIES):
            try:
                base = free_ports(n + 1, host) if base_port is None else base_port
            except OSError as exc:  # no run of n + 1 free ports on this host
                raise ScenarioError(
                    "--port", f"{one_line(str(exc), 200)}: give a --port with room for {n + 1}"
                ) from None
            try:
                records, done, killed, died, seen = _fly(
                    scn, path, swarm, lockstep, host, base, connect, timeout, kill, wall_limit
                )
                break
            except _PortTaken as exc:
                if base_port is not None:
                    raise ScenarioError(
                        "--port", f"{exc} (agent i listens on PORT+i, the observer on PORT+N)"
                    ) from None
                if attempt == LAUNCH_TRIES - 1:
                    raise FleetError(f"agents: {exc}, on {LAUNCH_TRIES} draws of free ports") from None
    steps = step_count(scn.duration, scn.dt)
    hold = int(round(scn.controller.sample_period / scn.dt))
    result = _replay(scn, arrays.positions, arrays.velocities, records, steps, hold)
    agents = [done[i] for i in sorted(done)]
    stopped = {**killed, **{j: d["t"] for j, d in died.items()}}
    measured = None if lockstep else _measured(agents, stopped, n, scn)
    return FleetRun(result, agents, killed, measured, died, _dropped(agents, seen), lockstep)


def _dropped(agents: list[dict], observer: dict[str, int]) -> dict:
    """The messages dropped, summed over the receivers: each agent that finished, and the observer."""
    by_receiver: dict[str, int] = {}
    by_reason: dict[str, int] = {}
    for who, counts in [*((f"agent {a['agent']}", a.get("dropped", {})) for a in agents), ("observer", observer)]:
        if sum(counts.values()):
            by_receiver[who] = sum(counts.values())
        for reason, count in counts.items():
            by_reason[reason] = by_reason.get(reason, 0) + count
    if not by_receiver:
        return {}
    return {"total": sum(by_receiver.values()), "by_reason": by_reason, "by_receiver": by_receiver}


def _last_line(path: Path) -> str:
    """The last non-empty line a process wrote on stderr (its exception, where it raised), as one line."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            lines = [ln.strip() for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return one_line(lines[-1], 200) if lines else ""


def _fly(scn, path: Path, swarm: str, lockstep: bool, host: str, base: int, connect, timeout: float, kill, wall_limit):
    """One launch of the agents on ports ``base ..``: their records, summaries, the killed, the
    died and the observer's dropped messages.

    Raises :class:`_PortTaken` when the observer's or an agent's port was in use, and
    :class:`FleetError` when an agent dies before the swarm has met (nothing flew: waiting on the
    others would only run out their meeting time).
    """
    import zenoh

    n = scn.n_agents
    endpoints = [wire.endpoint(host, base + i) for i in range(n)]
    observer_endpoint = wire.endpoint(host, base + n)
    hold = int(round(scn.controller.sample_period / scn.dt))
    ticks = -(-step_count(scn.duration, scn.dt) // hold) + 1
    records: dict[int, dict[int, dict]] = {i: {} for i in range(n)}
    done: dict[int, dict] = {}  # the summaries, from the files of the agents that finished
    ready: dict[int, int] = {}
    heard_at: dict[int, float] = {}  # when the observer last heard each agent (monotonic s)
    seen: dict[str, int] = {}  # reason -> count: the messages this observer dropped
    lock = threading.Condition()
    # every message of this run carries the token: another run's (the same scenario on one router)
    # or a stranger's is dropped; started: no message of this run was sent before it
    token, started = secrets.token_hex(8), time.time()

    def drop(problem: str) -> None:
        with lock:
            seen[problem] = seen.get(problem, 0) + 1

    def on_state(sample):
        got = wire.decode_state(
            sample.key_expr, sample.payload, swarm, n, ticks, run=token,
            sent_within=(started - wire.CLOCK_SKEW, time.time() + wire.CLOCK_SKEW), tick_time=(hold, scn.dt),
        )  # fmt: skip
        if got.problem:
            return drop(got.problem)
        msg = got.msg
        with lock:
            ready[got.agent] = msg["heard"] if msg["k"] < 0 else n - 1
            heard_at[got.agent] = time.monotonic()
            lock.notify_all()

    def on_record(sample):
        got = wire.decode_record(sample.key_expr, sample.payload, swarm, n, ticks, hold, run=token)
        if got.problem:
            return drop(got.problem)
        with lock:
            # the agent's own file is what it flew: a record on the network after it (a --connect
            # peer's forgery with the run's token) must not replace it; the agent's own late copy
            # of a record in the file is no bad message, and is not counted
            if got.agent in done:
                if records[got.agent].get(got.msg["k"]) != {f: v for f, v in got.msg.items() if f != "run"}:
                    seen["after its file"] = seen.get("after its file", 0) + 1
                return
            records[got.agent][got.msg["k"]] = got.msg
            heard_at[got.agent] = time.monotonic()
            lock.notify_all()

    guards: dict[int | None, dict | None] = {j: None for j in [*range(n), None]}
    if not connect:  # the run's own credentials and access control (a router given is not ours to configure)
        passwords = {wire.user_of(j): secrets.token_hex(16) for j in guards}
        dictionary = path.parent / "users.txt"
        with open(os.open(dictionary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as f:
            f.write("".join(f"{user}:{pw}\n" for user, pw in passwords.items()))
        guards = {j: wire.guard_config(swarm, n, str(dictionary), passwords, j) for j in guards}
    try:
        session = zenoh.open(wire.session_config([observer_endpoint], [*endpoints, *connect], guards[None]))
    except zenoh.ZError as exc:
        if "Address already in use" in str(exc):
            raise _PortTaken(f"the observer's {observer_endpoint} is in use") from None
        raise
    procs: list[subprocess.Popen] = []
    killed: dict[int, float] = {}
    died: dict[int, dict] = {}
    errs = [path.parent / f"agent-{i}.err" for i in range(n)]
    met = False
    try:
        session.declare_subscriber(wire.all_states(swarm), on_state)
        session.declare_subscriber(wire.all_records(swarm), on_record)
        for i in range(n):
            spec = {
                "index": i,
                "swarm": swarm,
                "scenario": str(path),
                "lockstep": lockstep,
                "timeout": timeout,
                "endpoints": endpoints,
                "connect": [observer_endpoint, *connect],
                "summary": str(path.parent / f"agent-{i}.json"),
                "guard": guards[i],
                "run": token,
                "started": started,
            }
            spec_path = path.parent / f"agent-{i}.spec.json"
            with open(os.open(spec_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as f:
                json.dump(spec, f)
            # stderr to a file: a process that dies is named in one line with its last words, and
            # what a library it loads logs does not interleave with the command's output
            with open(errs[i], "wb") as err:
                cmd = [sys.executable, "-m", "swarmfield.fleet.agent", str(spec_path)]
                procs.append(subprocess.Popen(cmd, stderr=err))
        go = session.declare_publisher(wire.go_key(swarm))
        deadline = time.monotonic() + wall_limit
        with lock:
            while len(done) + len(killed) < n and time.monotonic() < deadline:
                if len(ready) == n and min(ready.values()) >= n - 1 and not all(records.values()):
                    go.put(
                        wire.dumps({"run": token})
                    )  # every agent heard every other, and this observer heard them all
                met = met or any(records.values())
                signum = stop_requested()
                if signum is not None:  # SIGINT or SIGTERM: the agents are stopped, what they flew is said
                    _stop_all(procs)
                    stop = KeyboardInterrupt()
                    stop.signum = signum
                    reached = [max(records[j], default=-1) * hold * scn.dt for j in range(n)]
                    stop.t_reached = max(min(reached), 0.0)
                    whole = min(reached) >= scn.duration - 0.5 * scn.dt
                    stop.resume = (
                        f"the {n} agent processes were stopped as they finished: their records reached the "
                        f"end of the flight (t = {min(reached):.3f} s), and nothing is written: run it again "
                        "for its metrics"
                        if met and whole
                        else f"the {n} agent processes were stopped; their records reached t = {min(reached):.3f} "
                        f"to {max(reached):.3f} s (nothing is written: a partial flight has no metrics)"
                        if met
                        else f"the {n} agent processes were stopped before the swarm met"
                    )
                    raise stop
                for j, t_kill in (kill or {}).items():
                    if j in killed or j in done:  # a drill at the end: it may have finished first
                        continue
                    k_now = max(records[j], default=-1)
                    if k_now >= 0 and k_now * hold * scn.dt >= t_kill - 1e-9:
                        procs[j].kill()
                        killed[j] = k_now * hold * scn.dt
                for j, proc in enumerate(procs):
                    code = proc.poll()
                    if code is None or j in killed or j in done:
                        continue
                    if code == 0:  # finished: its file has what it flew, whichever messages arrived
                        _read_summary(path.parent / f"agent-{j}.json", j, records, done)
                        continue
                    if not met:  # before the first tick: a launch that failed, not an agent lost in flight
                        for other in procs:
                            other.kill()
                        if code == PORT_TAKEN:
                            raise _PortTaken(f"agent {j}'s {endpoints[j]} is in use")
                        said = _last_line(errs[j])
                        raise FleetError(
                            f"agents: agent {j} exited with code {code} before the swarm met"
                            + (f": {said}" if said else "")
                        )
                    killed[j] = max(records[j], default=0) * hold * scn.dt  # died on its own
                    died[j] = {"t": killed[j], "code": code, "said": _last_line(errs[j])}
                if met:
                    _stop_the_silent(
                        procs,
                        done,
                        killed,
                        died,
                        heard_at,
                        timeout,
                        lambda j: max(records[j], default=0) * hold * scn.dt,
                        lambda j: _finished_file(path.parent / f"agent-{j}.json", j, records, done),
                    )
                lock.wait(0.02)
        if len(done) + len(killed) < n:
            raise FleetError(f"agents: not every agent finished within {wall_limit:g} s")
    finally:
        if stop_requested() is not None:
            _stop_all(procs)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        session.close()
    return records, done, {j: t for j, t in killed.items() if j not in died}, died, seen


#: The longest ``--timeout`` (s): a neighbour silent for longer is lost, and a run whose lost agent
#: is only found at the wall limit would wait that out instead.
MAX_TIMEOUT = 60.0

#: How long past ``--timeout`` an agent may stay silent once every other agent is done before it
#: is taken for hung (s): its neighbours lost it after ``--timeout``; the margin covers a starved
#: machine's late messages.
SILENT_GRACE = 5.0


def _stop_the_silent(procs, done, killed, died, heard_at, timeout: float, reached, finished) -> None:
    """Stop the agent processes still running once every other agent is done, when each of them has
    said nothing for ``timeout`` + :data:`SILENT_GRACE` s (stopped by a signal, or hung): their
    neighbours lost them long ago, and waiting for them would run out the wall limit. One that wrote
    its summary file (``finished(j)`` reads it) flew the whole flight and is done; each other is
    reported as died, with the time its records reached."""
    left = [j for j in range(len(procs)) if j not in done and j not in killed]
    if not left or len(left) == len(procs):
        return  # all finished, or none has: the agents still fly
    now = time.monotonic()
    silent = {j: now - heard_at.get(j, now) for j in left}
    if any(quiet <= timeout + SILENT_GRACE or procs[j].poll() is not None for j, quiet in silent.items()):
        return
    for j in left:
        procs[j].kill()
        code = procs[j].wait()
        if finished(j):
            continue
        killed[j] = reached(j)
        said = f"silent for {silent[j]:.1f} s after the other agents finished; stopped"
        died[j] = {"t": killed[j], "code": code, "said": said}


#: The run's temporary folder (the scenario, the agents' specs with their passwords, their stderr):
#: removed as the run ends; one left by a run killed outright (SIGKILL) is removed by the next run.
FOLDER_PREFIX = "swarmfield-agents-"
OWNER = "owner.pid"


def clean_stale_folders() -> list[Path]:
    """Remove this user's agents folders whose run's process is gone (a run killed outright); returns them."""
    removed = []
    for folder in Path(tempfile.gettempdir()).glob(f"{FOLDER_PREFIX}*"):
        try:
            if folder.stat().st_uid != os.getuid():
                continue
            pid = int((folder / OWNER).read_text())
        except (OSError, ValueError):
            continue  # not ours, or a run still writing its first file
        if pid_alive(pid):
            continue  # that run is alive (or another user's)
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


def _stop_all(procs: list[subprocess.Popen]) -> None:
    """Each agent process still running: SIGTERM, then SIGKILL after 3 s."""
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    end = time.monotonic() + 3.0
    for proc in procs:
        try:
            proc.wait(timeout=max(end - time.monotonic(), 0.01))
        except subprocess.TimeoutExpired:
            proc.kill()


def _finished_file(path: Path, j: int, records: dict, done: dict) -> bool:
    """Whether agent j wrote its whole summary file (read into ``records`` and ``done`` if so)."""
    if not path.is_file():
        return False
    try:
        _read_summary(path, j, records, done)
    except FleetError:
        return False
    return True


def _read_summary(path: Path, j: int, records: dict, done: dict) -> None:
    """Agent j's summary and records from the file it wrote as it finished (none: it is a failure)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        raise FleetError(f"agents: agent {j} exited without its summary ({path.name})") from None
    for rec in data.pop("records"):
        records[j][rec["k"]] = rec
    done[j] = data


def _replay(scn, x0, v0, records, steps: int, hold: int) -> SimulationResult:
    """The run's record from the agents' per-period records (a killed agent: its last state, at rest)."""
    n = len(x0)
    x = np.empty((steps + 1, n, 3))
    v = np.empty((steps + 1, n, 3))
    a = np.zeros((steps + 1, n, 3))
    for i in range(n):
        last_x = x0[i]
        m = 0
        for k in sorted(records[i]):
            rec = records[i][k]
            count = len(rec["x"])
            n0 = k * hold
            if n0 != m:
                break  # a gap: the agent stopped
            x[n0 : n0 + count, i] = rec["x"]
            v[n0 : n0 + count, i] = rec["v"]
            a[n0 : n0 + count, i] = rec["a"]
            last_x = rec["x"][-1]
            m = n0 + count
        if m <= steps:  # stopped before the end: frozen where it was last, at rest
            x[m:, i] = last_x
            v[m:, i] = 0.0
            a[m:, i] = 0.0
    replay = Replay(scn, x[0], v[0])
    for k in range(steps + 1):
        replay.sample(k, x[k], v[k], a[k])
    return replay.result()


def _measured(agents: list[dict], killed: dict[int, float], n: int, scn) -> dict:
    """Information age and loss as the agents measured them, and the ``sensing`` section they suggest."""
    ages = np.array([age for ag in agents for age in ag["ages"]])
    live = [j for j in range(n) if j not in killed]
    expected = received = 0
    for ag in agents:
        for j in live:
            if j != ag["agent"]:
                expected += ag["ticks"]
                received += min(ag["received"][j], ag["ticks"])
    loss = 0.0 if expected == 0 else 1.0 - received / expected
    period = scn.controller.sample_period
    if len(ages) == 0:
        return {"info_age_mean": None, "loss": loss}
    return {
        "info_age_mean": float(ages.mean()),
        "info_age_p50": float(np.percentile(ages, 50)),
        "info_age_p95": float(np.percentile(ages, 95)),
        "info_age_max": float(ages.max()),
        "loss": loss,
        "states_used": int(len(ages)),
        "sensing": {"latency": int(round(float(np.percentile(ages, 50)) / period)), "loss": round(loss, 6)},
    }

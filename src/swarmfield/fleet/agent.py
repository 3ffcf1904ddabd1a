"""One agent as one operating-system process: ``python -m swarmfield.fleet.agent SPEC`` (started by
``swarmfield agents``; SPEC a JSON file, or the JSON itself).

The agent knows the scenario (the common knowledge of a mission: the law, its gains, v*, the
start) and its own state. At each control tick it publishes its state (:mod:`swarmfield.fleet.wire`),
reads its neighbours' from its subscription, computes its own command with the scenario's
controller (:class:`~swarmfield.engine.stepper.Controller`, the code ``swarmfield run`` runs:
the law sees each agent's neighbourhood only; this process keeps its own row) and integrates its
own motion over the period with the command held, as the simulator integrates a sampled controller.

``lockstep``: tick k waits for every neighbour's state of tick k (a barrier); a neighbour whose state
has not come and that has been silent for ``timeout`` (s) is lost (a waiting agent repeats its
states, so it is heard). Free-running: ticks follow the wall clock at the control rate and use
the latest state heard from each neighbour; the age of each one used (now less its send time, one
clock on one machine) and the states that never arrived are measured. Either way a lost neighbour
(silent for ``timeout``) is sensed where it was last heard of, at rest, and the others go on.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from swarmfield.engine.budget import step_count
from swarmfield.engine.stepper import Controller
from swarmfield.fleet import wire
from swarmfield.registry import INTEGRATORS
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario

__all__ = ["Agent", "main", "open_session", "MEET_WITHIN", "PORT_TAKEN", "REPEAT", "STALL"]

#: Seconds an agent waits to hear from every other before its first tick (N processes start, and
#: load their kernels, on however many cores there are).
MEET_WITHIN = 300.0

#: Lockstep: how often (s) an agent waiting at a barrier says its last two states again (at most a
#: quarter of the timeout), so that it is not taken for lost while it waits.
REPEAT = 0.1

#: Free running: a tick due more than this many seconds ago is flown on the last command, not
#: decided, and so are the next until the agent is less than half of it late (the process was
#: stopped or starved; :meth:`Agent.run`).
STALL = 0.25

#: The exit code of an agent whose listening port was taken before it could bind it (``EX_TEMPFAIL``:
#: the orchestrator tries again on fresh ports).
PORT_TAKEN = 75


class Agent:
    """Agent ``index`` of the scenario at ``path`` (module docstring); ``spec`` as :func:`main` reads it."""

    def __init__(self, spec: dict):
        self.i = int(spec["index"])
        self.swarm = spec["swarm"]
        self.lockstep = bool(spec["lockstep"])
        self.timeout = float(spec["timeout"])
        self.run_token = spec.get("run")  # every message of the run carries it (wire)
        # the earliest time a message of this run can have been sent: the command's start
        self.started = float(spec.get("started", time.time())) - wire.CLOCK_SKEW
        self.scn = load_scenario(spec["scenario"])
        self.summary_path = spec.get("summary")  # where the orchestrator reads the summary and records
        arrays = build_swarm(self.scn)
        self.n = arrays.n
        self.controller = Controller(self.scn, arrays.positions, arrays.velocities)
        # the kernels loaded now, on a controller of its own (a command advances the targets): a first
        # tick that loaded them would leave this process silent for seconds, and lose its neighbours
        Controller(self.scn, arrays.positions, arrays.velocities).command(arrays.positions, arrays.velocities, 0.0)
        self.scn = self.controller.scenario  # sampled
        self.period = self.controller.period
        self.hold = int(round(self.period / self.scn.dt))
        self.steps = step_count(self.scn.duration, self.scn.dt)
        self.method = INTEGRATORS.get(self.scn.integrator, "integrator")
        self.y = np.stack([arrays.positions[self.i], arrays.velocities[self.i]])[:, None, None].copy()  # (2,1,1,3)
        self.x_seen = np.array(arrays.positions)
        self.v_seen = np.array(arrays.velocities)
        self.heard = np.full(self.n, time.time())
        self.lost: dict[int, float] = {}
        self.lost_at: dict[int, int] = {}  # the last tick heard of each neighbour when it was lost
        self._last_k: dict[int, int] = {}  # the tick of each neighbour's state last used
        self._viewed: float | None = None  # when the last tick's view was taken (time.time())
        self._judge_from = 0.0  # after a stall of this process, when it judges its neighbours' silence again
        self.held_ticks = 0  # free running: ticks flown on the last command after a stall of this process
        self.stalls = 0  # ... and the stalls they made up
        self.events: list[dict] = []
        self.lock = threading.Condition()
        self.states: dict[int, dict[int, dict]] = {}  # lockstep: tick -> agent -> message
        self.latest: dict[int, dict] = {}  # free running: agent -> its latest message
        self.ready: set[int] = set()  # heard from
        self.met: set[int] = set()  # known to have heard from everyone
        self.go = False  # the observer's start
        self.received = np.zeros(self.n, dtype=np.int64)
        self.ages: list[float] = []
        self.ticks = -(-self.steps // self.hold) + 1  # the ticks 0 .. ticks - 1 a message may carry
        self.dropped: dict[str, int] = {}  # reason -> count: messages not the schema (wire.decode_state)
        self.last_states: list[bytes] = []  # the states of the last two ticks, as sent

    def _on_state(self, sample) -> None:
        got = wire.decode_state(
            sample.key_expr, sample.payload, self.swarm, self.n, self.ticks, run=self.run_token,
            sent_within=(self.started, time.time() + wire.CLOCK_SKEW), tick_time=(self.hold, self.scn.dt),
        )  # fmt: skip
        if got.problem:  # counted and dropped: a callback that raised would only print a traceback
            with self.lock:
                self.dropped[got.problem] = self.dropped.get(got.problem, 0) + 1
            return
        j, msg = got.agent, got.msg
        if j == self.i:
            return
        with self.lock:
            # heard as recently as the message was sent (within the clocks' skew): a replay of old
            # states keeps no silent (dead) agent alive
            now = time.time()
            self.heard[j] = max(self.heard[j], min(now, msg["sent"] + wire.CLOCK_SKEW))
            self.ready.add(j)
            # j has heard every other agent (a beacon says so, and a state means j has started)
            if msg["k"] >= 0 or msg.get("heard", 0) >= self.n - 1:
                self.met.add(j)
            if msg["k"] >= 0:
                self.received[j] += 1
                if self.lockstep:
                    self.states.setdefault(msg["k"], {})[j] = msg
                elif j not in self.latest or self.latest[j]["k"] <= msg["k"]:
                    self.latest[j] = msg
            self.lock.notify_all()

    def _on_go(self, sample) -> None:
        problem = wire.go_problem(sample.payload, self.run_token)
        if problem is not None:
            with self.lock:
                self.dropped[problem] = self.dropped.get(problem, 0) + 1
            return
        with self.lock:
            self.go = True
            self.lock.notify_all()

    def _publish_state(self, k: int, t: float) -> None:
        x, v = self.y[0, 0, 0].tolist(), self.y[1, 0, 0].tolist()
        msg = {"id": self.i, "k": k, "t": t, "x": x, "v": v, "sent": time.time()}
        payload = wire.dumps(self._token(msg))
        self.last_states = [*self.last_states[-1:], payload]  # what a barrier repeats (_barrier)
        self.pub_state.put(payload)

    def _token(self, msg: dict) -> dict:
        return msg if self.run_token is None else {**msg, "run": self.run_token}

    def _view(self, k: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Every agent's state as this agent senses it at tick k (lost neighbours: last seen, at rest)."""
        x, v = np.array(self.x_seen), np.array(self.v_seen)
        x[self.i], v[self.i] = self.y[0, 0, 0], self.y[1, 0, 0]
        now = time.time()
        with self.lock:
            got = self.states.pop(k, {}) if self.lockstep else dict(self.latest)
            for old in [key for key in self.states if key < k]:
                del self.states[old]
        # free running: a process that was itself stopped (a stall longer than half the timeout since its
        # last tick) judges nobody for one timeout after it: the messages queued meanwhile are still being
        # delivered, oldest first, and its own silence is not its neighbours'
        if not self.lockstep and self._viewed is not None and now - self._viewed > self.timeout / 2:
            self._judge_from = now + self.timeout  # the queue delivered meanwhile is heard first
        stalled = now < self._judge_from
        self._viewed = now
        for j in range(self.n):
            if j == self.i:
                continue
            # free running keeps the latest state of each neighbour, however old: silence for the
            # timeout is what loses it, whether or not a state was ever heard
            silent = j not in got if self.lockstep else now - self.heard[j] > self.timeout
            if j in self.lost and j in got and not silent and got[j]["k"] > self.lost_at[j]:
                # heard again with a state newer than any before the loss: sensed again
                del self.lost[j]
                self.events.append({"t": t, "agent": self.i, "event": "neighbour back", "neighbour": j})
            if j not in self.lost and silent and not stalled:
                self.lost[j] = t
                self.lost_at[j] = got[j]["k"] if j in got else self._last_k.get(j, -1)
                self.events.append({"t": t, "agent": self.i, "event": "neighbour lost", "neighbour": j})
            elif j in got and j not in self.lost:
                self._last_k[j] = got[j]["k"]
                x[j], v[j] = got[j]["x"], got[j]["v"]
                if not self.lockstep:
                    # sent is at most now + CLOCK_SKEW (wire.decode_state): a skew is not a negative age
                    self.ages.append(max(0.0, now - got[j]["sent"]))
            if j in self.lost:
                v[j] = 0.0
        self.x_seen, self.v_seen = x, v
        return x, v

    def _barrier(self, k: int) -> None:
        """Lockstep: wait for every live neighbour's state of tick k; one silent for ``timeout`` s is lost.

        Silent, not late: while it waits, this agent says its states of this tick and the last again,
        every :data:`REPEAT` s at most. So a neighbour waiting out a killed agent one tick behind is
        heard, and not lost by the agents already past that tick (a drill once cascaded so: the
        killed agent's last state reached some agents and not others, and those two ticks apart lost
        each other); and a neighbour one tick behind whose state of tick k was lost hears it again.
        """
        repeat = min(REPEAT, self.timeout / 4)
        said = time.monotonic()
        while True:
            with self.lock:
                have = self.states.get(k, {})
                now = time.time()
                waiting = [j for j in range(self.n) if j != self.i and j not in have and j not in self.lost]
                if all(now - self.heard[j] > self.timeout for j in waiting):
                    return  # everyone is here, or the missing are silent: lost (_view)
                self.lock.wait(min(0.05, repeat))
            if time.monotonic() - said >= repeat:
                for payload in self.last_states:  # outside the lock: our own subscriber hears them
                    self.pub_state.put(payload)
                said = time.monotonic()

    def _integrate(self, a: np.ndarray, n0: int, count: int) -> tuple[list, list]:
        """``count`` steps from step n0 with ``a`` held: the samples n0 .. n0 + count - 1 before each step."""
        ab = np.asarray(a, dtype=np.float64).reshape(1, 1, 3)
        xs, vs = [], []
        for m in range(count):
            xs.append(self.y[0, 0, 0].tolist())
            vs.append(self.y[1, 0, 0].tolist())
            self.y = self.method.step(
                lambda _t, st: np.stack([st[1], ab]), (n0 + m) * self.scn.dt, self.y, self.scn.dt,
                f0=np.stack([self.y[1], ab]),
            )  # fmt: skip
        return xs, vs

    def run(self, session) -> dict:
        """Fly on the open Zenoh ``session`` (:func:`open_session`); the summary it also publishes."""
        self.pub_state = session.declare_publisher(wire.state_key(self.swarm, self.i))
        pub_record = session.declare_publisher(wire.record_key(self.swarm, self.i))
        pub_done = session.declare_publisher(wire.done_key(self.swarm, self.i))
        session.declare_subscriber(wire.all_states(self.swarm), self._on_state)
        session.declare_subscriber(wire.go_key(self.swarm), self._on_go)
        self._meet()
        ticks = -(-self.steps // self.hold)
        records: dict[int, dict] = {}  # what it flew, also kept for the summary file
        start = time.monotonic()
        a = None
        stalled_from = None
        for k in range(ticks + 1):
            n0 = k * self.hold
            t = n0 * self.scn.dt
            if not self.lockstep:
                wait = start + t - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif -wait > (STALL / 2 if stalled_from is not None else STALL) and a is not None and n0 < self.steps:
                    # This process was stopped (or starved): its vehicle flew on meanwhile, holding the
                    # last command, as an autopilot holds its last setpoint. The owed ticks are flown
                    # so, without deciding on states that are seconds old, and the agent is back at
                    # the wall clock's tick while its neighbours still fly (racing through them once
                    # kept it behind until the others had finished, and it lost every one).
                    if stalled_from is None:
                        stalled_from = t
                    self.held_ticks += 1
                    xs, vs = self._integrate(a, n0, min(self.hold, self.steps - n0))
                    # kept for the summary file, not streamed: catching up must be faster than the clock
                    records[k] = {"id": self.i, "k": k, "x": xs, "v": vs, "a": a.tolist()}
                    continue
            if stalled_from is not None:
                # held until less than STALL / 2 late; a stall as long as half the timeout (the one that
                # makes this agent judge nobody for a while, _view) is an event, each one is counted
                self.stalls += 1
                if t - stalled_from >= self.timeout / 2:
                    self.events.append({
                        "t": t, "agent": self.i, "event": "stalled",
                        "why": f"{t - stalled_from:.3f} s of ticks flown on the last command (more than {STALL:g} s late)",
                    })  # fmt: skip
                stalled_from = None
            self._publish_state(k, t)
            if self.lockstep:
                self._barrier(k)
            x, v = self._view(k, t)
            a = self.controller.command(x, v, t)[self.i]
            if n0 >= self.steps:  # the last sample: its command is recorded, as the simulator records it
                me = [self.y[0, 0, 0].tolist()], [self.y[1, 0, 0].tolist()]
                records[k] = {"id": self.i, "k": k, "x": me[0], "v": me[1], "a": a.tolist()}
                pub_record.put(wire.dumps(self._token(records[k])))
                break
            xs, vs = self._integrate(a, n0, min(self.hold, self.steps - n0))
            records[k] = {"id": self.i, "k": k, "x": xs, "v": vs, "a": a.tolist()}
            pub_record.put(wire.dumps(self._token(records[k])))
        summary = {
            "agent": self.i,
            "events": self.events,
            "received": self.received.tolist(),
            "ticks": ticks + 1,
            "ages": self.ages,
            "dropped": dict(self.dropped),
            "held_ticks": self.held_ticks,
            "stalls": self.stalls,
        }
        pub_done.put(wire.dumps(self._token(summary)))
        if self.summary_path is not None:
            # the parent reads this once the process has exited: the last messages before a session
            # closes are not certain to leave it (a starved process), a file is
            tmp = f"{self.summary_path}.tmp"
            with open(tmp, "w") as f:
                json.dump({**summary, "records": list(records.values())}, f)
            os.replace(tmp, self.summary_path)
        time.sleep(0.3)  # let the last messages leave before the session closes
        return summary

    def _meet(self) -> None:
        """Ready beacons until every agent has heard every other: then no first state can be missed
        (a message reaches a subscriber only once the subscription is known to the publisher's side)."""
        deadline = time.monotonic() + MEET_WITHIN
        while time.monotonic() < deadline:
            with self.lock:
                heard = len(self.ready)
            self.pub_state.put(wire.dumps(self._token({"id": self.i, "k": -1, "heard": heard, "sent": time.time()})))
            with self.lock:
                if len(self.ready) >= self.n - 1 and len(self.met) >= self.n - 1 and self.go:
                    break
                self.lock.wait(0.05)
        else:
            raise RuntimeError(f"agent {self.i}: did not hear from every other agent within {MEET_WITHIN:g} s")
        self.pub_state.put(wire.dumps(self._token({"id": self.i, "k": -1, "heard": self.n - 1, "sent": time.time()})))
        self.heard[:] = time.time()


def open_session(spec: dict):
    """The agent's Zenoh peer: listening on its own endpoint, connected to every other's and the ``connect`` ones."""
    import zenoh

    i, endpoints = int(spec["index"]), spec["endpoints"]
    others = [e for j, e in enumerate(endpoints) if j != i]
    return zenoh.open(wire.session_config([endpoints[i]], others + spec["connect"], spec.get("guard")))


def _die_with_parent(parent: int, every: float = 0.25) -> None:
    """A thread that ends this process once its parent (``swarmfield agents``) is gone: an agent
    whose command was killed outright (SIGKILL, which nothing can catch) must not fly on as an
    orphan. The parent's death re-parents it (to init or a subreaper), which getppid shows."""

    def watch():
        while True:
            time.sleep(every)
            if os.getppid() != parent:
                os._exit(PARENT_GONE)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def main(argv: list[str] | None = None) -> int:
    import zenoh

    _die_with_parent(os.getppid())

    arg = (sys.argv[1:] if argv is None else argv)[0]
    # a path to the spec (it holds this agent's password: not on a command line that ps shows), or its JSON
    spec = json.loads(arg if arg.lstrip().startswith("{") else Path(arg).read_text())
    # the port is bound first, before the scenario and kernels load: a taken one fails in a moment
    try:
        session = open_session(spec)
    except zenoh.ZError as exc:
        if "Address already in use" not in str(exc):
            raise
        return PORT_TAKEN  # the orchestrator says so, in one line
    try:
        Agent(spec).run(session)
    except BaseException:
        _closed_within(session, CLOSE_WITHIN)
        raise
    if not _closed_within(session, CLOSE_WITHIN):
        # a session with a peer that is stopped (SIGSTOP) or unreachable may never finish closing;
        # what this agent flew is in its summary file already
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0


#: How long an agent waits for its Zenoh session to close (s) once it has flown and written its file.
CLOSE_WITHIN = 3.0


def _closed_within(session, seconds: float) -> bool:
    """Close ``session`` in a thread of its own; whether it closed within ``seconds``."""
    closer = threading.Thread(target=session.close, daemon=True, name="session-close")
    closer.start()
    closer.join(seconds)
    return not closer.is_alive()


#: The exit code of an agent whose parent died.
PARENT_GONE = 75

if __name__ == "__main__":
    sys.exit(main())

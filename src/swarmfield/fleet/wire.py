"""What the agent processes of ``swarmfield agents`` say to each other over Zenoh, and how they connect.

Keys (``<swarm>`` the scenario's name unless given):

- ``swarmfield/<swarm>/agent/<id>/state``: an agent's state at a control tick, what its
  neighbours sense: ``{"id": id, "k": tick, "t": s, "x": [3], "v": [3], "sent": wall-clock s}``
  (tick -1: a ready beacon before the first tick, ``{"id", "k": -1, "heard": count, "sent"}``);
- ``swarmfield/<swarm>/agent/<id>/record``: the samples of its last period for the observer
  (the ``agents`` command), not for its neighbours: ``{"id", "k", "x": [H][3], "v": [H][3], "a": [3]}``;
- ``swarmfield/<swarm>/agent/<id>/done``: its summary when it stops (events, measured ages and losses);
- ``swarmfield/<swarm>/go``: the observer's start, once every agent has heard every other: ``{"run"}``.

Every message of a run also carries ``"run"``, a token the command draws for the run: a message of
another run (of the same scenario on the same router) or from a peer that was not told the token is
dropped. It is not a secret from whoever can read the traffic (docs/agents.md, "Trust").

Payloads are JSON: Python writes a float so that it reads back to the same double, so a state
crosses the wire exactly (the lockstep run equals the simulator's bit for bit).

Every message received goes through :func:`decode_state`, :func:`decode_record` or
:func:`decode_go`, which never raise: a message that is not the schema (not JSON, a missing or extra field, a wrong type or shape,
a value that is not finite or out of range, a key that names no agent of the swarm, a payload
whose ``id`` is not the key's, a duplicated key, another run's token, a ``sent`` time that cannot
be this run's) is answered with the reason it is dropped, which the receiver counts
(:data:`DROP_REASONS`). The key's id and the payload's id must agree, so that a message cannot say
it is one agent while published as another; what that does not protect against is said in
docs/agents.md ("Trust").

Sessions are Zenoh peers with multicast scouting off: each agent listens on
``tcp/<host>:<port + id>`` and connects to every other agent's endpoint, plus any ``connect``
endpoints given (a Zenoh router for several machines, docs/agents.md). Without ``connect``, each
session authenticates with its own user name and password (Zenoh's ``usrpwd``, drawn for the run)
and enforces :func:`access_control`: a peer without the run's credentials cannot join, and an
agent's keys take messages only from that agent.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

from swarmfield.errors import ScenarioError

__all__ = [
    "swarm_chunk",
    "state_key",
    "record_key",
    "done_key",
    "go_key",
    "all_states",
    "all_records",
    "all_done",
    "agent_of",
    "session_config",
    "guard_config",
    "access_control",
    "user_of",
    "check_endpoint",
    "endpoint",
    "dumps",
    "loads",
    "decode_state",
    "decode_record",
    "decode_go",
    "go_problem",
    "Decoded",
    "DROP_REASONS",
    "BOUND",
    "MAX_STATE_BYTES",
    "CLOCK_SKEW",
]

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})(\?[^#]*)?(#.*)?$")


_KEY_CHUNK = re.compile(r"[^A-Za-z0-9_.\-]")


def swarm_chunk(name: str) -> str:
    """A scenario's name as one chunk of a Zenoh key expression: every character that is not a
    letter, digit, ``_``, ``.`` or ``-`` becomes ``_``. Zenoh refuses ``*``, ``$``, ``#``, ``?``
    and ``/`` splits a chunk (eclipse-zenoh/roadmap ``rfcs/ALL/Key Expressions.md``); a run's key
    is also told apart by its token, so two names that map alike never mix."""
    return _KEY_CHUNK.sub("_", name) or "_"


def state_key(swarm: str, agent: int) -> str:
    return f"swarmfield/{swarm}/agent/{agent}/state"


def record_key(swarm: str, agent: int) -> str:
    return f"swarmfield/{swarm}/agent/{agent}/record"


def done_key(swarm: str, agent: int) -> str:
    return f"swarmfield/{swarm}/agent/{agent}/done"


def go_key(swarm: str) -> str:
    """The observer's start signal (``swarmfield agents``): every agent has heard every other and it."""
    return f"swarmfield/{swarm}/go"


def all_states(swarm: str) -> str:
    return f"swarmfield/{swarm}/agent/*/state"


def all_records(swarm: str) -> str:
    return f"swarmfield/{swarm}/agent/*/record"


def all_done(swarm: str) -> str:
    return f"swarmfield/{swarm}/agent/*/done"


def agent_of(key: str) -> int:
    """The agent id in a key of this module."""
    return int(str(key).split("/")[3])


def endpoint(host: str, port: int) -> str:
    """The TCP endpoint of ``host`` (an IPv4 address, a name, or an IPv6 address, which Zenoh takes
    in brackets: ``tcp/[::1]:7447``) and ``port``."""
    return f"tcp/[{host}]:{port}" if ":" in host else f"tcp/{host}:{port}"


def check_endpoint(text: str, option: str = "--connect") -> str:
    """A Zenoh endpoint ``<protocol>/<host>:<port>``; one clear error where it does not parse."""
    m = _ENDPOINT.match(text.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError(option, f"{text!r} is not a Zenoh endpoint (expected e.g. tcp/127.0.0.1:7447)")
    return text.strip()


def session_config(listen: list[str], connect: list[str], guard: dict | None = None):
    """A peer's configuration: multicast scouting off, these endpoints; ``guard`` (:func:`guard_config`)
    adds the user name and password it authenticates with and the access control it enforces."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    if guard is not None:
        usrpwd = {"user": guard["user"], "password": guard["password"], "dictionary_file": guard["dictionary"]}
        config.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
        config.insert_json5("access_control", json.dumps(access_control(guard["swarm"], guard["n"])))
    return config


def user_of(agent: int | None) -> str:
    """The Zenoh user name of agent ``agent``, or of the observer (None)."""
    return "observer" if agent is None else f"agent-{agent}"


def guard_config(swarm: str, n: int, dictionary: str, passwords: dict[str, str], agent: int | None) -> dict:
    """What :func:`session_config` needs to authenticate agent ``agent`` (None: the observer)."""
    user = user_of(agent)
    return {"swarm": swarm, "n": n, "dictionary": dictionary, "user": user, "password": passwords[user]}


def access_control(swarm: str, n: int) -> dict:
    """Zenoh access control binding each agent's keys to its user: a peer takes a ``put`` (or
    ``delete``) on ``swarmfield/<swarm>/agent/<j>/**`` only from user ``agent-<j>``, and on the
    go key only from the observer. Everything else is allowed (declarations, the other swarms)."""
    users = [user_of(j) for j in range(n)] + [user_of(None)]
    rules, subjects, policies = [], [], []
    for j in [*range(n), None]:
        key = go_key(swarm) if j is None else f"swarmfield/{swarm}/agent/{j}/**"
        name = "go" if j is None else f"a{j}"
        rules.append({"id": f"deny-{name}", "messages": ["put", "delete"], "flows": ["ingress"],
                      "permission": "deny", "key_exprs": [key]})  # fmt: skip
        subjects.append({"id": f"not-{name}", "usernames": [u for u in users if u != user_of(j)]})
        policies.append({"rules": [f"deny-{name}"], "subjects": [f"not-{name}"]})
    return {"enabled": True, "default_permission": "allow", "rules": rules, "subjects": subjects, "policies": policies}


def dumps(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def loads(payload) -> dict:
    return json.loads(payload.to_bytes() if hasattr(payload, "to_bytes") else payload)


#: Why a received message is dropped: the keys of the counts an agent and the observer report.
DROP_REASONS = (
    "unknown key",  # not an agent of this swarm (an id out of range, or not a canonical number)
    "too large",
    "not JSON",
    "not the schema",  # not an object, a missing or an extra field, a wrong type
    "wrong shape",  # a vector that is not 3 numbers, a record whose lengths do not agree
    "not finite",
    "out of range",  # a coordinate beyond BOUND, a tick outside the flight
    "spoofed id",  # the payload's id is not the key's
    "duplicate key",  # a JSON object naming a field twice (parsers disagree on which one wins)
    "other run",  # a token that is not this run's, or none where the run has one
    "implausible time",  # a send time before the run began or after now, beyond CLOCK_SKEW
    "after its file",  # a record of an agent whose own summary file the observer has read
)

#: The seconds two clocks of one run may disagree by: a ``sent`` earlier than the run's start, or
#: later than the receiver's now, by more than this cannot be a message of this run. On one machine
#: there is one clock; across machines, NTP keeps them within milliseconds.
CLOCK_SKEW = 1.0

#: The largest magnitude of a coordinate, velocity or command component a message may carry (m,
#: m/s, m/s^2): beyond it a squared distance could overflow, and no flight is that large.
BOUND = 1e9

#: The largest state payload (a state is about 200 bytes).
MAX_STATE_BYTES = 4096

_ID = re.compile(r"(0|[1-9][0-9]{0,8})")


@dataclass(frozen=True)
class Decoded:
    """A received message: the agent it is from and its fields, or why it is dropped (``problem``)."""

    agent: int | None = None
    msg: dict | None = None
    problem: str | None = None


def _agent_in(key, swarm: str, kind: str, n: int) -> int | None:
    """The agent id in ``swarmfield/<swarm>/agent/<id>/<kind>``, or None: not such a key, or no agent 0..n-1."""
    key = str(key)
    head, tail = f"swarmfield/{swarm}/agent/", f"/{kind}"
    if not (key.startswith(head) and key.endswith(tail)) or len(key) <= len(head) + len(tail):
        return None
    m = _ID.fullmatch(key[len(head) : -len(tail)])
    if m is None or int(m.group(1)) >= n:
        return None
    return int(m.group(1))


def _size(payload) -> int | None:
    """The payload's length without copying it (a Zenoh ``ZBytes`` has ``len``), or None."""
    try:
        return len(payload)
    except TypeError:
        return None


def _bytes(payload) -> bytes | None:
    try:
        data = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
        return data.encode() if isinstance(data, str) else bytes(data)
    except (TypeError, ValueError, UnicodeError):
        return None


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a number of this schema")


class _DuplicateKey(ValueError):
    pass


def _unique(pairs: list) -> dict:
    """An object whose keys are all different: ``{"id": 1, "id": 2}`` is one parser's agent 1 and
    another's agent 2, so it is no agent's message."""
    obj = dict(pairs)
    if len(obj) != len(pairs):
        raise _DuplicateKey
    return obj


@dataclass(frozen=True)
class _Unparsed:
    problem: str


def _parse(data: bytes):
    """The JSON value, or :class:`_Unparsed` with the reason: "not JSON" where it does not parse
    (NaN and Infinity are not JSON), "duplicate key"."""
    try:
        return json.loads(data, parse_constant=_refuse_constant, object_pairs_hook=_unique)
    except _DuplicateKey:
        return _Unparsed("duplicate key")
    except (ValueError, RecursionError, UnicodeError):  # deep nesting is a RecursionError
        return _Unparsed("not JSON")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number_problem(value, bound: float = BOUND) -> str | None:
    """None for a finite number within ``bound``, else the reason it is not one."""
    if not _is_number(value):
        return "not the schema"
    try:
        f = float(value)
    except OverflowError:  # an integer literal beyond a double
        return "out of range"
    if not math.isfinite(f):
        return "not finite"
    return None if abs(f) <= bound else "out of range"


def _vector_problem(value) -> str | None:
    if not isinstance(value, list):
        return "not the schema"
    if len(value) != 3:
        return "wrong shape"
    for c in value:
        if isinstance(c, list):
            return "wrong shape"
        problem = _number_problem(c)
        if problem:
            return problem
    return None


def _envelope(key, payload, swarm: str, kind: str, n: int, limit: int, run: str | None) -> Decoded:
    """The checks common to every kind: the key, the size (before the payload is copied), JSON
    without a duplicated key, an object whose ``id`` is the key's. The run's token is checked last
    (:func:`_run_problem`), so that a stranger's malformed message is counted for what is wrong with it."""
    agent = _agent_in(key, swarm, kind, n)
    if agent is None:
        return Decoded(problem="unknown key")
    size = _size(payload)
    if size is not None and size > limit:  # a hostile 8 MiB payload is not copied out of Zenoh's buffer
        return Decoded(agent, problem="too large")
    data = _bytes(payload)
    if data is None:
        return Decoded(agent, problem="not JSON")
    if len(data) > limit:
        return Decoded(agent, problem="too large")
    msg = _parse(data)
    if isinstance(msg, _Unparsed):
        return Decoded(agent, problem=msg.problem)
    if not isinstance(msg, dict) or "id" not in msg or not _is_int(msg["id"]):
        return Decoded(agent, problem="not the schema")
    if msg["id"] != agent:
        return Decoded(agent, problem="spoofed id")
    return Decoded(agent, msg)


def _run_problem(msg: dict, run: str | None) -> str | None:
    """None where ``msg`` is of run ``run`` (None: a run without a token, the field absent)."""
    if run is None:
        return "not the schema" if "run" in msg else None
    if "run" not in msg:
        return "other run"  # a stranger's, or a run without a token
    if not isinstance(msg["run"], str):
        return "not the schema"
    return None if msg["run"] == run else "other run"


def _fields_problem(msg: dict, names: tuple[str, ...], run: str | None) -> str | None:
    """None where ``msg`` has exactly the fields ``names`` (and ``run``, which :func:`_run_problem` checks)."""
    have = set(msg) - {"run"} if run is not None else set(msg)
    return None if have == set(names) else "not the schema"


def decode_state(
    key,
    payload,
    swarm: str,
    n: int,
    ticks: int,
    *,
    run: str | None = None,
    sent_within: tuple[float, float] | None = None,
    tick_time: tuple[int, float] | None = None,
) -> Decoded:
    """A state or ready beacon on ``key`` from an agent of ``swarm`` (``n`` agents, ticks 0..ticks - 1).

    ``run``: the run's token, which the message must carry (None: the message has no ``run``).
    ``sent_within``: (earliest, latest) wall-clock times a ``sent`` may hold, the run's start and the
    receiver's now widened by :data:`CLOCK_SKEW` (None: any finite time). ``tick_time``: (hold, dt),
    and a state of tick k must say ``t = (k * hold) * dt``, the time its sender computes.

    Never raises: a message that is not the schema comes back with ``problem`` set (one of
    :data:`DROP_REASONS`) and is to be counted and dropped.
    """
    got = _envelope(key, payload, swarm, "state", n, MAX_STATE_BYTES, run)
    if got.problem:
        return got
    msg = got.msg
    k = msg.get("k")
    if not _is_int(k):
        return Decoded(got.agent, problem="not the schema")
    fields = ("id", "k", "heard", "sent") if k == -1 else ("id", "k", "t", "x", "v", "sent")
    if _fields_problem(msg, fields, run):
        return Decoded(got.agent, problem="not the schema")
    if not -1 <= k < ticks:
        return Decoded(got.agent, problem="out of range")
    if k == -1:
        if not _is_int(msg["heard"]):
            return Decoded(got.agent, problem="not the schema")
        if not 0 <= msg["heard"] < n:
            return Decoded(got.agent, problem="out of range")
        problems = [_number_problem(msg["sent"], math.inf)]  # a wall-clock time, s since 1970
    else:
        problems = [_number_problem(msg["t"]), _number_problem(msg["sent"], math.inf)]
        problems += [_vector_problem(msg["x"]), _vector_problem(msg["v"])]
    problem = next((p for p in problems if p), None)
    if problem:
        return Decoded(got.agent, problem=problem)
    if sent_within is not None and not sent_within[0] <= msg["sent"] <= sent_within[1]:
        return Decoded(got.agent, problem="implausible time")
    if k >= 0 and tick_time is not None and msg["t"] != (k * tick_time[0]) * tick_time[1]:
        return Decoded(got.agent, problem="out of range")  # a state that is not of the tick it says
    problem = _run_problem(msg, run)
    return Decoded(got.agent, problem=problem) if problem else got


def decode_record(key, payload, swarm: str, n: int, ticks: int, hold: int, *, run: str | None = None) -> Decoded:
    """A record on ``key``: ``1 .. hold`` samples of positions and velocities and the command held.

    Never raises, as :func:`decode_state` (``run`` as there).
    """
    got = _envelope(key, payload, swarm, "record", n, 256 + 256 * hold, run)
    if got.problem:
        return got
    msg = got.msg
    if _fields_problem(msg, ("id", "k", "x", "v", "a"), run) or not _is_int(msg["k"]):
        return Decoded(got.agent, problem="not the schema")
    if not 0 <= msg["k"] < ticks:
        return Decoded(got.agent, problem="out of range")
    xs, vs = msg["x"], msg["v"]
    if not isinstance(xs, list) or not isinstance(vs, list):
        return Decoded(got.agent, problem="not the schema")
    if not 1 <= len(xs) <= hold or len(vs) != len(xs):
        return Decoded(got.agent, problem="wrong shape")
    for vector in [*xs, *vs, msg["a"]]:
        problem = _vector_problem(vector)
        if problem:
            return Decoded(got.agent, problem=problem)
    problem = _run_problem(msg, run)
    return Decoded(got.agent, problem=problem) if problem else got


def go_problem(payload, run: str | None) -> str | None:
    """Why ``payload`` is not the observer's go of run ``run`` (one of :data:`DROP_REASONS`), or None
    where it is (a run without a token takes any go)."""
    if run is None:
        return None
    size = _size(payload)
    if size is not None and size > MAX_STATE_BYTES:
        return "too large"
    data = _bytes(payload)
    if data is None or len(data) > MAX_STATE_BYTES:
        return "too large"
    msg = _parse(data)
    if isinstance(msg, _Unparsed):
        return msg.problem
    if not isinstance(msg, dict) or "run" not in msg:
        return "not the schema"
    if msg["run"] != run:
        return "other run"
    if set(msg) != {"run"}:
        return "not the schema"
    return None


def decode_go(payload, run: str | None) -> bool:
    """Whether ``payload`` is the observer's go of run ``run`` (None: a run without a token, any go)."""
    return go_problem(payload, run) is None

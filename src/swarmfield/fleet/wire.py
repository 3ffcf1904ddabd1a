"""What the agent processes of ``swarmfield agents`` say to each other over Zenoh, and how they connect.

Keys (``<swarm>`` the scenario's name unless given):

- ``swarmfield/<swarm>/agent/<id>/state``: an agent's state at a control tick, what its
  neighbours sense: ``{"k": tick, "t": s, "x": [3], "v": [3], "sent": wall-clock s}``
  (tick -1: a ready beacon before the first tick);
- ``swarmfield/<swarm>/agent/<id>/record``: the samples of its last period for the observer
  (the ``agents`` command), not for its neighbours: ``{"k", "x": [H][3], "v": [H][3], "a": [3]}``;
- ``swarmfield/<swarm>/agent/<id>/done``: its summary when it stops (events, measured ages and losses);
- ``swarmfield/<swarm>/go``: the observer's start, once every agent has heard every other.

Payloads are JSON: Python writes a float so that it reads back to the same double, so a state
crosses the wire exactly (the lockstep run equals the simulator's bit for bit).

Sessions are Zenoh peers with multicast scouting off: each agent listens on
``tcp/<host>:<port + id>`` and connects to every other agent's endpoint, plus any ``connect``
endpoints given (a Zenoh router for several machines, docs/agents.md).
"""

from __future__ import annotations

import json
import re

from swarmfield.errors import ScenarioError

__all__ = [
    "state_key",
    "record_key",
    "done_key",
    "go_key",
    "all_states",
    "all_records",
    "all_done",
    "agent_of",
    "session_config",
    "check_endpoint",
    "dumps",
    "loads",
]

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})(\?[^#]*)?(#.*)?$")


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


def check_endpoint(text: str, option: str = "--connect") -> str:
    """A Zenoh endpoint ``<protocol>/<host>:<port>``; one clear error where it does not parse."""
    m = _ENDPOINT.match(text.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError(option, f"{text!r} is not a Zenoh endpoint (expected e.g. tcp/127.0.0.1:7447)")
    return text.strip()


def session_config(listen: list[str], connect: list[str]):
    """A peer's configuration: multicast scouting off, these endpoints."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


def dumps(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def loads(payload) -> dict:
    return json.loads(payload.to_bytes() if hasattr(payload, "to_bytes") else payload)

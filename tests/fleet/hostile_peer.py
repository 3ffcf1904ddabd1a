"""A hostile Zenoh peer for the agents' tests: ``python hostile_peer.py SWARM PORT SECONDS [ENDPOINT ...]``.

It listens on ``tcp/127.0.0.1:PORT`` (the agents and the observer are given it with ``--connect``)
and connects to the ENDPOINTs (the agents' own, to try its way in without being invited),
says ``ready`` on stdout, then publishes every kind of bad message on the swarm's keys every 10 ms
for SECONDS: a 2-component position, non-JSON bytes, an unknown agent, missing fields, an id that
is not the key's, a non-finite coordinate, a non-canonical id and a malformed record; and what
a well-formed peer without the run's token can send: a state with a duplicated ``id`` (agent 2's
state of tick 1 to a parser where the last key wins), ready beacons for every agent (once they
started the swarm before it had met, and agents lost neighbours at t = 0), a go, and a payload
over the size of a state.
"""

from __future__ import annotations

import json
import sys
import time

import zenoh

#: A payload over a state's 4 KiB (the tester's were 8 MiB; this keeps two shared cores for the agents).
BIG = b"{" + b" " * (64 * 1024) + b"}"


def messages(swarm: str, k: int) -> list[tuple[str, bytes]]:
    now = time.time()
    base = f"swarmfield/{swarm}/agent"

    def state(i: int, **change) -> bytes:
        msg = {"id": i, "k": k, "t": 0.01 * k, "x": [0.0, 0.0, 0.0], "v": [0.0, 0.0, 0.0], "sent": now}
        msg.update(change)
        return json.dumps({key: value for key, value in msg.items() if value is not None}).encode()

    return [
        (f"{base}/1/state", state(1, x=[1.0, 2.0])),  # wrong shape
        (f"{base}/2/state", b"\xffnot json{"),
        (f"{base}/7/state", state(7)),  # no agent 7 in five
        (f"{base}/01/state", state(1)),  # not canonical
        (f"{base}/3/state", state(3, x=None, v=None)),  # missing fields
        (f"{base}/2/state", state(3)),  # spoofed: agent 3's state on agent 2's key
        (f"{base}/0/state", state(0).replace(b'"x": [0.0', b'"x": [1e999')),  # not finite
        (f"{base}/4/state", state(4, x=[3e38, 0.0, 0.0])),  # out of range
        (
            f"{base}/1/record",
            json.dumps({"id": 1, "k": k, "x": [[0.0, 0.0]], "v": [[0.0, 0.0, 0.0]], "a": [0.0, 0.0, 0.0]}).encode(),
        ),  # fmt: skip
        (f"{base}/2/state", b'{"id":1,"id":2,"k":1,"t":0.0,"x":[0,0,0],"v":[0,0,0],"sent":%r}' % now),  # duplicate
        *((f"{base}/{i}/state", json.dumps({"id": i, "k": -1, "heard": 4, "sent": now}).encode()) for i in range(5)),
        (f"swarmfield/{swarm}/go", b"go"),
        *([(f"{base}/0/state", BIG), (f"{base}/4/record", BIG)] if k % 20 == 0 else []),
    ]


def main() -> int:
    swarm, port, seconds, endpoints = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4:]
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    config.insert_json5("connect/endpoints", json.dumps(endpoints))  # retried until they listen
    session = zenoh.open(config)
    print("ready", flush=True)
    end = time.monotonic() + seconds
    k = 0
    try:
        while time.monotonic() < end:
            for key, payload in messages(swarm, k % 50):
                session.put(key, payload)
            k += 1
            time.sleep(0.01)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

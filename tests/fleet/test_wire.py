"""The agents' message decoder: each kind of bad message is dropped with its reason, never raised."""

from __future__ import annotations

import json

import pytest

from swarmfield.fleet import wire

SWARM, N, TICKS, HOLD = "case1", 5, 201, 4
KEY = wire.state_key(SWARM, 1)


def _state(**change) -> dict:
    msg = {"id": 1, "k": 3, "t": 0.03, "x": [1.0, 2.0, 0.5], "v": [0.0, -1.0, 0.25], "sent": 1.7e9}
    msg.update(change)
    return {key: value for key, value in msg.items() if value is not ...}


def _decode(msg, key=KEY) -> wire.Decoded:
    payload = msg if isinstance(msg, bytes) else json.dumps(msg).encode()
    return wire.decode_state(key, payload, SWARM, N, TICKS)


def test_a_well_formed_state_and_beacon_decode_as_sent():
    got = _decode(_state())
    assert got.problem is None and got.agent == 1 and got.msg == _state()
    beacon = {"id": 1, "k": -1, "heard": 4, "sent": 1.7e9}
    assert _decode(beacon).msg == beacon


@pytest.mark.parametrize(
    "msg, problem",
    [
        (_state(x=[1.0, 2.0]), "wrong shape"),  # the 2-component position that killed four agents
        (_state(v=[0.0, 0.0, 0.0, 0.0]), "wrong shape"),
        (_state(x=[[1.0], 2.0, 3.0]), "wrong shape"),
        (_state(x="here"), "not the schema"),
        (_state(x=[1.0, "2", 3.0]), "not the schema"),
        (_state(x=[True, 0.0, 0.0]), "not the schema"),
        (_state(x=...), "not the schema"),  # a missing field
        (_state(sent=...), "not the schema"),
        (_state(extra=1), "not the schema"),
        (_state(k=2.0), "not the schema"),
        (_state(k=True), "not the schema"),
        (_state(id="1"), "not the schema"),
        (_state(id=...), "not the schema"),
        ([1, 2, 3], "not the schema"),
        ("a string", "not the schema"),
        (_state(id=2), "spoofed id"),  # published on agent 1's key, saying it is agent 2
        (_state(x=[1e400, 0.0, 0.0]), "not JSON"),  # json.dumps writes Infinity, Python's token
        (_state(v=[float("nan"), 0.0, 0.0]), "not JSON"),
        (b'{"id":1,"k":3,"t":0,"x":[1e999,0,0],"v":[0,0,0],"sent":0}', "not finite"),
        (_state(x=[3e38, 0.0, 0.0]), "out of range"),
        (_state(x=[10**400, 0.0, 0.0]), "out of range"),  # an integer beyond a double
        (_state(k=TICKS), "out of range"),
        (_state(k=-2), "out of range"),
        ({"id": 1, "k": -1, "heard": 5, "sent": 0.0}, "out of range"),
        ({"id": 1, "k": -1, "heard": 4, "sent": 0.0, "x": [0, 0, 0]}, "not the schema"),
        (b"\xff\xfe not json", "not JSON"),
        (b"", "not JSON"),
        (b'{"id": 1, "k": NaN}', "not JSON"),  # NaN, Infinity: Python's tokens, not JSON
        (b"[" * 100_000 + b"]" * 100_000, "too large"),
        (b"[" * 2000 + b"]" * 2000, "not JSON"),  # nested beyond the parser's recursion
    ],
)
def test_a_bad_state_is_dropped_with_its_reason(msg, problem):
    got = _decode(msg)
    assert got.problem == problem and got.msg is None


@pytest.mark.parametrize(
    "key",
    [
        wire.state_key(SWARM, 5),  # no agent 5 in a swarm of five
        wire.state_key(SWARM, -1),
        f"swarmfield/{SWARM}/agent/01/state",  # not canonical: would alias agent 1
        f"swarmfield/{SWARM}/agent/ 1/state",
        f"swarmfield/{SWARM}/agent/1e0/state",
        f"swarmfield/{SWARM}/agent//state",
        f"swarmfield/{SWARM}/agent/1/record",
        wire.state_key("another", 1),
        "swarmfield",
        "",
    ],
)
def test_a_key_that_names_no_agent_of_the_swarm_is_dropped(key):
    assert _decode(_state(), key=key).problem == "unknown key"


def test_records_are_checked_for_their_lengths_and_values():
    key = wire.record_key(SWARM, 2)
    good = {"id": 2, "k": 0, "x": [[0.0, 0.0, 0.0]] * HOLD, "v": [[1.0, 0.0, 0.0]] * HOLD, "a": [0.0, 0.0, 0.0]}

    def decode(**change):
        return wire.decode_record(key, json.dumps({**good, **change}).encode(), SWARM, N, TICKS, HOLD)

    assert decode().problem is None and decode().agent == 2
    assert decode(x=good["x"][:-1]).problem == "wrong shape"  # x and v of different lengths
    assert decode(x=[[0.0, 0.0, 0.0]] * (HOLD + 1), v=[[0.0, 0.0, 0.0]] * (HOLD + 1)).problem == "wrong shape"
    assert decode(x=[], v=[]).problem == "wrong shape"
    assert decode(a=[0.0, 0.0]).problem == "wrong shape"
    assert decode(x=[[0.0, 1e308 * 10, 0.0]] * HOLD).problem == "not JSON"  # Infinity
    inf = json.dumps({**good, "a": [0.0, 0.0, 0.0]}).replace('"a": [0.0', '"a": [1e999')
    assert wire.decode_record(key, inf.encode(), SWARM, N, TICKS, HOLD).problem == "not finite"
    assert decode(id=3).problem == "spoofed id"
    assert decode(k=TICKS).problem == "out of range"


def test_a_zenoh_payload_is_read_through_its_bytes():
    class Payload:
        def to_bytes(self):
            return json.dumps(_state()).encode()

    class Broken:
        def to_bytes(self):
            raise TypeError("not bytes")

    assert wire.decode_state(KEY, Payload(), SWARM, N, TICKS).problem is None
    assert wire.decode_state(KEY, Broken(), SWARM, N, TICKS).problem == "not JSON"
    assert wire.decode_state(KEY, object(), SWARM, N, TICKS).problem == "not JSON"


@pytest.mark.parametrize(
    "payload",
    [
        b'{"id":1,"id":2,"k":1,"t":0.0,"x":[0,0,0],"v":[0,0,0],"sent":0}',  # agent 2 to one parser, 1 to another
        b'{"id":1,"k":3,"k":4,"t":0.03,"x":[1,2,0.5],"v":[0,-1,0.25],"sent":1.7e9}',
        b'{"id":1,"k":-1,"heard":4,"heard":0,"sent":1.7e9}',
        b'{"id":1,"k":3,"t":0.03,"x":[1,2,0.5],"v":[0,-1,0.25],"sent":1.7e9,"sent":1.7e9}',  # even the same value
    ],
)
def test_a_duplicated_json_key_is_dropped(payload):
    """Once parsed as agent 2's state of tick 1 (the last "id" wins), at rest at the origin."""
    got = wire.decode_state(wire.state_key(SWARM, 2), payload, SWARM, N, TICKS)
    assert got.problem == "duplicate key" and got.msg is None
    assert wire.decode_state(KEY, payload, SWARM, N, TICKS).problem == "duplicate key"
    record = b'{"id":2,"k":0,"x":[[0,0,0]],"v":[[0,0,0]],"a":[0,0,0],"a":[1,1,1]}'
    assert wire.decode_record(wire.record_key(SWARM, 2), record, SWARM, N, TICKS, HOLD).problem == "duplicate key"


def test_a_sent_time_outside_the_run_is_dropped():
    within = (1.7e9 - 1.0, 1.7e9 + 10.0)  # the run's start and the receiver's now, widened by the skew

    def problem(sent, k=3):
        msg = _state(sent=sent) if k >= 0 else {"id": 1, "k": -1, "heard": 4, "sent": sent}
        return wire.decode_state(KEY, json.dumps(msg).encode(), SWARM, N, TICKS, sent_within=within).problem

    assert problem(1.7e9) is None and problem(1.7e9 + 10.0) is None and problem(1.7e9 - 1.0) is None
    assert problem(0) == "implausible time"  # the age of 1.8e9 s once reported
    assert problem(0, k=-1) == "implausible time"
    assert problem(1.7e9 + 10.5) == "implausible time"  # from the future: a negative age
    assert problem(1.7e9 - 2.0) == "implausible time"  # before the run began
    assert problem(10**400) == "out of range"


def test_a_state_must_say_the_time_of_its_tick():
    hold, dt = 10, 0.001

    def problem(k, t):
        payload = json.dumps(_state(k=k, t=t)).encode()
        return wire.decode_state(KEY, payload, SWARM, N, TICKS, tick_time=(hold, dt)).problem

    assert problem(3, (3 * hold) * dt) is None and problem(0, 0.0) is None
    assert problem(1, 0.0) == "out of range" and problem(3, 0.03 + 1e-12) == "out of range"


def test_a_run_token_binds_every_message_to_its_run():
    run = "a1b2c3d4e5f60718"
    good = {**_state(), "run": run}

    def problem(msg):
        return wire.decode_state(KEY, json.dumps(msg).encode(), SWARM, N, TICKS, run=run).problem

    assert problem(good) is None
    assert problem({"id": 1, "k": -1, "heard": 4, "sent": 1.7e9, "run": run}) is None
    # the tester's spoofed beacons: well formed, but not of this run, so they cannot start the swarm early
    assert problem({"id": 1, "k": -1, "heard": 4, "sent": 1.7e9}) == "other run"
    assert problem({**good, "run": "0000000000000000"}) == "other run"
    assert problem({**good, "run": 7}) == "not the schema"
    assert wire.decode_state(KEY, json.dumps(good).encode(), SWARM, N, TICKS).problem == "not the schema"
    key = wire.record_key(SWARM, 2)
    record = {"id": 2, "k": 0, "x": [[0.0, 0.0, 0.0]], "v": [[0.0, 0.0, 0.0]], "a": [0.0, 0.0, 0.0]}
    assert (
        wire.decode_record(key, json.dumps({**record, "run": run}).encode(), SWARM, N, TICKS, HOLD, run=run).problem
        is None
    )
    assert wire.decode_record(key, json.dumps(record).encode(), SWARM, N, TICKS, HOLD, run=run).problem == "other run"
    other = json.dumps({**record, "run": "x"}).encode()
    assert wire.decode_record(key, other, SWARM, N, TICKS, HOLD, run=run).problem == "other run"
    assert wire.decode_go(wire.dumps({"run": run}), run)
    for go, reason in (
        (b"go", "not JSON"),
        (b"\x00" * 100, "not JSON"),
        (b"\xff\xfe not json", "not JSON"),
        (wire.dumps({"run": "x"}), "other run"),
        (wire.dumps({"x": 1}), "not the schema"),
        (wire.dumps([run]), "not the schema"),
        (wire.dumps({"run": run, "x": 1}), "not the schema"),  # once counted as another run's
        (b"{" + b" " * 10**6 + b"}", "too large"),
        (b"[" * 200_000, "too large"),
    ):
        assert not wire.decode_go(go, run), go
        assert wire.go_problem(go, run) == reason, go


def test_an_oversized_zenoh_payload_is_refused_before_it_is_copied():
    class Huge:
        """A Zenoh ZBytes of 8 MiB: its len is known without copying it out."""

        def __len__(self):
            return 8 * 1024 * 1024

        def to_bytes(self):
            raise AssertionError("copied an oversized payload")

    assert wire.decode_state(KEY, Huge(), SWARM, N, TICKS).problem == "too large"
    assert wire.decode_record(wire.record_key(SWARM, 1), Huge(), SWARM, N, TICKS, HOLD).problem == "too large"
    assert not wire.decode_go(Huge(), "run")


def test_a_real_zenoh_payload_has_its_length_without_a_copy():
    zenoh = pytest.importorskip("zenoh")
    payload = zenoh.ZBytes(b"{" + b" " * (wire.MAX_STATE_BYTES + 1) + b"}")
    assert len(payload) == wire.MAX_STATE_BYTES + 3
    assert wire.decode_state(KEY, payload, SWARM, N, TICKS).problem == "too large"

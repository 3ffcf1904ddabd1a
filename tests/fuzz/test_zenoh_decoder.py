"""The Zenoh message decoder (swarmfield.fleet.wire) never raises: any key, any bytes, any JSON.

A message either decodes to a state or record a receiver can use as it is (an agent id of the
swarm equal to the payload's, vectors of 3 finite numbers within wire.BOUND, ticks in the flight),
or comes back with one of wire.DROP_REASONS. With a run's token and its time window given, what
decodes is of that run and was sent within the window; an object naming a field twice never decodes. Failures hypothesis found are kept as explicit tests in
tests/fleet/test_wire.py.
"""

from __future__ import annotations

import json
import math

from hypothesis import given
from hypothesis import strategies as st

from swarmfield.fleet import wire

SWARM, N, TICKS, HOLD = "case1", 5, 201, 4

_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=6),
    max_leaves=20,
)
_number = st.integers(min_value=-(10**30), max_value=10**30) | st.floats(allow_nan=True, allow_infinity=True)
_vector = st.lists(_number, min_size=0, max_size=5) | _json
_ids = st.integers(min_value=-2, max_value=N + 2)
_keys = (
    st.builds(wire.state_key, st.just(SWARM), _ids)
    | st.builds(lambda j: f"swarmfield/{SWARM}/agent/{j}/state", st.text(max_size=6))
    | st.text(max_size=40)
)
_record_keys = st.builds(wire.record_key, st.just(SWARM), _ids) | st.text(max_size=40)


def _dump(obj) -> bytes:
    # allow_nan: the bytes a hostile peer can send (Python's NaN and Infinity tokens are not JSON)
    return json.dumps(obj, allow_nan=True).encode()


_states = st.fixed_dictionaries(
    {"id": _ids, "k": st.integers(min_value=-2, max_value=TICKS + 1), "t": _number, "x": _vector, "v": _vector,
     "sent": _number},
    optional={"heard": st.integers(min_value=-1, max_value=N) | _json, "extra": _json},
)  # fmt: skip
_records = st.fixed_dictionaries(
    {"id": _ids, "k": st.integers(min_value=-1, max_value=TICKS), "a": _vector,
     "x": st.lists(_vector, max_size=HOLD + 1) | _json, "v": st.lists(_vector, max_size=HOLD + 1) | _json},
    optional={"extra": _json},
)  # fmt: skip


def _finite_vector(value) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in value)
        and all(math.isfinite(float(c)) and abs(float(c)) <= wire.BOUND for c in value)
    )


def _check_state(key, got: wire.Decoded) -> None:
    assert isinstance(got, wire.Decoded)
    if got.problem is not None:
        assert got.problem in wire.DROP_REASONS and got.msg is None
        return
    msg = got.msg
    assert str(key) == wire.state_key(SWARM, got.agent) and 0 <= got.agent < N and msg["id"] == got.agent
    assert -1 <= msg["k"] < TICKS and math.isfinite(msg["sent"])
    if msg["k"] >= 0:
        assert _finite_vector(msg["x"]) and _finite_vector(msg["v"]) and math.isfinite(msg["t"])
    else:
        assert 0 <= msg["heard"] < N


def _check_record(key, got: wire.Decoded) -> None:
    assert isinstance(got, wire.Decoded)
    if got.problem is not None:
        assert got.problem in wire.DROP_REASONS and got.msg is None
        return
    msg = got.msg
    assert str(key) == wire.record_key(SWARM, got.agent) and msg["id"] == got.agent and 0 <= msg["k"] < TICKS
    assert 1 <= len(msg["x"]) == len(msg["v"]) <= HOLD
    assert all(_finite_vector(vec) for vec in [*msg["x"], *msg["v"], msg["a"]])


@given(key=_keys, payload=st.binary(max_size=300))
def test_any_bytes_on_any_key_decode_or_drop(key, payload):
    _check_state(key, wire.decode_state(key, payload, SWARM, N, TICKS))
    _check_record(key, wire.decode_record(key, payload, SWARM, N, TICKS, HOLD))


@given(key=_keys, value=_json)
def test_any_json_decodes_or_drops(key, value):
    payload = _dump(value)
    _check_state(key, wire.decode_state(key, payload, SWARM, N, TICKS))
    _check_record(key, wire.decode_record(key, payload, SWARM, N, TICKS, HOLD))


@given(key=_keys, msg=_states)
def test_near_valid_states_decode_or_drop(key, msg):
    _check_state(key, wire.decode_state(key, _dump(msg), SWARM, N, TICKS))


RUN, WITHIN = "0123456789abcdef", (1.7e9, 1.7e9 + 60.0)
_fields = st.sampled_from(["id", "k", "t", "x", "v", "sent", "heard", "run", "a"])
_values = _number | _vector | st.just(RUN) | st.integers(min_value=-1, max_value=N)


def _check_run(key, got: wire.Decoded, ticks_state: bool = True) -> None:
    if got.problem is None:
        assert got.msg["run"] == RUN
        if ticks_state:
            assert WITHIN[0] <= got.msg["sent"] <= WITHIN[1]


@given(key=_keys, msg=_states, run=st.sampled_from([RUN, "other", 7, None]), sent=_number)
def test_near_valid_states_of_a_run_decode_only_within_it(key, msg, run, sent):
    msg = {**msg, "sent": sent, **({} if run is None else {"run": run})}
    got = wire.decode_state(key, _dump(msg), SWARM, N, TICKS, run=RUN, sent_within=WITHIN)
    _check_state(key, got)
    _check_run(key, got)


@given(pairs=st.lists(st.tuples(_fields, _values), min_size=1, max_size=10))
def test_an_object_that_names_a_field_twice_never_decodes(pairs):
    text = "{" + ",".join(f"{json.dumps(name)}:{json.dumps(value, allow_nan=True)}" for name, value in pairs) + "}"
    key = wire.state_key(SWARM, 1)
    state = wire.decode_state(key, text.encode(), SWARM, N, TICKS, run=RUN, sent_within=WITHIN)
    record = wire.decode_record(wire.record_key(SWARM, 1), text.encode(), SWARM, N, TICKS, HOLD, run=RUN)
    _check_state(key, state)
    _check_run(key, state)
    _check_record(wire.record_key(SWARM, 1), record)
    _check_run(key, record, ticks_state=False)
    if len({name for name, _ in pairs}) < len(pairs):
        assert state.problem in ("duplicate key", "not JSON", "too large"), state
        assert record.problem in ("duplicate key", "not JSON", "too large"), record


@given(key=_record_keys, msg=_records)
def test_near_valid_records_decode_or_drop(key, msg):
    _check_record(key, wire.decode_record(key, _dump(msg), SWARM, N, TICKS, HOLD))

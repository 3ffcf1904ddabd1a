"""Fuzz: a simulated vehicle fed any bytes, and any well-formed MAVLink message it reads, keeps flying.

No exception escapes its link or its handlers, and its state stays finite whatever the fields hold
(NaN, infinities, float32 extremes, any integer in the field's range).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("pymavlink")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from swarmfield.mavlink.simvehicle import SimFleet  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402
from swarmfield.scenario.load import parse_scenario  # noqa: E402

ONE = {
    "name": "one",
    "duration": 600.0,
    "dt": 0.005,
    "swarm": {"positions": [[0, 0, 5]], "velocities": [[0, 0, 0]], "vehicle": {"type": "multirotor"}},
    "controller": {"law": "thesis", "k": 1.0, "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1},
                   "sample_period": 0.02},
    "targets": [{"velocity": [0, 0, 0]}],
}  # fmt: skip

floats = st.floats(width=32, allow_nan=True, allow_infinity=True)
u8, u16, u32 = st.integers(0, 255), st.integers(0, 65535), st.integers(0, 2**32 - 1)
commands = st.sampled_from([176, 400, 21, 22, 510, 511, 512, 520, 20, 0, 65535])

messages = st.one_of(
    st.builds(mavlink2.MAVLink_set_position_target_local_ned_message, u32, st.just(1), st.just(1),
              st.sampled_from([1, 7, 8, 0, 255]), u16, *[floats] * 11),
    st.builds(mavlink2.MAVLink_command_long_message, st.just(1), st.just(1), commands, u8, *[floats] * 7),
    st.builds(mavlink2.MAVLink_command_int_message, st.just(1), st.just(1), u8, commands, u8, u8, *[floats] * 4,
              st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1), floats),
    st.builds(mavlink2.MAVLink_set_mode_message, st.just(1), u8, u32),
    st.builds(mavlink2.MAVLink_param_set_message, st.just(1), st.just(1),
              st.sampled_from([b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"MIS_TAKEOFF_ALT", b"NOPE"]), floats,
              st.sampled_from([6, 9, 0, 255])),
    st.builds(mavlink2.MAVLink_param_request_read_message, st.just(1), st.just(1), st.just(b"MAV_SYS_ID"),
              st.integers(-32768, 32767)),
    st.builds(mavlink2.MAVLink_ping_message, st.integers(0, 2**64 - 1), u32, u8, u8),
)  # fmt: skip


@pytest.fixture(scope="module")
def fleet():
    fleet = SimFleet(parse_scenario(ONE), free_ports(1, kind="udp"), "px4")
    yield fleet
    fleet.close()


@given(data=st.binary(max_size=400))
def test_any_bytes_parse_to_messages_or_to_nothing(fleet, data):
    out = fleet.vehicles[0].link._parse(data)
    assert all(hasattr(m, "get_type") for m in out)


@given(sequence=st.lists(messages, min_size=1, max_size=6))
def test_any_well_formed_message_leaves_the_vehicle_flying_and_finite(fleet, sequence):
    veh = fleet.vehicles[0]
    sender = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    for msg in sequence:
        wire = msg.pack(sender)  # through the wire: float32 fields, as a client sends them
        for parsed in veh.link._parse(bytes(wire)):
            fleet._handle(veh, parsed)
    fleet._advance()
    assert np.isfinite(fleet.y).all()
    assert all(np.isfinite(p[0]) for p in veh.params.values())


def test_an_interval_beyond_an_int32_of_microseconds_is_denied_and_the_interval_still_reads(fleet):
    """Found by the fuzzer: 3e38 us was accepted, and MESSAGE_INTERVAL then could not be packed."""
    veh = fleet.vehicles[0]
    assert veh.streams.set(30, 3e38, fleet.tick_msgid, False) == 2
    assert veh.streams.set(30, 2**31, fleet.tick_msgid, False) == 2
    msg = mavlink2.MAVLink_command_long_message(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0)
    fleet._handle(veh, msg)  # packs MESSAGE_INTERVAL: no error
    assert veh.streams.get_us(30, fleet.tick_msgid, fleet.period) == 50000


@pytest.mark.parametrize("msgid", [65536.0, -1.0, 30.5, 2.0**24])
def test_a_message_id_a_message_interval_cannot_name_is_refused_not_packed(fleet, msgid, monkeypatch):
    """Found by the fuzzer: GET_MESSAGE_INTERVAL for id 65536 raised packing MESSAGE_INTERVAL (a uint16 id)."""
    veh = fleet.vehicles[0]
    acks = []
    monkeypatch.setattr(fleet, "_ack", lambda _veh, _msg, command, result: acks.append((command, result)))
    for command in (510, 511, 512):
        fleet._handle(veh, mavlink2.MAVLink_command_long_message(1, 1, command, 0, msgid, 0, 0, 0, 0, 0, 0))
    # DENIED (2) for what is no message id; an id beyond MESSAGE_INTERVAL's uint16 UNSUPPORTED (3)
    expected = [2, 2, 2] if msgid != 65536.0 else [3, 3, 3]
    assert acks == list(zip((510, 511, 512), expected))

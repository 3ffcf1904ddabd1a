"""The bridge's per-link reader fed hostile bytes: it never raises, keeps within its budgets, counts what it drops."""

from __future__ import annotations

import os
import struct

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

pytest.importorskip("pymavlink")
os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as dialect  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

from swarmfield.mavlink.bridge_state import check_telemetry  # noqa: E402
from swarmfield.mavlink.reader import BACKLOG, FRAME_BUDGET, READ_BUDGET, LinkReader, safe_json  # noqa: E402


class _Sink:
    def write(self, _buf):
        pass


_SRC = dialect.MAVLink(_Sink(), 5, 1)


def _reader(chunks):
    mav = dialect.MAVLink(None)
    mav.robust_parsing = True
    queue = list(chunks)
    return LinkReader(mav, lambda: queue.pop(0) if queue else b"")


def _frame(msg) -> bytes:
    return msg.pack(_SRC)


def _unknown(msg_id: int, payload: bytes) -> bytes:
    """A MAVLink 2 frame, CRC right, of a message id the dialect does not know."""
    hdr = bytes([len(payload), 0, 0, 0, 5, 1]) + struct.pack("<I", msg_id)[:3]
    crc = x25crc(hdr + payload)
    return b"\xfd" + hdr + payload + struct.pack("<H", crc.crc)


def _drain(reader, ticks=200):
    kept = []
    for _ in range(ticks):
        got = reader.pump()
        assert len(got) <= FRAME_BUDGET
        kept += got
    return kept


def _telemetry(x, v):
    return _frame(dialect.MAVLink_local_position_ned_message(0, *x, *v))


NAN, INF = float("nan"), float("inf")
finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=32)


@given(st.lists(st.binary(max_size=2048), max_size=12))
@example([b"\xfd" * 300])  # start markers only
@example([_unknown(0x3FFF, bytes(9))])  # a valid frame of an unknown id (once a traceback in the log)
@example([_telemetry((0, 0, 0), (0, 0, 0))[:-3]])  # truncated
@example([bytes(70000)])  # larger than the backlog, in one read
def test_random_bytes_never_raise_and_are_counted(chunks):
    reader = _reader(chunks)
    kept = _drain(reader)
    counts = reader.counts()
    assert counts["bytes"] == sum(len(c) for c in chunks)
    assert reader.mav.buf_len() <= BACKLOG
    for msg in kept:  # what is kept is the dialect's, and its log line is JSON
        assert not msg.get_type().startswith("UNKNOWN_") and msg.get_type() != "BAD_DATA"
        safe_json(msg.to_dict())


@given(st.integers(0, 2**24 - 1), st.binary(max_size=255))
def test_frames_of_any_id_are_kept_or_counted_never_raised(msg_id, payload):
    reader = _reader([_unknown(msg_id, payload)])
    kept = _drain(reader, 5)
    dropped = sum(reader.counts()["dropped"].values())
    assert len(kept) + dropped >= 1  # the frame went somewhere, and was said to


@given(st.tuples(finite_or_not, finite_or_not, finite_or_not), st.tuples(finite_or_not, finite_or_not, finite_or_not))
@example((NAN, 0.0, 0.0), (0.0, 0.0, 0.0))
@example((0.0, 0.0, 0.0), (INF, 0.0, 0.0))
@example((3e38, 0.0, 0.0), (0.0, 0.0, 0.0))
def test_hostile_field_values_decode_and_are_judged(x, v):
    reader = _reader([_telemetry(x, v)])
    (msg,) = _drain(reader, 2)
    safe_json(msg.to_dict())
    why = check_telemetry((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
    ok = all(abs(c) <= 1e6 for c in (msg.x, msg.y, msg.z)) and all(abs(c) <= 1e3 for c in (msg.vx, msg.vy, msg.vz))
    assert (why is None) == ok  # NaN compares false: not ok, and a fault


def test_a_flood_is_taken_a_budget_at_a_time():
    """10^4 valid frames waiting: each tick takes at most the budget; the rest stays queued, counted."""
    datagram = _telemetry((1, 2, 3), (0, 0, 0)) * 20  # 20 frames a datagram
    reader = _reader([datagram] * 500)
    per_tick = [len(reader.pump()) for _ in range(10)]
    assert max(per_tick) <= FRAME_BUDGET and min(per_tick) == FRAME_BUDGET
    assert reader.counts()["ticks_over_budget"] == 10
    assert reader.counts()["bytes"] <= 10 * READ_BUDGET * len(datagram)


def test_the_log_of_an_unknown_frame_is_json():
    """Regression: an unknown id's ``data`` (bytes) once made json.dumps raise in the flight loop."""
    mav = dialect.MAVLink(None)
    mav.robust_parsing = True
    (msg,) = mav.parse_buffer(_unknown(0x3FFF, bytes(9)))
    text = safe_json(msg.to_dict())
    assert bytes(9).hex() in text or "fd09" in text
    assert safe_json({"x": NAN, "y": INF, "b": b"\x00\xff"}) == '{"x": "nan", "y": "inf", "b": "00ff"}'

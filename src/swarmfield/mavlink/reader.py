"""One link's reading, bounded: whatever arrives on it, the bridge's control loop keeps its period.

A vehicle, or anything on its link, can send any bytes: garbage, truncated or oversized frames,
frames of messages the dialect does not know, or valid frames far faster than any autopilot
streams them. :class:`LinkReader` takes from its link at most :data:`READ_BUDGET` reads and
:data:`FRAME_BUDGET` frames per control tick, and holds at most :data:`BACKLOG` bytes not yet
decoded; what is over is left to the operating system's socket buffer (whose overflow the kernel
drops) or discarded, and counted. Decoding never raises: a parser error discards the backlog and
counts it. What is kept is the messages the bridge reads (the dialect's, not ``BAD_DATA``, not
unknown ids), each with its raw frame for the log.

The budgets bound the work of one tick: decoding costs about 20 us a frame in pymavlink, so
:data:`FRAME_BUDGET` frames on each of a handful of links stay well inside a 20 ms period, while
a vehicle streams a few frames a tick.
"""

from __future__ import annotations

import json
import math
from collections import Counter

__all__ = ["LinkReader", "READ_BUDGET", "FRAME_BUDGET", "FOREIGN_READS", "BACKLOG", "safe_json", "DROPS"]

#: Reads (datagrams, or chunks of a stream) from one link per control tick.
READ_BUDGET = 16

#: Frames (and undecodable stretches) decoded from one link per control tick.
FRAME_BUDGET = 64

#: Undecoded bytes held for one link; a read that would exceed it discards the backlog first.
BACKLOG = 16384

#: Datagrams a link drops unread (from a foreign address) per control tick, besides the read budget:
#: a drop costs no decoding, and a flood of them must not keep the vehicle's own datagrams waiting
#: (what is over stays in the socket buffer, which the kernel bounds).
FOREIGN_READS = 1024

#: What a reader counts as dropped, by reason.
DROPS = ("bad_data", "unknown", "unparseable", "unreadable", "backlog", "read_error")


def _plain(value):
    """A log field as JSON takes it: bytes as hex, arrays and numpy scalars as lists and numbers."""
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value).hex()
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return str(value)


def safe_json(fields: dict) -> str:
    """``fields`` as one JSON text, whatever they hold (bytes as hex, non-finite floats as strings).

    The log must not fail on a message's content: every value that JSON cannot hold becomes a
    string, so a hostile field ends up in the log as data, never as an exception in the loop.
    """

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return repr(v)  # 'nan', 'inf': strict JSON has no such numbers
        if isinstance(v, (str, int, float, bool)) or v is None:
            return v
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return clean(_plain(v))

    try:
        return json.dumps(clean(fields), allow_nan=False)
    except (TypeError, ValueError, RecursionError):  # pragma: no cover - clean() leaves nothing JSON refuses
        return json.dumps({"unloggable": repr(fields)[:200]})


class LinkReader:
    """The bounded reader of one link (module docstring).

    Parameters
    ----------
    mav : the link's pymavlink parser (``conn.mav``): it decodes and keeps partial frames.
    recv : a function returning the next bytes from the link, ``b""`` when none are waiting, or None
        for a datagram it dropped unread (:class:`~swarmfield.mavlink.bridge_links.PeerLock`: from a
        foreign address); such drops take :data:`FOREIGN_READS` of a tick, not its read budget.
    read_budget, frame_budget, backlog : the bounds of the module docstring.
    source : a function returning the address the frame being decoded came from, set on each
        message kept as ``source_address`` (None: not set).
    """

    def __init__(
        self,
        mav,
        recv,
        read_budget: int = READ_BUDGET,
        frame_budget: int = FRAME_BUDGET,
        backlog: int = BACKLOG,
        source=None,
    ):
        self.mav = mav
        self.recv = recv
        self.source = source
        self.read_budget = int(read_budget)
        self.frame_budget = int(frame_budget)
        self.backlog = int(backlog)
        self.dropped: Counter = Counter()
        self.frames = 0  # frames decoded and kept, over the flight
        self.bytes_in = 0
        self.over_budget = 0  # ticks whose budget ran out with more waiting

    def _discard(self, reason: str) -> None:
        self.dropped[reason] += 1
        # pymavlink keeps undecoded bytes in buf[buf_index:]; an empty one starts a fresh frame
        self.mav.buf = bytearray()
        self.mav.buf_index = 0

    def _parse(self, data: bytes):
        try:
            return self.mav.parse_char(data)
        except Exception:  # noqa: BLE001 - a parser error is the sender's, never the loop's
            self._discard("unparseable")
            return None

    def _read(self) -> bytes | None:
        try:
            data = self.recv()
        except Exception:  # noqa: BLE001 - a link that errors is read again next tick
            self.dropped["read_error"] += 1
            return b""
        if data is None:
            return None
        return bytes(data) if data else b""

    def pump(self) -> list:
        """This tick's messages from the link, within the budgets; every drop counted."""
        out = []
        reads = frames = foreign = 0
        while frames < self.frame_budget:
            msg = self._parse(b"") if self.mav.buf_len() else None
            if msg is None:
                if reads >= self.read_budget:
                    break
                data = self._read()
                if data is None:  # dropped unread by the link: its own budget, not the vehicle's reads
                    foreign += 1
                    if foreign >= FOREIGN_READS:
                        break
                    continue
                reads += 1
                if not data:
                    return out
                self.bytes_in += len(data)
                if self.mav.buf_len() + len(data) > self.backlog:
                    self._discard("backlog")
                    data = data[-self.backlog :]
                msg = self._parse(data)
                if msg is None:
                    continue
            frames += 1
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.dropped["bad_data"] += 1
            elif kind.startswith("UNKNOWN_"):
                self.dropped["unknown"] += 1
            else:
                self.frames += 1
                if self.source is not None:
                    msg.source_address = self.source()
                out.append(msg)
        self.over_budget += 1
        return out

    def counts(self) -> dict:
        """Frames kept, bytes read, ticks over budget and drops by reason (for the report)."""
        return {
            "frames": self.frames,
            "bytes": self.bytes_in,
            "ticks_over_budget": self.over_budget,
            "dropped": {k: int(self.dropped.get(k, 0)) for k in DROPS},
        }

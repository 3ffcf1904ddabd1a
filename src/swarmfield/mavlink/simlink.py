"""A simulated vehicle's UDP link: one socket, MAVLink 2, robust to any bytes (``swarmfield sim-vehicle``).

Like an autopilot's UDP port it listens on one address and answers whoever speaks MAVLink to it:
an address becomes a peer (and is sent the telemetry) only once a valid frame has come from it, so
that a burst of garbage from elsewhere cannot take the vehicle's telemetry away from its ground
station. The peer table is bounded (:data:`MAX_PEERS`) and cannot be churned: a new address takes
a free place, or the place of a peer silent for :data:`PEER_STALE` s, and is otherwise not added
(counted); the peer that commands the vehicle (the last to send it a command, a mode or a setpoint)
is never evicted. A flood of valid frames from many addresses therefore cannot take the telemetry
away from the ground station that flies the vehicle, nor from any other peer that still speaks.
Each datagram is parsed on its own (MAVLink over UDP puts whole frames in a datagram): a
truncated frame cannot swallow the frames of the next one. Each poll reads a bounded number of
datagrams, so a flood delays nothing but itself. Datagrams with no valid frame are counted.

The port is bound exclusively: a second simulated vehicle on a port in use is refused (one line,
exit 2) instead of sharing it.

With a signing key (``--signing-key``, :mod:`swarmfield.mavlink.signing`) every frame sent is
signed and a frame unsigned or badly signed is dropped (a datagram of such frames counts as
garbage): only a ground station holding the key commands the vehicle or becomes its peer.
"""

from __future__ import annotations

import socket
import time

from swarmfield.errors import ScenarioError
from swarmfield.mavlink.signing import sign_link

__all__ = ["VehicleLink", "READ_BUDGET", "MAX_PEERS", "PEER_STALE", "COMMANDS"]

#: Datagrams read per poll, at most.
READ_BUDGET = 256

#: Peers kept.
MAX_PEERS = 8

#: A peer silent this long (wall s) may give its place to a new address.
PEER_STALE = 3.0

#: The messages that make their sender the vehicle's commander (never evicted).
COMMANDS = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED"})


class VehicleLink:
    """One vehicle's link on ``host:port``; its ``mav`` sends (pymavlink's MAVLink 2 ``common``) to every peer."""

    def __init__(self, port: int, system_id: int, host: str = "127.0.0.1", signing_key: bytes | None = None):
        from pymavlink.dialects.v20 import common as mavlink2  # lazy: the mavlink extra

        self._mavlink = mavlink2
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise ScenarioError("--port", f"{host}:{port} is in use ({e.strerror}): choose another --port") from None
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(self, srcSystem=system_id, srcComponent=1)
        # One parser for every datagram (its buffer emptied before each): signing keeps per-stream
        # timestamps across datagrams, which is what refuses a replayed frame.
        self._rx = mavlink2.MAVLink(None)
        self._rx.robust_parsing = True
        self.signing_key = signing_key
        # As PX4 with MAV_PROTO_VER 0, its default: MAVLink 1 out until a MAVLink 2 frame comes in,
        # then MAVLink 2 for good (PX4-Autopilot src/modules/mavlink/mavlink_receiver.cpp, "check if
        # we received version 2 and request a switch"; Mavlink::set_proto_version in mavlink_main.cpp).
        # A signed link is MAVLink 2 only: a MAVLink 1 frame cannot carry a signature.
        self.v2 = signing_key is not None
        send = self.mav.send

        def send_as_peer_speaks(msg, force_mavlink1: bool = False) -> None:
            if not self.v2 and msg.id > 255:
                return  # a MAVLink 2 message (ODOMETRY) has no MAVLink 1 form: not sent, as PX4 does
            send(msg, force_mavlink1=force_mavlink1 or not self.v2)

        self.mav.send = send_as_peer_speaks
        if signing_key is not None:
            sign_link(self.mav, signing_key)
            sign_link(self._rx, signing_key)
        self.peers: dict[tuple, float] = {}
        self.commander: tuple | None = None  # the address that last commanded the vehicle
        self.peers_refused = 0  # frames from new addresses the full table had no place for
        self.garbage = 0  # datagrams with no valid frame
        self.received = 0  # valid frames

    def write(self, buf: bytes) -> None:
        """pymavlink's output: the frame to every peer (a peer that has gone away is no error)."""
        for addr in list(self.peers):
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass

    def poll(self, budget: int = READ_BUDGET) -> list:
        """The valid messages of up to ``budget`` waiting datagrams."""
        out = []
        for _ in range(budget):
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:  # an ICMP error from an earlier send (port unreachable): not data
                continue
            msgs = self._parse(data)
            if not msgs:
                self.garbage += 1
                continue
            self.received += len(msgs)
            if not self.v2 and any(m.get_msgbuf()[:1] == b"\xfd" for m in msgs):
                self.v2 = True  # the peer speaks MAVLink 2: so does the vehicle from now on
            self._peer(addr, any(m.get_type() in COMMANDS for m in msgs))
            out.extend(msgs)
        return out

    def _peer(self, addr: tuple, commands: bool) -> None:
        """Keep ``addr`` as a peer if there is a place for it (module docstring)."""
        now = time.monotonic()
        if addr not in self.peers and len(self.peers) >= MAX_PEERS:
            evictable = [a for a in self.peers if a != self.commander and now - self.peers[a] > PEER_STALE]
            if not evictable:
                self.peers_refused += 1
                return  # its frames are read; it is not sent the telemetry
            del self.peers[min(evictable, key=self.peers.get)]
        self.peers[addr] = now
        if commands:
            self.commander = addr

    def _parse(self, data: bytes) -> list:
        parser = self._rx
        parser.buf = bytearray()
        parser.buf_index = 0
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - any bytes at all may arrive; none may stop the vehicle
            return []
        return [m for m in msgs if not (m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN"))]

    def close(self) -> None:
        self.sock.close()

"""The links of ``swarmfield fly``: their addresses, opening them, finding each vehicle on them, sending."""

from __future__ import annotations

import contextlib
import errno
import io
import re
import socket
import time

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.mavlink.bridge_state import GCS_COMPID, GCS_SYSID, FlownVehicle
from swarmfield.mavlink.protocol import AUTOPILOTS, VELOCITY_ACCELERATION, VELOCITY_ONLY, connection, to_ned
from swarmfield.mavlink.reader import LinkReader
from swarmfield.mavlink.signing import sign_link, signing_counts

__all__ = ["Links", "PeerLock", "DestinationLock", "parse_link", "PEERS_BEFORE_LOCK", "VET_WINDOW", "AUTOPILOT_WINDOW"]

#: A ``udpin`` link listens this long (s) after its vehicles' first HEARTBEATs before anything is
#: sent: a second address heartbeating as one of its system ids in that time makes the link
#: ambiguous (an impostor, or two vehicles with one id), refused. Longer than the 1 s between an
#: autopilot's heartbeats, so a vehicle that answers is heard at least once.
VET_WINDOW = 1.5

#: Without ``--sysid`` every link listens this long (s) after the first autopilot HEARTBEAT heard at
#: connect, before anything is sent: a link on which autopilots of two system ids answer is
#: ambiguous (which vehicle is its agent?), refused. Two and a half of an autopilot's 1 s heartbeat
#: periods: a second autopilot whose frames are a little late (a router still opening its other
#: link) heartbeats at least once in it, as a ground station waits before it lists the vehicles.
AUTOPILOT_WINDOW = 2.5

_LINK = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):([A-Za-z0-9_.\-]+):(\d{1,5})$")


def parse_link(text: str) -> str:
    """A link address as pymavlink takes it (``udpout:127.0.0.1:14540``, ``tcp:host:5760``, ...)."""
    m = _LINK.match(text.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError("--link", f"{text!r} does not parse: expected udpin|udpout|udp|tcp|tcpin:HOST:PORT")
    return text.strip()


def _endpoint(conn, address: str):
    """Where a link's frames go (a resolved address), or its address as given where it has none."""
    where = None if getattr(conn, "udp_server", True) else getattr(conn, "destination_addr", None)
    if where:
        try:
            return ("udpout", socket.gethostbyname(where[0]), int(where[1]))
        except OSError:
            return ("udpout", *where)
    try:
        return ("stream", tuple(conn.port.getpeername()))
    except (AttributeError, OSError, TypeError):
        return ("given", address)


#: A ``udpin`` link, before it is locked, answers at most this many addresses (the latest to send,
#: each for at most :data:`PEER_MEMORY` s): pymavlink's own set of them grows without bound.
PEERS_BEFORE_LOCK = 8
PEER_MEMORY = 5.0  # s


class PeerLock:
    """Who a ``udpin`` link listens to and sends to: until locked, the latest addresses that sent it a
    datagram; once every agent on it is locked (:meth:`lock`, at its vehicle's first autopilot
    HEARTBEAT), only its vehicles' addresses. A datagram from any other address is dropped unread
    and counted (``foreign``).

    It reads the link's socket itself (``recv``, for :class:`~swarmfield.mavlink.reader.LinkReader`)
    and replaces the connection's ``write``: pymavlink's udpin sends every frame to every address
    that ever sent it one, which never expires with its default timeout.
    """

    def __init__(self, conn, agents: int):
        self.conn = conn
        self.agents = agents  # agents on this link: it is locked once each has its address
        self.peers: dict[int, tuple] = {}  # system id -> address
        self.recent: dict[tuple, float] = {}  # before the lock: address -> wall time it last sent
        self.source: tuple | None = None  # the address of the datagram being decoded
        self.foreign = 0  # datagrams dropped: from an address that is none of the link's vehicles
        self.foreign_from: tuple | None = None  # the first such address
        self.vetting = True  # while connecting: foreign datagrams are read for heartbeats (see contend)
        self.contenders: dict[int, tuple] = {}  # system id -> a second address heartbeating as it
        conn.write = self.write

    def contend(self, sysid: int, address: tuple | None) -> None:
        """An autopilot HEARTBEAT as ``sysid`` from ``address``: a second address is a contender."""
        mine = self.peers.get(sysid)
        if address is not None and mine is not None and address != mine:
            self.contenders.setdefault(sysid, address)

    def _vet(self, data: bytes, address: tuple) -> None:
        """While connecting, a foreign datagram's autopilot HEARTBEATs (a rival of a locked vehicle?)."""
        from pymavlink.dialects.v20 import common  # lazy: the mavlink extra

        parser = common.MAVLink(None)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - any bytes may arrive; they only fail to be a heartbeat
            return
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and m.autopilot != 8 and m.type != 6:
                self.contend(m.get_srcSystem(), address)

    @property
    def locked(self) -> bool:
        return len(self.peers) >= self.agents

    def lock(self, sysid: int, address: tuple | None) -> None:
        """System ``sysid``'s vehicle speaks from ``address`` (its first autopilot HEARTBEAT's)."""
        if address is not None:
            self.peers.setdefault(sysid, address)
            if self.locked:
                self.recent.clear()

    def recv(self):
        """The next datagram's bytes; ``b""`` when none waits; None for one dropped (a foreign address)."""
        got = _read_datagram(self.conn.port)
        if got is None:
            return b""
        data, address = got
        if self.locked and address not in self.peers.values():
            self.foreign += 1
            if self.foreign_from is None:
                self.foreign_from = address
            if self.vetting:
                self._vet(data, address)
            return None
        if not self.locked:
            self.recent[address] = time.monotonic()
            if len(self.recent) > PEERS_BEFORE_LOCK:
                del self.recent[min(self.recent, key=self.recent.get)]
        if address != self.source and self.conn.mav.buf_len():
            # A frame is never spliced from two senders' datagrams: what the last one left undecoded goes.
            self.conn.mav.buf = bytearray()
            self.conn.mav.buf_index = 0
        self.source = address
        return data

    def write(self, buf) -> None:
        if self.locked:
            targets = list(self.peers.values())
        else:
            now = time.monotonic()
            targets = list(self.peers.values()) + [a for a, t in self.recent.items() if now - t <= PEER_MEMORY]
        for address in dict.fromkeys(targets):
            try:
                self.conn.port.sendto(buf, address)
            except OSError:  # noqa: PERF203 - as pymavlink: a send that fails is the link's loss, found later
                pass

    def counts(self) -> dict:
        """For the report: the address it is locked to and the datagrams dropped."""
        return {
            "locked_to": [f"{h}:{p}" for h, p in self.peers.values()],
            "foreign_datagrams": self.foreign,
        }


class DestinationLock:
    """A ``udpout`` link reads only what its vehicle sends: datagrams from the address it sends to.

    pymavlink's udpout socket takes a datagram from anyone who reaches its local port; a frame
    from elsewhere (a forged HEARTBEAT, a state) would be read as the vehicle's. Here any datagram
    whose source is not the destination (resolved once, when the link opens) is dropped unread and
    counted (``foreign``), as :class:`PeerLock` does for ``udpin``.
    """

    locked = True
    vetting = False

    def __init__(self, conn):
        self.conn = conn
        host, port = conn.destination_addr
        try:
            host = socket.gethostbyname(host)
        except OSError:
            pass
        self.peer = (host, int(port))
        self.peers = {0: self.peer}
        self.contenders: dict[int, tuple] = {}
        self.foreign = 0
        self.foreign_from: tuple | None = None
        self.source = self.peer

    def lock(self, sysid: int, address: tuple | None) -> None:
        pass  # locked from the start

    def contend(self, sysid: int, address: tuple | None) -> None:
        pass  # nothing but the vehicle's address is read

    def recv(self):
        got = _read_datagram(self.conn.port)
        if got is None:
            return b""
        data, address = got
        if (address[0], int(address[1])) != self.peer:
            self.foreign += 1
            if self.foreign_from is None:
                self.foreign_from = address
            return None
        return data

    def counts(self) -> dict:
        return {"locked_to": [f"{self.peer[0]}:{self.peer[1]}"], "foreign_datagrams": self.foreign}


def _read_datagram(port: socket.socket):
    """``(bytes, address)`` of the next datagram on ``port``, or None when none waits (a refused
    send's ICMP, which a UDP socket reports on its next read, is none either)."""
    try:
        return port.recvfrom(65535)
    except OSError as err:
        if err.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
            return None
        raise


def _is_udpout(conn) -> bool:
    return (
        not getattr(conn, "udp_server", True)
        and not getattr(conn, "broadcast", False)
        and isinstance(getattr(conn, "port", None), socket.socket)
        and getattr(conn, "destination_addr", None) is not None
    )


def _is_udpin(conn) -> bool:
    return bool(getattr(conn, "udp_server", False)) and isinstance(getattr(conn, "port", None), socket.socket)


class Links:
    """The bridge's links (a part of :class:`~swarmfield.mavlink.bridge.Bridge`): open, find, send."""

    def _send(self, agent: FlownVehicle | None, link: int, kind: str, **fields) -> None:
        conn = self.conns[link]
        try:
            getattr(conn.mav, f"{kind.lower()}_send")(**fields)
        except OSError as err:  # a stream link that broke: logged, the loop goes on (the link will be lost)
            fields = {**fields, "send_error": str(err)}
        self.log.add(
            "sent", None if agent is None else agent.index, None if agent is None else agent.sysid, kind, fields
        )

    def _heartbeat_all(self) -> None:
        for link in range(len(self.conns)):
            # MAV_TYPE_GCS = 6, MAV_AUTOPILOT_INVALID = 8, MAV_STATE_ACTIVE = 4
            self._send(None, link, "HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)

    def connect(self) -> None:
        """Open the links and wait for every vehicle's heartbeat; one clear error where one is missing."""
        self.warm()
        for address in self.links:
            try:
                # pymavlink prints its retries ("Connection refused sleeping") on stdout: the one
                # line that matters is this command's, below
                with contextlib.redirect_stdout(io.StringIO()):
                    conn = connection(address, "ardupilotmega", source_system=GCS_SYSID, source_component=GCS_COMPID)
            except OSError as err:
                raise ScenarioError("--link", f"{address}: cannot open ({err.strerror or err})") from None
            self.conns.append(conn)
            if self.signing_key is not None:
                sign_link(conn.mav, self.signing_key)
            if _is_udpin(conn):
                lock = PeerLock(conn, sum(a.link == len(self.conns) - 1 for a in self.agents))
                self.locks.append(lock)
                self.readers.append(LinkReader(conn.mav, lock.recv, source=lambda lock=lock: lock.source))
            elif _is_udpout(conn):
                lock = DestinationLock(conn)
                self.locks.append(lock)
                self.readers.append(LinkReader(conn.mav, lock.recv, source=lambda lock=lock: lock.source))
            else:
                self.locks.append(None)
                self.readers.append(LinkReader(conn.mav, conn.recv))
        deadline = time.monotonic() + self.heartbeat_timeout
        first_beat = None  # wall time the first autopilot HEARTBEAT was heard (within a round)
        while time.monotonic() < deadline:
            self._check_stop()
            self._heartbeat_all()
            t_end = time.monotonic() + 0.2
            while time.monotonic() < t_end:
                self._receive()
                if first_beat is None and self._autopilots:
                    first_beat = time.monotonic()
                time.sleep(0.005)
            if all(a.beat for a in self.agents):
                break
        if all(a.beat for a in self.agents) and not self.sysids_given and first_beat is not None:
            listen_end = first_beat + AUTOPILOT_WINDOW  # does a second autopilot answer on any link?
            while time.monotonic() < listen_end and not self._ambiguous():
                self._check_stop()
                self._heartbeat_all()
                t_end = min(listen_end, time.monotonic() + 0.2)
                while time.monotonic() < t_end and not self._ambiguous():
                    self._receive()
                    time.sleep(0.005)
        if all(a.beat for a in self.agents) and any(lock is not None and lock.vetting for lock in self.locks):
            vet_end = time.monotonic() + VET_WINDOW  # is any vehicle's system id answered from two addresses?
            while time.monotonic() < vet_end and not self._contended():
                self._check_stop()
                self._heartbeat_all()
                t_end = min(vet_end, time.monotonic() + 0.2)
                while time.monotonic() < t_end:
                    self._receive()
                    time.sleep(0.005)
        for lock in self.locks:
            if lock is not None:
                lock.vetting = False
        for link, lock in enumerate(self.locks):
            for sysid, rival in sorted((lock.contenders if lock is not None else {}).items()):
                mine = lock.peers.get(sysid)
                raise ScenarioError(
                    "--link", f"{self.links[link]}: two addresses heartbeat as system {sysid} "
                    f"({mine[0]}:{mine[1]} and {rival[0]}:{rival[1]}): an impostor or two vehicles with one id; "
                    "nothing was sent",
                )  # fmt: skip
        for a in self.agents:
            if not a.beat:
                where = self.links[a.link] + ("" if a.sysid is None else f" (system {a.sysid})")
                heard = sorted(self._heard.get(a.link, ()))
                if heard == [0]:
                    raise ScenarioError(
                        "--link", f"{where}: the vehicle answers as system id 0 (the broadcast id): refused"
                    )
                if heard == [255]:
                    raise ScenarioError(
                        "--link", f"{where}: the vehicle answers as system id 255 (the bridge's own GCS id): refused"
                    )
                if heard and a.sysid is not None:
                    raise ScenarioError("--sysid", f"{where}: no vehicle with that system id (heard: {heard})")
                if heard:  # no --sysid: something answered, but no autopilot
                    raise ScenarioError(
                        "--link", f"{where}: no autopilot HEARTBEAT within {self.heartbeat_timeout:g} s (heard "
                        f"system id(s) {heard}, none of them an autopilot's)",
                    )  # fmt: skip
                signed = signing_counts(self.conns[a.link].mav)
                if signed is not None and (signed["unsigned"] or signed["bad_signature"]):
                    raise ScenarioError(
                        "--signing-key", f"{where}: no signed heartbeat within {self.heartbeat_timeout:g} s "
                        f"({signed['unsigned']} unsigned and {signed['bad_signature']} badly signed frames "
                        "dropped: does the vehicle sign with this key?)",
                    )  # fmt: skip
                why = (
                    "unreachable, or it signs with another key than --signing-key"
                    if self.signing_key
                    else "unreachable?"
                )
                raise ScenarioError("--link", f"{where}: no heartbeat within {self.heartbeat_timeout:g} s ({why})")
        for link in range(len(self.links)) if not self.sysids_given else ():
            many = sorted(self._autopilots.get(link, ()))
            if len(many) > 1:  # its agent would fly whichever spoke first: which one is meant?
                raise ScenarioError(
                    "--sysid", f"{self.links[link]}: autopilots with system ids {many} answer on this link: "
                    "give --sysid to say which vehicle " + ("the agent is" if self.n == 1 else "each agent is"),
                )  # fmt: skip
        seen: dict[tuple, int] = {}
        for a in self.agents:  # two spellings of one address (localhost, 127.0.0.1): one vehicle
            key = (_endpoint(self.conns[a.link], self.links[a.link]), a.sysid)
            if key in seen:
                raise ScenarioError(
                    "--link",
                    f"agents {seen[key]} and {a.index} are one vehicle ({self.links[a.link]}, system {a.sysid}): "
                    "one vehicle per agent",
                )
            seen[key] = a.index
        ids: dict[int, FlownVehicle] = {}
        for a in self.agents:  # one system id, two links: one vehicle reached twice, or two with one id
            other = ids.setdefault(a.sysid, a)
            if other is not a:
                raise ScenarioError(
                    "--link", f"agents {other.index} and {a.index} both answer as system {a.sysid} "
                    f"({self.links[other.link]} and {self.links[a.link]}): one vehicle per agent, each with "
                    "its own system id",
                )  # fmt: skip
        for a in self.agents:
            kind = self.autopilot if self.autopilot != "auto" else a.autopilot
            if kind not in AUTOPILOTS:
                raise ScenarioError("--autopilot", f"agent {a.index}: the vehicle's autopilot is not PX4 or ArduPilot")
            a.autopilot = kind

    def _ambiguous(self) -> bool:
        """Without ``--sysid``: whether autopilots of two system ids answer on one link."""
        return any(len(ids) > 1 for ids in self._autopilots.values())

    def _contended(self) -> bool:
        return any(lock is not None and lock.contenders for lock in self.locks)

    def _stream(
        self, setpoints: np.ndarray, stamp_ms: int, agents, acceleration: np.ndarray | None = None, feeds=None
    ) -> None:
        """The velocity setpoints (N, 3) to ``agents``, with ``acceleration`` (N, 3) as feed-forward if
        given, to the agents ``feeds`` (N,) marks (default: all)."""
        v = to_ned(setpoints, None)
        acc = np.zeros_like(v) if acceleration is None else to_ned(acceleration, None)
        for a in agents:
            fed = acceleration is not None and (feeds is None or bool(feeds[a.index]))
            self._send(
                a,
                a.link,
                "SET_POSITION_TARGET_LOCAL_NED",
                time_boot_ms=stamp_ms,
                target_system=a.sysid,
                target_component=a.compid or 1,
                coordinate_frame=1,  # MAV_FRAME_LOCAL_NED
                type_mask=VELOCITY_ACCELERATION if fed else VELOCITY_ONLY,
                x=0.0,
                y=0.0,
                z=0.0,
                vx=float(v[a.index, 0]),
                vy=float(v[a.index, 1]),
                vz=float(v[a.index, 2]),
                afx=float(acc[a.index, 0]) if fed else 0.0,
                afy=float(acc[a.index, 1]) if fed else 0.0,
                afz=float(acc[a.index, 2]) if fed else 0.0,
                yaw=0.0,
                yaw_rate=0.0,
            )

    def close(self) -> None:
        for conn in self.conns:
            try:
                conn.close()
            except OSError:
                pass

"""A hostile link for the bridge's tests: a UDP relay between ``fly`` and one ``sim-vehicle`` vehicle.

``python hostile_link.py LISTEN VEHICLE MODE AT OUT`` listens on 127.0.0.1:LISTEN for the bridge,
forwards both ways to the vehicle on 127.0.0.1:VEHICLE, and once the vehicle's telemetry is
stamped AT seconds or later it turns hostile (MODE):

- ``garbage``: a burst towards the bridge of random datagrams, truncated and oversized frames,
  valid frames of unknown message ids, and one 65,000-byte datagram; then it relays faithfully;
- ``nan``: every LOCAL_POSITION_NED from then on carries a NaN position (a broken estimator);
- ``flood``: 10^5 valid copies of the vehicle's telemetry stamped AT, from the vehicle's address,
  as fast as it can send them, beside the faithful relay, once the vehicle is STALE_MS past AT.

It writes what it did to OUT (JSON) when the bridge has been silent for 3 s, or after 120 s.
"""

from __future__ import annotations

import json
import os
import random
import select
import socket
import struct
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as dialect  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402


class _Sink:
    def write(self, _buf):
        pass


def _unknown(msg_id: int, payload: bytes, sysid: int) -> bytes:
    hdr = bytes([len(payload), 0, 0, 0, sysid, 1]) + struct.pack("<I", msg_id)[:3]
    return b"\xfd" + hdr + payload + struct.pack("<H", x25crc(hdr + payload).crc)


#: The flood replays the frame stamped AT, starting once the vehicle's own telemetry is this far past it
#: (forwarded first): every copy is then stamped further back than the bridge's step-back tolerance
#: (0.25 s), however the copies and the vehicle's frames interleave in the socket's buffer.
STALE_MS = 500


def main(listen: int, vehicle: int, mode: str, at: float, out: str) -> None:
    rng = random.Random(7)
    bridge_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bridge_side.bind(("127.0.0.1", listen))
    vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle_side.connect(("127.0.0.1", vehicle))
    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    packer = None
    bridge = None
    hostile = False
    done = {"mode": mode, "injected": 0, "forwarded": 0, "rewritten": 0, "at_ms": None}
    began = last_bridge = time.monotonic()
    last_frame = None
    flooding = None
    stale = None
    start_flood = False
    while time.monotonic() - began < 120 and (bridge is None or time.monotonic() - last_bridge < 3.0):
        ready, _, _ = select.select([bridge_side, vehicle_side], [], [], 0.05)
        for sock in ready:
            try:  # a peer that closed its port answers with ICMP, which the next call raises
                data, addr = sock.recvfrom(65535)
                if sock is bridge_side:
                    bridge, last_bridge = addr, time.monotonic()
                    vehicle_side.send(data)
                    continue
            except OSError:
                continue
            if bridge is None:
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() != "LOCAL_POSITION_NED":
                    continue
                if packer is None:
                    packer = dialect.MAVLink(_Sink(), msg.get_srcSystem(), msg.get_srcComponent())
                last_frame = bytes(msg.get_msgbuf())
                if not hostile and msg.time_boot_ms >= at * 1000:
                    hostile = True
                    done["at_ms"] = int(msg.time_boot_ms)
                    if mode == "garbage":
                        burst = [rng.randbytes(rng.randint(1, 2000)) for _ in range(200)]
                        burst += [last_frame[: rng.randint(1, len(last_frame) - 1)] for _ in range(20)]
                        burst += [_unknown(rng.randint(20000, 2**24 - 1), rng.randbytes(9), 5) for _ in range(50)]
                        burst += [b"\xfd" * 280, rng.randbytes(65000), last_frame * 200]
                        for b in burst:
                            try:
                                bridge_side.sendto(b, bridge)
                            except OSError:
                                pass
                        done["injected"] = len(burst)
                    elif mode == "flood":
                        stale = last_frame  # the copy flooded later, once it is well behind
                if mode == "flood" and flooding is None and hostile and msg.time_boot_ms >= at * 1000 + STALE_MS:
                    start_flood = True
            if hostile and mode == "nan":
                rewritten = []
                for m in dialect.MAVLink(None).parse_buffer(data) or []:
                    if m.get_type() == "LOCAL_POSITION_NED":
                        m = dialect.MAVLink_local_position_ned_message(
                            m.time_boot_ms, float("nan"), m.y, m.z, m.vx, m.vy, m.vz
                        )
                        done["rewritten"] += 1
                    rewritten.append(bytes(m.pack(packer)))
                data = b"".join(rewritten)
            try:
                bridge_side.sendto(data, bridge)
                done["forwarded"] += 1
            except OSError:
                pass
            if start_flood and flooding is None:  # after the fresh frame: every copy read is behind it
                flooding = threading.Thread(target=_flood, args=(bridge_side, stale, bridge, done), daemon=True)
                flooding.start()
    done["during_flight"] = done["injected"]  # sent while the bridge was there
    if flooding is not None:
        flooding.join(timeout=60)
    with open(out, "w") as f:
        json.dump(done, f)


def _flood(sock, frame: bytes, bridge, done: dict) -> None:
    """From the vehicle's own address, as a vehicle gone wrong would send it."""
    for k in range(100_000):
        try:
            sock.sendto(frame, bridge)
        except OSError:
            pass  # the bridge's buffer is full: the kernel says so; the flood goes on
        done["injected"] = k + 1


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], float(sys.argv[4]), sys.argv[5])

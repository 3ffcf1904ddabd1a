"""A scripted PX4-like vehicle on a thread, for tests of ``fly``'s handling of what a vehicle says.

It listens on 127.0.0.1:PORT (the bridge's ``udpout``), or with ``dial`` sends there (the bridge's
``udpin``), answers every COMMAND_LONG (accepted, or
as ``refuse`` says), keeps its mode and arming as commanded, and sends a HEARTBEAT every 0.2 s and
a LOCAL_POSITION_NED every 20 ms, stamped with its own clock (ms), as an autopilot stamps it; a
test flying in lockstep sets ``stamp`` to answer the latest setpoint's stamp. Its clock advances by
the wall time between two sends, at most 100 ms: it shares the test's process, whose pauses (the
bridge's garbage collection holds the interpreter) stall it as they stall the bridge, where a
separate autopilot's clock would have run on and its states filled the gap. A test changes what it says through its attributes while
it runs (``send_state``, ``stamp``, ``heartbeat``, ``extra``), and reads what it got in ``commands``.
No physics: it stays where it is.
"""

from __future__ import annotations

import threading
import time

from swarmfield.mavlink.protocol import HOLD_STAMP_MS, connection, px4_custom_mode

HOLD = px4_custom_mode(4, 3)


class FakePX4:
    def __init__(self, port: int, sysid: int = 1, compid: int = 1, north: float = 0.0, dial: bool = False):
        # dial: it sends to PORT (the bridge listens: ``udpin``) instead of listening there
        where = f"{'udpout' if dial else 'udpin'}:127.0.0.1:{port}"
        self.conn = connection(where, "common", source_system=sysid, source_component=compid)
        self.north = north
        self.armed = False
        self.mode = HOLD
        self.refuse: dict[int, int] = {}  # command -> MAV_RESULT it is answered with
        self.in_progress: dict[int, float | None] = {}  # command -> s from IN_PROGRESS to the final ACK (None: never)
        self._finals: list[tuple[float, int]] = []  # (monotonic time, command) of final ACKs owed
        self.commands: list[tuple[int, float, float]] = []  # (command, param1, param2) as received
        self.armed_ever = False
        self.setpoints: list[float] = []  # monotonic times of the setpoints received
        self.send_state = True
        self.stamp = None  # a function of the answered stamp (ms) -> the stamp sent; None: its boot clock
        self._clock = 0.0  # ms
        self._sent_at: float | None = None
        self.heartbeat = None  # a function () -> (base_mode, custom_mode); None: its own
        self.beat_as = (2, 12)  # its HEARTBEAT's (type, autopilot): a quadrotor's PX4
        self.extra = None  # a function (conn) called every loop: more frames on the link
        self._last = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        beat = 0.0
        while not self._stop.is_set():
            while (msg := self.conn.recv_match(blocking=False)) is not None:
                kind = msg.get_type()
                if kind == "COMMAND_LONG":
                    self.commands.append((msg.command, msg.param1, msg.param2))
                    result = self.refuse.get(msg.command, 0)
                    if result == 0 and msg.command == 176:
                        self.mode = px4_custom_mode(int(msg.param2), int(msg.param3))
                    if result == 0 and msg.command == 400:
                        self.armed = msg.param1 == 1.0
                        self.armed_ever |= self.armed
                    if msg.command in self.in_progress:  # MAV_RESULT_IN_PROGRESS now, the final ACK later
                        self.conn.mav.command_ack_send(msg.command, 5)
                        if self.in_progress[msg.command] is not None:
                            self._finals.append((time.monotonic() + self.in_progress[msg.command], msg.command))
                    elif result >= 0:  # < 0: no answer at all
                        self.conn.mav.command_ack_send(msg.command, result)
                elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                    if msg.time_boot_ms != HOLD_STAMP_MS:  # the hold before the flight: no tick
                        self._last = max(self._last, int(msg.time_boot_ms))
                    self.setpoints.append(time.monotonic())
            now = time.monotonic()
            for due, command in [f for f in self._finals if f[0] <= now]:
                self._finals.remove((due, command))
                self.conn.mav.command_ack_send(command, 0)
            if now - beat >= 0.2:
                base, custom = (
                    (1 | (128 if self.armed else 0), self.mode) if self.heartbeat is None else self.heartbeat()
                )
                self.conn.mav.heartbeat_send(*self.beat_as, base, custom, 4)
                beat = now
            if self._sent_at is not None:
                self._clock += 1000.0 * min(now - self._sent_at, 0.1)
            self._sent_at = now
            if self.send_state:
                stamp = int(self._clock) + 1 if self.stamp is None else self.stamp(self._last)
                self.conn.mav.local_position_ned_send(stamp & 0xFFFFFFFF, self.north, 0.0, -2.0, 0.0, 0.0, 0.0)
            if self.extra is not None:
                self.extra(self.conn)
            time.sleep(0.02)

    def spoofer(self, sysid: int, compid: int):
        """A MAVLink 2 sender on this vehicle's link, as another system or component."""
        from pymavlink.dialects.v20 import common

        conn = self.conn

        class _Out:
            def write(self, buf):
                conn.write(buf)

        return common.MAVLink(_Out(), srcSystem=sysid, srcComponent=compid)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.conn.close()

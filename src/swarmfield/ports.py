"""Free local ports for the loopback links (Zenoh agents, MAVLink vehicles), chosen outside the ephemeral range.

A port the system hands out on ``bind(0)`` lies in its ephemeral range, the range it also takes
the source ports of outgoing connections from. Twenty Zenoh agents that each connect to every
other open 380 such connections; a base port found free by ``bind(0)`` is then often taken by one
of them before the agent meant to listen there starts (``Address already in use``). So ports are
drawn below the ephemeral range (or above it, where it starts low), where only explicit listeners
live. A port checked free can still be taken before it is used: callers that start listeners in
other processes retry on a fresh draw (:func:`swarmfield.fleet.orchestrate.run_agents` does).
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

__all__ = ["EPHEMERAL_RANGE_FILE", "ephemeral_range", "free_ports"]

#: Where Linux keeps its ephemeral port range.
EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")

# the lowest port drawn: below it sit the registered services' ports
_LOWEST = 10000


def ephemeral_range(path: Path = EPHEMERAL_RANGE_FILE) -> tuple[int, int]:
    """The system's ephemeral port range; the IANA range 49152-65535 where the system does not say."""
    try:
        low, high = (int(word) for word in path.read_text().split())
        return low, high
    except (OSError, ValueError):
        return 49152, 65535


def _bindable(host: str, base: int, count: int, kind: int) -> bool:
    held = []
    try:
        for k in range(count):
            sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, kind)  # ::1 is IPv6
            held.append(sock)
            sock.bind((host, base + k))
        return True
    except OSError:
        return False
    finally:
        for sock in held:
            sock.close()


def free_ports(count: int, host: str = "127.0.0.1", kind: str = "tcp", tries: int = 200) -> int:
    """A base port ``p`` such that ``p .. p + count - 1`` are free for ``kind`` ("tcp" or "udp") on ``host``.

    Drawn at random outside the ephemeral range (module docstring), from the operating system's
    entropy: which ports a run uses is not part of its result.
    """
    sock_kind = {"tcp": socket.SOCK_STREAM, "udp": socket.SOCK_DGRAM}[kind]
    low, high = ephemeral_range()
    spans = [(_LOWEST, low - count), (high + 1, 65535 - count)]
    spans = [(a, b) for a, b in spans if b > a]
    if not spans:
        raise OSError(f"no room for {count} ports outside the ephemeral range {low}-{high}")
    draw = random.SystemRandom()
    for _ in range(tries):
        a, b = draw.choice(spans)
        base = draw.randrange(a, b)
        if _bindable(host, base, count, sock_kind):
            return base
    raise OSError(f"no run of {count} free {kind} ports found on {host}")

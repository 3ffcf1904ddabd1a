"""Free ports for the loopback links are drawn outside the ephemeral range and are free when drawn."""

from __future__ import annotations

import socket

import pytest

from swarmfield.ports import ephemeral_range, free_ports


@pytest.mark.parametrize("kind, sock_kind", [("tcp", socket.SOCK_STREAM), ("udp", socket.SOCK_DGRAM)])
def test_a_drawn_run_of_ports_is_free_and_outside_the_ephemeral_range(kind, sock_kind):
    low, high = ephemeral_range()
    for _ in range(20):
        base = free_ports(21, kind=kind)
        assert 10000 <= base and (base + 20 < low or base > high)
        held = []
        try:
            for k in range(21):
                held.append(socket.socket(socket.AF_INET, sock_kind))
                held[-1].bind(("127.0.0.1", base + k))
        finally:
            for sock in held:
                sock.close()


def test_the_ephemeral_range_is_read_from_the_system_file_or_else_the_iana_one(tmp_path):
    path = tmp_path / "ip_local_port_range"
    path.write_text("32768\t60999\n")
    assert ephemeral_range(path) == (32768, 60999)
    assert ephemeral_range(tmp_path / "absent") == (49152, 65535)
    path.write_text("garbage")
    assert ephemeral_range(path) == (49152, 65535)

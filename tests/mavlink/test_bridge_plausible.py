"""``fly``'s plausibility check of what a vehicle reports (tests/mavlink/fake_px4.py, loopback UDP):
a position that jumps between LOCAL_POSITION_NED and ODOMETRY, one that runs away from what its
own velocity integrates a little at every state, and an estimator's reset, taken once.

Flights of 2 s; nothing here asserts a wall-clock time.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from fake_px4 import FakePX4  # noqa: E402
from test_bridge_hostile_4 import _bridge, _clear, _fly  # noqa: E402, F401

from swarmfield.ports import free_ports  # noqa: E402


def _after(fake: FakePX4, state: dict, s: float) -> bool:
    """Whether the flight (the fake's arming) began ``s`` s ago or more."""
    if fake.armed_ever and "since" not in state:
        state["since"] = time.monotonic()
    return "since" in state and time.monotonic() - state["since"] > s


def _odometry(conn, north: float) -> None:
    # MAV_FRAME_LOCAL_NED pose and velocity (frame_id 1, child_frame_id 1), as the fake's states are
    conn.mav.odometry_send(int(time.monotonic() * 1e6), 1, 1, north, 0.0, -2.0, [1.0, 0, 0, 0],
                           0.0, 0.0, 0.0, 0, 0, 0, [float("nan")] * 21, [float("nan")] * 21)  # fmt: skip


def _faults(report):
    return [e for e in report["events"] if e["event"] == "fault"]


@pytest.mark.parametrize("stay", [False, True])
def test_a_position_that_jumps_between_message_types_is_a_fault(tmp_path, stay):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    state = {}

    def extra(conn):  # 0.5 s into the flight: an ODOMETRY 500 m north of its LOCAL_POSITION_NED, or all of them
        if _after(fake, state, 0.5) and (stay or "sent" not in state):
            state["sent"] = True
            fake.send_state = not stay
            _odometry(conn, 500.0)

    fake.extra = extra
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.0, failsafe="hold")
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    faults = _faults(report)
    assert len(faults) == 1 and "from its LOCAL_POSITION_NED to its ODOMETRY" in faults[0]["why"], faults
    assert report["left_out"] == [0]
    assert all(np.abs(x).max() < 100.0 for _, x, _, _ in bridge.samples)  # the jump was never taken
    assert np.abs(bridge.agents[0].x).max() < 100.0  # and the hold failsafe holds where it really is


@pytest.mark.parametrize("per_state", [4.0, 0.5])
def test_a_position_running_away_from_its_velocity_a_little_each_state_is_a_fault(tmp_path, per_state):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)  # velocity 0 in every state
    state = {}

    def extra(_conn):  # from 0.5 s into the flight: north += per_state at every state (4 m: 200 m/s)
        if _after(fake, state, 0.5):
            fake.north += per_state

    fake.extra = extra
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.0)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    faults = _faults(report)
    assert len(faults) == 1 and "from what its velocity integrates" in faults[0]["why"], faults
    assert report["left_out"] == [0]
    assert np.abs(bridge.agents[0].x).max() < 10.0  # taken no farther than one reset's slack


@pytest.mark.parametrize("resets", [1, 2])
def test_one_estimator_reset_of_a_few_metres_is_taken_a_second_soon_after_is_a_fault(tmp_path, resets):
    port = free_ports(1, kind="udp")
    fake = FakePX4(port)
    state = {}

    def extra(_conn):  # 0.5 s into the flight the position steps 4 m (and with two, 4 m more 0.3 s later)
        if _after(fake, state, 0.5) and "one" not in state:
            state["one"] = time.monotonic()
            fake.north = 4.0
        if resets == 2 and "one" in state and time.monotonic() - state["one"] > 0.3:
            fake.north = 8.0

    fake.extra = extra
    bridge = _bridge(tmp_path, [f"udpout:127.0.0.1:{port}"], duration=2.0)
    try:
        report = _fly(bridge)
    finally:
        fake.close()
    if resets == 1:
        assert report["events"] == [] and report["left_out"] == [], report["events"]
        assert abs(bridge.agents[0].x[1] - 4.0) < 1e-6  # flown on the reset position (north is the scenario's y)
    else:
        faults = _faults(report)
        assert len(faults) == 1 and "from what its velocity integrates" in faults[0]["why"], faults

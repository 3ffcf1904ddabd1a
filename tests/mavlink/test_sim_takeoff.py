"""A simulated vehicle's takeoff comes to its altitude without passing it (PX4 and ArduPilot), over loopback UDP."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("pymavlink")

from tests.mavlink.test_conformance import _ack, _master, sim_fleet, wait_for  # noqa: E402

#: The stated tolerance: the highest point of the climb at most this far above the takeoff altitude, m.
OVERSHOOT = 0.2
ALTITUDE = 5.0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_takeoff_reaches_its_altitude_without_overshoot(autopilot):
    with sim_fleet(autopilot=autopilot, speed=4.0) as (fleet, port):
        master = _master(port)
        if autopilot == "ardupilot":
            master.set_mode("GUIDED")
            assert _ack(master, 176) == 0
        master.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(master, 400) == 0
        alt = ALTITUDE if autopilot == "ardupilot" else fleet.home[2] + ALTITUDE  # ArduPilot above home; PX4 AMSL
        master.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, alt)
        assert _ack(master, 22) == 0
        highest = -1.0
        reached = None
        deadline = time.monotonic() + 30.0
        # Sampled from the vehicle's own state at every simulated tick until 4 s after the altitude is reached.
        last_t = -1.0
        while time.monotonic() < deadline:
            if fleet.t != last_t:
                last_t = fleet.t
                highest = max(highest, float(fleet.y[0, 0, 0, 2]))
                if reached is None and any("altitude reached" in e["why"] for e in fleet.events):
                    reached = fleet.t
                if reached is not None and fleet.t > reached + 4.0:
                    break
            time.sleep(0.0005)
        wait_for(lambda: reached is not None, 0.1, "the takeoff altitude")
        z = float(fleet.y[0, 0, 0, 2])
    assert highest <= ALTITUDE + OVERSHOOT, f"{autopilot}: climbed to {highest:.3f} m for {ALTITUDE} m"
    assert abs(z - ALTITUDE) <= OVERSHOOT, f"{autopilot}: holds {z:.3f} m, not {ALTITUDE} m"

"""``sim-vehicle --vehicle rotorpy``: RotorPy's quadrotors behind MAVLink, with their own attitude in
ATTITUDE; Case I through ``fly`` over loopback converges on them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("rotorpy")

from swarmfield.mavlink.protocol import VELOCITY_ACCELERATION  # noqa: E402
from swarmfield.mavlink.simvehicle import body_attitude_ned  # noqa: E402
from swarmfield.ports import free_ports  # noqa: E402

PLANT = ["--set", "controller.sample_period=0.02"]


def _cli(*args):
    return [sys.executable, "-m", "swarmfield", *args]


def test_attitude_is_frd_to_ned():
    from scipy.spatial.transform import Rotation

    assert body_attitude_ned([0, 0, 0, 1]) == pytest.approx((0.0, 0.0, np.pi / 2))  # level, nose east
    # nose down about the body's left axis (FLU y): negative pitch in FRD; left side up: positive roll
    assert body_attitude_ned(Rotation.from_euler("y", 10, degrees=True).as_quat()) == pytest.approx(
        (0.0, -np.radians(10), np.pi / 2)
    )
    assert body_attitude_ned(Rotation.from_euler("x", 10, degrees=True).as_quat()) == pytest.approx(
        (np.radians(10), 0.0, np.pi / 2)
    )


@pytest.mark.heavy
def test_case1_through_fly_converges_on_rotorpy_vehicles(tmp_path):
    port = free_ports(5, kind="udp")
    sim = subprocess.Popen(
        _cli("sim-vehicle", "case1", *PLANT, "--vehicle", "rotorpy", "--port", str(port), "--lockstep", "--final",
             str(tmp_path / "final.json")),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{port + k}")]
    try:
        fly = subprocess.run(
            _cli("fly", "case1", *PLANT, "--set", "swarm.vehicle=rotorpy", *links, "--lockstep", "--json", "--log",
                 str(tmp_path / "log.parquet"), "--peer-timeout", "60"),
            capture_output=True, text=True, timeout=400, cwd=tmp_path,
        )  # fmt: skip
        _, sim_err = sim.communicate(timeout=60)
    finally:
        sim.kill()
    assert fly.returncode == 0, fly.stderr
    assert sim.returncode == 0, sim_err
    report = json.loads(fly.stdout)
    assert report["convergence_time"] is not None and report["convergence_time"] < 4.5
    # the law's acceleration goes as the feed-forward (afx, afy, afz with the velocity), which
    # RotorPy's SE3Control adds to its velocity loop as PX4's does: the vehicle flies the engine's
    # rotorpy (its Case I: 1.77 m); without it the velocity setpoint lags, 0.26 m
    assert report["min_distance"] > 1.0
    log = pq.read_table(tmp_path / "log.parquet").to_pylist()
    sent = [
        json.loads(r["fields"])
        for r in log
        if r["direction"] == "sent" and r["type"] == "SET_POSITION_TARGET_LOCAL_NED"
    ]
    flown = [s for s in sent if s["type_mask"] == VELOCITY_ACCELERATION]  # every tick of the run (5 s at 0.02 s)
    assert len(flown) == 5 * 250 and max(abs(s["afx"]) + abs(s["afy"]) for s in flown) > 1.0
    att = [json.loads(r["fields"]) for r in log if r["direction"] == "received" and r["type"] == "ATTITUDE"]
    assert att, "no ATTITUDE received"
    tilt = max(max(abs(a["roll"]), abs(a["pitch"])) for a in att)
    # the bodies bank into the turn (Case I: up to 10 m/s^2), not the model's level; at the turn's
    # diagonal tilt RotorPy's SE3Control turns a body over and recovers, in the engine too (docs/vehicles.md)
    assert tilt > 0.05

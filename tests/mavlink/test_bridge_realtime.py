"""``fly`` and ``sim-vehicle`` in real time (no --lockstep): Case I converges as in lockstep, directly and
through MAVProxy as a router (one UDP port for the five vehicles, one --link and --sysid on the bridge).

Tolerance: the convergence time within 0.2 s (ten control periods) of the lockstep run's. Real time
is as steady as the machine: ``clock_slips`` (ticks either side began more than 0.1 s late) is
printed for the record, not asserted.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("pymavlink")

from swarmfield.ports import free_ports  # noqa: E402

PLANT = ["--set", "swarm.vehicle=multirotor", "--set", "controller.sample_period=0.02"]
pytestmark = pytest.mark.heavy


def _cli(*args):
    return [sys.executable, "-m", "swarmfield", *args]


def _fly(tmp_path, name, lockstep, router=False):
    out = tmp_path / name
    out.mkdir()
    port = free_ports(6, kind="udp")
    clock = ["--lockstep"] if lockstep else []
    procs = [
        subprocess.Popen(
            _cli("sim-vehicle", "case1", *PLANT, "--port", str(port), "--final", str(out / "final.json"), *clock),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
    ]  # fmt: skip
    links = [a for k in range(5) for a in ("--link", f"udpout:127.0.0.1:{port + k}")]
    if router:  # MAVProxy: one master per vehicle, the bridge on its one output
        masters = [f"--master=udpout:127.0.0.1:{port + k}" for k in range(5)]
        mavproxy = shutil.which("mavproxy.py") or pytest.skip("MAVProxy is not installed (the test extra)")
        procs.append(
            subprocess.Popen(
                [sys.executable, mavproxy, *masters, f"--out=udpin:127.0.0.1:{port + 5}", "--daemon",
                 "--non-interactive", "--default-modules=", "--nowait"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=out,
            )
        )  # fmt: skip
        links = ["--link", f"udpout:127.0.0.1:{port + 5}", "--sysid", "1,2,3,4,5"]
    try:
        fly = subprocess.run(
            _cli("fly", "case1", *PLANT, *links, *clock, "--json", "--log", str(out / "log.parquet"),
                 "--connect-timeout", "20", "--peer-timeout", "30"),
            capture_output=True, text=True, timeout=240, cwd=out,
        )  # fmt: skip
        procs[0].communicate(timeout=60)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert fly.returncode == 0, fly.stderr
    report = json.loads(fly.stdout)
    final = json.loads((out / "final.json").read_text())
    print(name, "t_c", report["convergence_time"], "slips: bridge", report["clock_slips"], "vehicles",
          final.get("clock_slips"))  # fmt: skip
    return report, final


def test_case1_in_real_time_converges_as_in_lockstep(tmp_path):
    ref, _ = _fly(tmp_path, "lockstep", lockstep=True)
    report, final = _fly(tmp_path, "real_time", lockstep=False)
    # a clock slip is the machine's load (an event since slips are reported), not the flight's
    assert [e for e in report["events"] if e["event"] != "clock slip"] == [] and final["events"] == []
    assert report["complete"]
    assert report["convergence_time"] is not None and ref["convergence_time"] is not None
    assert abs(report["convergence_time"] - ref["convergence_time"]) <= 0.2 + 1e-9  # ten periods, as stated
    assert report["min_distance"] == pytest.approx(ref["min_distance"], abs=0.1)


def test_case1_in_real_time_through_mavproxy_converges_as_in_lockstep(tmp_path):
    ref, _ = _fly(tmp_path, "lockstep", lockstep=True)
    report, final = _fly(tmp_path, "mavproxy", lockstep=False, router=True)
    # a clock slip is the machine's load (an event since slips are reported), not the flight's
    assert [e for e in report["events"] if e["event"] != "clock slip"] == [] and final["events"] == []
    assert report["complete"]
    assert report["convergence_time"] is not None
    assert abs(report["convergence_time"] - ref["convergence_time"]) <= 0.2 + 1e-9  # ten periods, as stated

"""``swarmfield tune`` (optuna) and ``swarmfield falsify`` (CMA-ES against random sampling, STL)."""

from __future__ import annotations

import json
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario

pytest.importorskip("optuna")
pytest.importorskip("cma")

TUNE = """\
scenario: case1
seed: 1
tune:
  parameters:
    controller.k: {range: [1.0, 20.0]}
    controller.repulsive.gain: {range: [0.1, 10.0], log: true}
    controller.repulsive.p: {range: [1, 3], integer: true}
  objective: {metric: convergence_time}
  constraints: ["min_distance >= security_distance", "obstacle_violation == false"]
  trials: 16
"""


@pytest.mark.heavy
def test_tune_beats_the_thesis_defaults_without_violation_and_resumes(tmp_path):
    from swarmfield.studies.tune import tune

    study = tmp_path / "tune.yaml"
    study.write_text(TUNE)
    out = tmp_path / "out"
    first = tune(study, out, workers=0, trials=10)
    assert first.trials == 10
    db = out / "optuna.db"
    assert db.is_file()
    report = tune(study, out, workers=0)  # resumes from the SQLite file: 6 more, not 16
    assert report.trials == 16 and report.complete == 16
    thesis = summary(simulate(load_scenario("case1")))
    assert report.baseline["values"] == [thesis.convergence_time]  # the study's own scenario, t_c = 2.202 s
    assert report.baseline["feasible"] is False  # the thesis's defaults violate c at r = 8 m
    best = report.best
    assert best is not None and best["feasible"]
    assert best["values"][0] < thesis.convergence_time
    assert isinstance(best["params"]["controller.repulsive.p"], int)
    replay = summary(simulate(load_scenario(str(out / "best.yaml"))))
    assert replay.convergence_time == best["values"][0]
    assert not replay.security_violation and replay.min_distance >= 1.0
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert len(trials) == 16 and {t["state"] for t in trials} <= {"COMPLETE", "FAIL"}
    assert (out / "history.png").stat().st_size > 0


def test_tune_recovers_trials_left_running_by_a_killed_process(tmp_path):
    import optuna

    from swarmfield.studies.tune_orphans import recover_orphans

    storage = f"sqlite:///{tmp_path / 'db.sqlite'}"
    study = optuna.create_study(storage=storage, study_name="s")
    trial = study.ask({"x": optuna.distributions.FloatDistribution(0.0, 1.0)})
    trial.set_user_attr("owner", f"{os.uname().nodename}:999999999")  # a process that is not alive
    assert recover_orphans(study) == 1
    states = [t.state.name for t in study.get_trials()]
    assert states == ["FAIL", "WAITING"]  # failed, and its parameters queued to run again
    assert study.get_trials()[0].user_attrs["interrupted"]


def test_multi_objective_tune_writes_a_pareto_front(tmp_path):
    from swarmfield.studies.tune import tune

    text = """\
scenario: case1
seed: 2
set: {duration: 2.0}
tune:
  parameters:
    controller.k: {range: [2.0, 12.0]}
  objective:
    - {metric: convergence_time}
    - {metric: min_distance, direction: maximize}
  trials: 6
"""
    study = tmp_path / "mo.yaml"
    study.write_text(text)
    report = tune(study, tmp_path / "out", workers=0)
    assert report.pareto and all(t["feasible"] for t in report.pareto)
    assert (tmp_path / "out" / "pareto.png").is_file()


@pytest.mark.heavy
def test_falsify_unfiltered_case1_beats_random_and_replays_exactly(tmp_path):
    """The shipped example: a violation, a worst margin below random sampling's with the same
    budget, and a counterexample whose run reproduces the margin exactly."""
    from swarmfield.studies.falsify import falsify, margin_of

    report = falsify("case1-falsify", tmp_path / "out", workers=0)
    cm, rnd = report.cmaes, report.random
    assert cm["evaluations"] == rnd["evaluations"] == report.budget == 400
    assert cm["violation_found"]
    assert cm["worst_margin"] < rnd["worst_margin"] < 0
    assert 8.0 <= cm["worst_params"]["swarm.formation.ring.speed"] <= 12.0
    scn = load_scenario(str(tmp_path / "out" / "counterexample.yaml"))
    replay = summary(simulate(scn))
    assert margin_of(replay.to_dict()) == cm["worst_margin"]  # exactly
    from swarmfield.scenario.generators import build_swarm

    ring = build_swarm(load_scenario("case1")).positions
    start = np.array(scn.swarm.positions)
    assert np.all(np.abs(start - ring) <= 0.5 + 1e-9) and np.all(start[:, 2] == 0)  # in the box, in the plane
    saved = json.loads((tmp_path / "out" / "falsify.json").read_text())
    assert saved["cmaes"]["worst_margin"] == cm["worst_margin"]
    log = pq.read_table(tmp_path / "out" / "evaluations.parquet").to_pylist()
    assert len(log) == 2 * 400 + 1


@pytest.mark.heavy
def test_falsify_filtered_case1_reports_its_worst_margin(tmp_path):
    from swarmfield.studies.falsify import falsify

    report = falsify("case1-falsify-cbf", tmp_path / "out", workers=0, budget=16)
    assert report.cmaes["evaluations"] == 16
    assert isinstance(report.cmaes["violation_found"], bool)
    assert report.cmaes["worst_margin"] is not None
    assert (report.cmaes["worst_margin"] < 0) == report.cmaes["violation_found"]
    # the worst start is labelled: the ring flying in at 8-12 m/s already inside the braking cone
    start = report.cmaes["worst_start"]
    if report.cmaes["violation_found"]:
        assert start["inside_assumptions"] is False
        assert any("outside the safe set" in why for why in start["outside_because"])
    saved = json.loads((tmp_path / "out" / "falsify.json").read_text())
    assert saved["cmaes"]["worst_start"] == start
    head = (tmp_path / "out" / "counterexample.yaml").read_text().splitlines()[:6]
    assert f"# Start inside the safety filter's stated assumptions: {start['inside_assumptions']}" in head


def test_stl_robustness_of_always_margin_is_the_security_margin(tmp_path):
    from swarmfield.studies.stl import robustness

    res = simulate(load_scenario("case1", ["duration=1.5"]))
    assert robustness("always (margin >= 0)", res) == pytest.approx(summary(res).security_margin, abs=1e-12)
    assert robustness("always[0:0.5] (distance >= 0)", res) > 0


def test_falsify_with_an_stl_specification(tmp_path):
    from swarmfield.studies.falsify import falsify

    text = """\
scenario: case1
seed: 3
set: {duration: 1.5}
falsify:
  space: {swarm.formation.ring.speed: [8.0, 12.0]}
  stl: "always (distance >= 1.0)"
  budget: 6
  baseline: false
"""
    study = tmp_path / "stl.yaml"
    study.write_text(text)
    report = falsify(study, tmp_path / "out", workers=0)
    assert report.robustness.startswith("STL") and report.random is None
    assert report.cmaes["evaluations"] == 6 and report.cmaes["worst_margin"] is not None


BAD = {
    "no tune section": ("tune", "scenario: case1\n", "tune"),
    "no falsify section": ("falsify", "scenario: case1\n", "falsify"),
    "falsify with axes": (
        "falsify",
        "scenario: case1\naxes: {controller.repulsive.gain: {values: [1.0]}}\nfalsify: {space: {controller.k: [1.0, 2.0]}}\n",
        "axes",
    ),
    "bad STL": (
        "falsify",
        "scenario: case1\nfalsify: {space: {controller.k: [1.0, 2.0]}, stl: 'always (margin >= '}\n",
        "falsify.stl",
    ),
    "empty range": (
        "falsify",
        "scenario: case1\nfalsify: {space: {controller.k: [2.0, 2.0]}}\n",
        "falsify.space.controller.k",
    ),
    "constraint on an unknown metric": (
        "tune",
        "scenario: case1\ntune: {parameters: {controller.k: {range: [1, 2]}}, objective: {metric: convergence_time},"
        " constraints: ['foo >= 1']}\n",
        "tune.constraints[0]",
    ),
    "unknown sampler": (
        "tune",
        "scenario: case1\ntune: {parameters: {controller.k: {range: [1, 2]}}, objective: {metric: convergence_time},"
        " sampler: grid}\n",
        "tune.sampler",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_tune_and_falsify_files_get_one_line(tmp_path, one_line_error, case):
    command, text, field = BAD[case]
    study = tmp_path.parent / f"{tmp_path.name}-study.yaml"
    study.write_text(text)
    one_line_error([command, str(study), "--workers", "0"], field)


def _wait_for(predicate, proc, limit=120):
    import time

    deadline = time.time() + limit
    while not predicate() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)


@pytest.mark.heavy
def test_tune_interrupted_keeps_its_trials_and_resumes(tmp_path):
    import signal
    import sqlite3
    import subprocess
    import sys

    study = tmp_path / "tune.yaml"
    study.write_text(TUNE.replace("trials: 16", "trials: 8"))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "swarmfield", "tune", str(study), "--out", str(out), "--workers", "0"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def complete() -> int:
        try:
            with sqlite3.connect(out / "optuna.db") as db:
                return db.execute("SELECT count(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
        except sqlite3.Error:
            return 0

    _wait_for(lambda: complete() >= 2, proc)
    proc.send_signal(signal.SIGINT)
    # the stop is honoured at the next batch of runs: on a loaded machine the first batch's kernels
    # may still be compiling, which no signal interrupts
    err = proc.communicate(timeout=600)[1]
    assert proc.returncode == 130, err
    assert "trials are kept" in err and "run the same command again" in err and "Traceback" not in err
    kept = complete()
    assert 2 <= kept < 8
    done = subprocess.run([*cmd, "--json"], capture_output=True, text=True)
    report = json.loads(done.stdout)
    assert report["complete"] == 8  # the interrupted trial ran again; none counted twice
    assert done.returncode == (0 if report["best"] else 1), done.stderr  # 1: no feasible trial to use


def test_falsify_interrupted_keeps_what_it_searched(tmp_path):
    import signal
    import subprocess
    import sys

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "swarmfield", "falsify", "case1-falsify", "--out", str(out), "--workers", "0"]
    # a budget that cannot be spent in the 6 s before the stop (200 runs now take under 6 s: the
    # search's runs go through the batch loop)
    proc = subprocess.Popen([*cmd, "--budget", "5000"], stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    import time

    time.sleep(6)
    proc.send_signal(signal.SIGINT)
    # the stop is honoured at the next batch of runs: on a loaded machine the first batch's kernels
    # may still be compiling, which no signal interrupts
    err = proc.communicate(timeout=600)[1]
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    if "runs done are kept" in err:
        saved = json.loads((out / "falsify.json").read_text())
        # under load the stop can land after the study's own point was run but before CMA-ES's first
        # batch: what is kept is then that point alone, with no search evaluations yet
        assert saved["complete"] is False and 0 <= saved["cmaes"]["evaluations"] < 5000
        assert saved.get("nominal_margin") is not None or saved["cmaes"]["evaluations"] > 0
    else:  # interrupted before its first run finished
        assert "nothing was written" in err and not out.exists()


def test_falsify_rounds_an_integer_key(tmp_path):
    from swarmfield.studies.falsify import falsify

    text = """\
scenario: case1
set: {duration: 0.5}
falsify:
  space: {controller.repulsive.p: [1, 3], controller.k: [4.0, 6.0]}
  budget: 6
  baseline: false
"""
    study = tmp_path / "int.yaml"
    study.write_text(text)
    report = falsify(study, tmp_path / "out", workers=0)
    log = pq.read_table(tmp_path / "out" / "evaluations.parquet").to_pylist()
    assert all(r["status"] == "ok" and r["controller.repulsive.p"] in (1, 2, 3) for r in log)
    assert isinstance(report.cmaes["worst_params"]["controller.repulsive.p"], int)


HEAD_ON = """\
scenario: case1
seed: 2
set:
  duration: 1.0
  swarm.formation: null
  swarm.positions: [[0, 0, 0], [1.5, 0, 0]]
  swarm.velocities: [[0, 0, 0], [0, 0, 0]]
  controller.safety: cbf
falsify:
  space: {swarm.velocities.0.0: [0.0, 10.0]}
  budget: 8
"""


def test_falsify_cli_labels_every_counterexample_inside_or_outside_the_assumptions(tmp_path, capsys):
    """Two agents 1.5 m apart, one flying at the other at 0-10 m/s behind the filter: above about
    3.2 m/s braking cannot keep c = 1 m (the start is outside the safe set), below it the filter
    keeps it. Every violation is labelled outside, with its reason, in the output, the JSON, the
    counterexample's header and the evaluations' log; the runs that kept c are not labelled."""
    from swarmfield.cli import main

    study = tmp_path / "head_on.yaml"
    study.write_text(HEAD_ON)
    out = tmp_path / "out"
    assert main(["falsify", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    printed = capsys.readouterr().out
    saved = json.loads((out / "falsify.json").read_text())
    log = pq.read_table(out / "evaluations.parquet").to_pylist()
    for method in ("cmaes", "random"):
        got = saved[method]
        assert got["violation_found"] and got["violations"] > 0
        assert got["violations_inside_assumptions"] == 0
        assert got["violations_outside_assumptions"] == got["violations"]
        assert got["worst_start"]["inside_assumptions"] is False
        assert any("outside the safe set: agents 0 and 1" in w for w in got["worst_start"]["outside_because"])
    assert printed.count("its start: outside the safety filter's stated assumptions (start outside the safe set") == 2
    assert f"{saved['cmaes']['violations']} violating runs: 0 from a start inside" in printed
    bad = [r for r in log if r["robustness"] < 0]
    kept = [r for r in log if r["robustness"] >= 0]
    assert bad and kept  # the slow starts are inside and keep c: nothing to label
    assert all(r["inside_assumptions"] is False and "outside the safe set" in r["outside_because"] for r in bad)
    assert all(r["inside_assumptions"] is None and r["outside_because"] is None for r in kept)
    assert min(r["swarm.velocities.0.0"] for r in bad) > 3.0  # the cone: v^2 / 2a > 0.5 m
    head = (out / "counterexample.yaml").read_text().splitlines()[:6]
    assert "# Start inside the safety filter's stated assumptions: False" in head
    assert any(line.startswith("#   outside because start outside the safe set") for line in head)


def test_falsify_cli_says_a_dense_crowd_at_rest_starts_inside_the_assumptions(tmp_path, capsys):
    """Two 2^3 lattices at rest, 1.1 c apart, sent through each other at up to 8 m/s: every start
    is inside the assumptions and the filter keeps c (no violation)."""
    import yaml

    from swarmfield.cli import main

    scenario = {
        "name": "small-crowd",
        "duration": 2.0,
        "dt": 0.05,
        "integrator": "rk4",
        "convergence_tolerance": 0.05,
        "swarm": {
            "formation": {
                "groups": [
                    {"lattice": {"shape": [2, 2, 2], "spacing": 1.1, "center": [-4.0, 0.0, 0.0]}},
                    {"lattice": {"shape": [2, 2, 2], "spacing": 1.1, "center": [4.0, 0.3, 0.2]}},
                ]
            },
            "mass": 1.0,
            "security_distance": 1.0,
            "max_acceleration": 10.0,
        },
        "controller": {
            "law": "thesis",
            "k": 5.0,
            "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1},
            "safety": "cbf",
            "cbf": {"max_speed": 8.0},
        },
        "targets": [{"groups": [[8.0, 0.0, 0.0], [-8.0, 0.0, 0.0]]}],
    }
    (tmp_path / "crowd.yaml").write_text(yaml.safe_dump(scenario))
    study = tmp_path / "crowd-falsify.yaml"
    study.write_text(
        "scenario: crowd.yaml\nseed: 5\nfalsify:\n  space:\n"
        "    targets.0.groups.0.0: [0.0, 8.0]\n    targets.0.groups.1.0: [-8.0, 0.0]\n  budget: 4\n"
    )
    out = tmp_path / "out"
    assert main(["falsify", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    printed = capsys.readouterr().out
    saved = json.loads((out / "falsify.json").read_text())
    for method in ("cmaes", "random"):
        got = saved[method]
        assert not got["violation_found"] and got["worst_margin"] >= 0
        assert got["worst_start"] == {"inside_assumptions": True, "outside_because": []}
        assert got["violations_inside_assumptions"] == got["violations_outside_assumptions"] == 0
    assert printed.count("its start: inside the safety filter's stated assumptions\n") == 2
    assert "violating runs" not in printed
    head = (out / "counterexample.yaml").read_text().splitlines()[:6]
    assert "# Start inside the safety filter's stated assumptions: True" in head


def test_a_tune_of_another_user_on_this_host_is_running(monkeypatch):
    """os.kill(pid, 0) on another user's process raises PermissionError: that tune runs, and its
    RUNNING trials are not failed and queued again as a dead one's would be."""
    import os

    from swarmfield.studies import tune_orphans

    def kill(pid, sig):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "kill", kill)
    monkeypatch.setattr(tune_orphans, "_started", lambda pid: None)
    assert tune_orphans._alive(f"{tune_orphans.socket.gethostname()}:{os.getpid() + 1}")

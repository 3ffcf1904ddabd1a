"""Studies under hostile input: what no study can run, damaged and partial datasets, two writers on
one folder, a fork bomb of workers, a tune killed with SIGKILL, and third-party chatter.

Each case is one line on stderr naming the field, exit 2, and nothing written or changed on disk.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from swarmfield.cli import main
from swarmfield.errors import ScenarioError, SwarmfieldWarning

# Case I shortened to 0.3 s, in batches of 2: 10 runs in 5 fragments
SMALL = """\
scenario: case1
seed: 3
set: {duration: 0.3}
batch: 2
axes:
  swarm.formation.ring.radius: {grid: "5:7:0.5"}
  swarm.formation.ring.speed: {values: [6, 10]}
"""

TUNE = """\
scenario: case1
set: {duration: 0.3}
tune:
  parameters: {controller.k: {range: [1.0, 20.0]}}
  objective: {metric: convergence_time}
  trials: 3
"""

FALSIFY = """\
scenario: case1
set: {duration: 0.3}
perturb: {position: {box: 0.5}}
falsify: {budget: 8}
"""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A finished sweep of SMALL (the study file beside it), copied by each test that damages it."""
    from swarmfield.studies.sweep import sweep

    root = tmp_path_factory.mktemp("hostile")
    (root / "s.yaml").write_text(SMALL)
    sweep(root / "s.yaml", root / "s", workers=0)
    assert len(list((root / "s").glob("part-*.parquet"))) == 5
    return root


def _copy(dataset: Path, tmp_path: Path) -> tuple[Path, Path]:
    shutil.copy(dataset / "s.yaml", tmp_path / "s.yaml")
    shutil.copytree(dataset / "s", tmp_path / "s")
    return tmp_path / "s.yaml", tmp_path / "s"


# --- what no study can run: refused up front ----------------------------------------------------

UNRUNNABLE = {
    "NaN value": ("axes: {controller.k: {values: [.nan]}}", "axes.controller.k.values", "finite"),
    "infinite value": ("axes: {controller.k: {values: [1.0, .inf]}}", "axes.controller.k.values", "finite"),
    "NaN inside a list value": (
        "axes: {targets.0.velocity: {values: [[1.0, .nan, 0.0]]}}",
        "axes.targets.0.velocity",
        "finite",
    ),
    "grid of 1e600 steps": ('axes: {controller.k: {grid: "0:1e300:1e-300"}}', "axes.controller.k.grid", "too many"),
    "grid of a subnormal step": ('axes: {controller.k: {grid: "1:1e-320:-1e-320"}}', "grid", "too many"),
    "grid beyond int64": (
        'axes: {controller.k: {grid: "0:100000000000000000000000000:1"}}',
        "axes.controller.k.grid",
        "64-bit",
    ),
    "grid whose values repeat": ('axes: {controller.k: {grid: "1:1.0000000000001:1e-15"}}', "grid", "repeat"),
    "integers beyond int64": (
        "axes: {controller.k: {integers: [1, 100000000000000000000000], samples: 3}}",
        "axes.controller.k.integers",
        "64-bit",
    ),
    "integers given a float": ("axes: {controller.k: {integers: [1, 1e23], samples: 3}}", "integers", "integer"),
    "integer value beyond int64": (
        "axes: {controller.k: {values: [100000000000000000000000]}}",
        "axes.controller.k.values",
        "64-bit",
    ),
    "two spellings of one list item": (
        "axes:\n  targets.0.velocity: {values: [[1, 0, 0]]}\n  targets.00.velocity: {values: [[2, 0, 0]]}",
        "axes.targets.00.velocity",
        "write it as 0",
    ),
    "a list item in other digits": (
        "axes: {targets.\u0660.velocity: {values: [[1, 0, 0]]}}",
        "axes.targets.",
        "digits 0-9",
    ),
    "a key inside another axis": (
        "axes:\n  targets.0: {values: [{position: [0, 0, 0]}]}\n  targets.0.velocity: {values: [[2, 0, 0]]}",
        "axes.targets.0.velocity",
        "overlaps axes.targets.0",
    ),
    "set and a tuned parameter on one key": (
        "set: {controller.k: 2.0}\ntune: {parameters: {controller.k: {range: [1, 2]}}, "
        "objective: {metric: convergence_time}}",
        "tune.parameters.controller.k",
        "set.controller.k",
    ),
    "set and an axis on a key inside it": (
        "set: {targets.0.velocity: [1, 0, 0]}\naxes: {targets.0: {values: [{position: [0, 0, 0]}]}}",
        "targets.0",
        "overlaps",
    ),
    "NaN choice": (
        "tune: {parameters: {controller.k: {choices: [1.0, .nan]}}, objective: {metric: convergence_time}}",
        "tune.parameters.controller.k.choices",
        "finite",
    ),
    "a constraint with a newline": (
        "tune: {parameters: {controller.k: {range: [1, 2]}}, objective: {metric: convergence_time}, "
        'constraints: ["min_distance >= 0\\nk: 1"]}',
        "tune.constraints[0]",
        "one line",
    ),
    "a constraint ending in a newline": (
        "tune: {parameters: {controller.k: {range: [1, 2]}}, objective: {metric: convergence_time}, "
        'constraints: ["min_distance >= 0\\n"]}',
        "tune.constraints[0]",
        "one line",
    ),
}


@pytest.mark.parametrize("case", sorted(UNRUNNABLE))
def test_a_study_no_run_can_take_is_one_line_and_writes_nothing(tmp_path, refused, case):
    text, field, word = UNRUNNABLE[case]
    study = tmp_path / "s.yaml"
    study.write_text("scenario: case1\n" + text + "\n")
    refused(["sweep", study, "--out", tmp_path / "out", "--workers", "0"], field, tmp_path, word)
    assert not (tmp_path / "out").exists()


def test_zero_trials_and_a_zero_budget_are_refused_not_the_defaults(tmp_path, refused):
    pytest.importorskip("optuna")
    pytest.importorskip("cma")
    (tmp_path / "t.yaml").write_text(TUNE)
    (tmp_path / "f.yaml").write_text(FALSIFY)
    for argv, field in (
        (["tune", tmp_path / "t.yaml", "--trials", "0"], "--trials"),
        (["tune", tmp_path / "t.yaml", "--trials", "-3"], "--trials"),
        (["falsify", tmp_path / "f.yaml", "--budget", "0"], "--budget"),
    ):
        refused([*argv, "--out", tmp_path / "out", "--workers", "0"], field, tmp_path)
        assert not (tmp_path / "out").exists()


def test_best_yaml_parses_whatever_the_constraints_text_holds(tmp_path):
    """The header of best.yaml quotes the study's text: each comment stays one line (parsed back here)."""
    from types import SimpleNamespace

    from swarmfield.scenario.load import load_scenario
    from swarmfield.studies.plan import plan_study
    from swarmfield.studies.spec import Objective, load_study
    from swarmfield.studies.tune_output import write_best

    (tmp_path / "t.yaml").write_text(TUNE)
    plan = plan_study(*load_study(tmp_path / "t.yaml"))
    spec = SimpleNamespace(objectives=[Objective(metric="convergence_time")], constraints=["min_distance >= 0\nk: [1"])
    best = {"number": 3, "values": [1.5], "params": {"controller.k": 4.0}}
    write_best(tmp_path / "best.yaml", plan, spec, best, {"values": [2.0]})
    assert load_scenario(str(tmp_path / "best.yaml")).controller.k == 4.0


# --- workers bounded by the cores -----------------------------------------------------------------


class _Started(Exception):
    pass


def test_workers_beyond_the_cores_are_capped_and_said(monkeypatch):
    """--workers 1000 starts one process per core, with a warning that says so (no fork bomb)."""
    distributed = pytest.importorskip("distributed")
    from swarmfield.studies import cluster

    asked = []

    def fake_cluster(n_workers, **kwargs):
        asked.append(n_workers)
        raise _Started  # nothing is started: the count asked for is what the test checks

    monkeypatch.setattr(distributed, "LocalCluster", fake_cluster)
    cores = cluster.default_workers()
    with pytest.warns(SwarmfieldWarning, match=f"--workers 1000 is more than the {cores} cores"):
        with pytest.raises(_Started):
            cluster.open_executor(1000)
    assert asked == [cores]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # within the cores: no warning
        with pytest.raises(_Started):
            cluster.open_executor(1)
    assert asked == [cores, 1]


# --- damaged datasets ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "damage",
    ["truncated", "not JSON", "a list", "axes not a list"],
)
def test_a_damaged_study_record_is_one_line_in_plot_and_in_a_resumed_sweep(dataset, tmp_path, refused, damage):
    study, folder = _copy(dataset, tmp_path)
    record = folder / "_study.json"
    text = record.read_text()
    record.write_text(
        {
            "truncated": text[: len(text) // 2],
            "not JSON": "\x00\x01 not json",
            "a list": "[]",
            "axes not a list": json.dumps({**json.loads(text), "axes": "swarm"}),
        }[damage]
    )
    plot = ["plot", folder, "--x", "swarm.formation.ring.radius", "--z", "min_distance"]
    refused(plot, "DIR", tmp_path, "_study.json", "--force")
    refused(["sweep", study, "--out", folder, "--workers", "0"], "--out", tmp_path, "_study.json", "--force")


@pytest.mark.parametrize("damage", ["truncated", "empty", "not Parquet"])
def test_a_damaged_fragment_is_one_line_that_says_how_to_go_on(dataset, tmp_path, refused, damage):
    study, folder = _copy(dataset, tmp_path)
    part = sorted(folder.glob("part-*.parquet"))[2]
    data = part.read_bytes()
    part.write_bytes({"truncated": data[: len(data) // 2], "empty": b"", "not Parquet": b"PAR1" + b"x" * 40}[damage])
    plot = ["plot", folder, "--x", "swarm.formation.ring.radius", "--z", "min_distance"]
    refused(plot, "DIR", tmp_path, part.name, "delete it")
    refused(["sweep", study, "--out", folder, "--workers", "0"], "--out", tmp_path, part.name, "delete it")
    part.unlink()  # as the line says: then the same sweep runs that fragment's runs again
    assert main(["sweep", str(study), "--out", str(folder), "--workers", "0"]) == 0
    assert len(list(folder.glob("part-*.parquet"))) == 5


# --- partial datasets ------------------------------------------------------------------------------


def test_plot_of_a_partial_dataset_says_so_and_marks_what_is_not_run(dataset, tmp_path, capsys):
    """A sweep stopped after 3 of its 5 fragments: the rows of how many, the points not run (x in
    the figure, in the printed line and the JSON), and r_min flagged partial."""
    from swarmfield.studies.dataset import read_rows
    from swarmfield.studies.maps import draw_map, study_map

    _, folder = _copy(dataset, tmp_path)
    for part in sorted(folder.glob("part-*.parquet"))[:2]:
        part.unlink()
    rows = read_rows(folder).to_pylist()
    assert len(rows) < 10
    had = {(r["swarm.formation.ring.radius"], r["swarm.formation.ring.speed"]) for r in rows}
    gone = {(float(r), float(s)) for r in (5, 5.5, 6, 6.5, 7) for s in (6, 10)} - had

    out = tmp_path / "map.png"
    argv = ["plot", str(folder), "--x", "swarm.formation.ring.radius", "--y", "swarm.formation.ring.speed"]
    assert main([*argv, "--z", "min_distance", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"partial dataset: {len(rows)} of 10 runs; {len(gone)} points not run yet" in printed
    assert "(partial: " in printed.split("r_min")[1]
    m = study_map(folder, "swarm.formation.ring.radius", "min_distance", "swarm.formation.ring.speed")
    assert (m.rows, m.runs, m.partial) == (len(rows), 10, True)
    assert m.values.shape == (2, 5)  # the planned grid, not only the rows' points
    assert {tuple(p) for p in m.missing_points()} == gone
    assert json.loads(out.with_suffix(".json").read_text())["missing"] == m.missing_points()
    fig = draw_map(m)
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert any(label.startswith(f"not run yet ({len(gone)} of 10") for label in labels)
    assert f"partial: {len(rows)} of 10 runs" in fig.axes[0].get_title()

    curve = study_map(folder, "swarm.formation.ring.speed", "min_distance")
    assert curve.partial and curve.r_min is None

    whole = study_map(dataset / "s", "swarm.formation.ring.radius", "min_distance", "swarm.formation.ring.speed")
    assert not whole.partial and whole.missing is None and whole.partial_r_min is None


# --- one writer per folder -------------------------------------------------------------------------


def test_a_second_sweep_on_a_folder_in_use_is_refused(dataset, tmp_path, refused):
    """A sweep holds the folder's lock (beside it) while it writes; another one is refused at once."""
    import fcntl

    study, folder = _copy(dataset, tmp_path)
    next(iter(sorted(folder.glob("part-*.parquet")))).unlink()  # something left to run
    fd = os.open(folder.parent / f".{folder.name}.swarmfield-lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
        os.write(fd, b"pid 12345 sweep\n")
        refused(["sweep", study, "--out", folder, "--workers", "0"], "--out", tmp_path, "by a sweep (pid 12345)")
    finally:
        os.close(fd)
    assert main(["sweep", str(study), "--out", str(folder), "--workers", "0"]) == 0  # released: it goes on


# --- tune: killed trials, failed starts -----------------------------------------------------------


def test_a_trial_whose_pid_was_reused_is_failed_on_resume(tmp_path, monkeypatch):
    """Killed with -9, a tune leaves its trials RUNNING; the pid it named may since be another
    process's (this one's, in a fresh container), and a trial may name no owner at all."""
    optuna = pytest.importorskip("optuna")
    from swarmfield.studies import tune_orphans

    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 'db.sqlite'}", study_name="s")
    space = {"x": optuna.distributions.FloatDistribution(0.0, 1.0)}
    reused = study.ask(space)
    reused.set_user_attr("owner", f"{socket.gethostname()}:{os.getpid()}")
    other = study.ask(space)  # a live process started after the killed one: same pid, not the same process
    other.set_user_attr("owner", f"{socket.gethostname()}:{os.getppid()}:1")
    study.ask(space)  # killed between asking and naming itself
    monkeypatch.setattr(tune_orphans, "ORPHAN_AFTER_S", 0.0)
    assert tune_orphans.recover_orphans(study) == 3
    states = [t.state.name for t in study.get_trials()]
    assert states == ["FAIL", "FAIL", "FAIL", "WAITING", "WAITING", "WAITING"]


def test_a_live_tunes_trials_are_left_running(tmp_path):
    optuna = pytest.importorskip("optuna")
    from swarmfield.studies.tune_orphans import recover_orphans

    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 'db.sqlite'}", study_name="s")
    trial = study.ask({"x": optuna.distributions.FloatDistribution(0.0, 1.0)})
    trial.set_user_attr("owner", f"{socket.gethostname()}:{os.getppid()}")  # a live process (no start time)
    study.ask({"x": optuna.distributions.FloatDistribution(0.0, 1.0)})  # just asked, no owner yet: too young
    assert recover_orphans(study) == 0


def test_a_failed_tune_start_leaves_no_folder_or_database(tmp_path, refused):
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    url = f"sqlite:///{blocker}/optuna.db"  # below a file: optuna cannot create it
    out = tmp_path / "out"
    refused(["tune", tmp_path / "t.yaml", "--out", out, "--storage", url, "--workers", "0"], "--storage", tmp_path)
    assert not out.exists()


# --- third-party chatter ---------------------------------------------------------------------------


def test_rtamts_warnings_are_in_the_one_line(tmp_path):
    """rtamt logs an undeclared name on the root logger (and configures it for good): in a fresh
    process, the error is still the only line."""
    pytest.importorskip("rtamt")
    study = tmp_path / "f.yaml"
    study.write_text(FALSIFY.replace("{budget: 8}", '{budget: 8, stl: "always[0:0.2] (margn >= 0)"}'))
    got = subprocess.run(
        [sys.executable, "-m", "swarmfield", "falsify", str(study), "--out", str(tmp_path / "out"), "--workers", "0"],
        capture_output=True,
        text=True,
    )
    assert got.returncode == 2
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "falsify.stl" in lines[0] and "margn" in lines[0], got.stderr
    assert "not explicitely declared" in lines[0]  # rtamt's own words, inside the line
    assert not (tmp_path / "out").exists()


def test_rtamt_leaves_the_root_logger_as_it_was():
    pytest.importorskip("rtamt")
    import logging

    from swarmfield.studies.stl import parse_stl

    before = logging.getLogger().handlers[:]
    with pytest.raises(ScenarioError, match="unknown signal"):
        parse_stl("always (nope >= 0)")
    parse_stl("always (margin >= 0)")
    assert logging.getLogger().handlers == before

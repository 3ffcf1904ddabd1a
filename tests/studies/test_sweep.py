"""``swarmfield sweep``: rows, seeds, batches, determinism across executors, resume, readers, bad input."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from helpers import under_a_terminal
from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import scalar_types, scalars, summary
from swarmfield.ports import free_ports
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.dataset import read_rows
from swarmfield.studies.plan import plan_study, run_id, run_seed
from swarmfield.studies.spec import load_study
from swarmfield.studies.sweep import sweep

MINIMAL = """\
scenario: case1                 # a built-in name or a scenario file
seed: 7
axes:                           # crossed unless zipped
  swarm.formation.ring.radius: {grid: "7.5:8.6:0.1"}
  swarm.formation.ring.speed: {values: [8.0, 10.0, 12.0]}
"""

# Case I shortened to 1 s: the same code paths, a fraction of the time
SHORT = """\
scenario: case1
seed: 3
set: {duration: 1.0}
axes:
  swarm.formation.ring.radius: {grid: "5:7:0.5"}
  swarm.formation.ring.speed: {values: [6, 10]}
"""


def write(tmp_path: Path, text: str, name: str = "study.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def table(folder):
    return read_rows(folder).to_pylist()


def test_minimal_study_rows_are_run_json_scalars(tmp_path):
    """The issue's minimal file as written: a column per axis by its key, seed, status, and the
    scalar keys of ``run --json`` under their names, each equal to ``swarmfield run`` of that row."""
    report = sweep(write(tmp_path, MINIMAL), tmp_path / "out", workers=0)
    assert (report.total, report.ok, report.errors) == (36, 36, 0)
    rows = table(tmp_path / "out")
    assert len(rows) == 36
    for key in ("swarm.formation.ring.radius", "swarm.formation.ring.speed", "seed", "status", "version"):
        assert key in rows[0]
    assert set(scalar_types()) <= set(rows[0])
    assert {"convergence_time", "min_distance", "security_violation"} <= set(rows[0])
    assert sorted({r["swarm.formation.ring.radius"] for r in rows}) == [
        7.5,
        7.6,
        7.7,
        7.8,
        7.9,
        8.0,
        8.1,
        8.2,
        8.3,
        8.4,
        8.5,
        8.6,
    ]
    for row in (rows[0], rows[17], rows[-1]):
        scn = load_scenario(
            "case1",
            [
                f"swarm.formation.ring.radius={row['swarm.formation.ring.radius']}",
                f"swarm.formation.ring.speed={row['swarm.formation.ring.speed']}",
                f"seed={row['seed']}",
            ],
        )
        expected = scalars(summary(simulate(scn)))
        got = {k: row[k] for k in expected}
        assert got == expected  # exactly: a batch of the study is the same run as `swarmfield run`


def test_seed_depends_on_study_seed_base_and_parameters_only():
    params = {"swarm.formation.ring.radius": 8.0}
    assert run_id(params, 0, "b") != run_id(params, 0, "c")  # another base scenario: another run
    assert run_seed(7, run_id(params, 0, "b")) == run_seed(7, run_id(params, 0, "b"))
    assert run_seed(7, run_id(params, 0, "b")) != run_seed(8, run_id(params, 0, "b"))
    assert run_seed(7, run_id(params, 0, "b")) != run_seed(7, run_id(params, 1, "b"))
    assert 0 <= run_seed(7, run_id(params, 0, "b")) < 2**63


def test_a_run_is_the_same_run_in_a_larger_study(tmp_path):
    """Adding values to an axis changes no other run: rows are named and seeded by their parameters."""
    small = SHORT.replace('"5:7:0.5"', '"5:6:0.5"')
    sweep(write(tmp_path, small, "a.yaml"), tmp_path / "a", workers=0)
    sweep(write(tmp_path, SHORT, "b.yaml"), tmp_path / "b", workers=0)
    a = {r["run"]: r for r in table(tmp_path / "a")}
    b = {r["run"]: r for r in table(tmp_path / "b")}
    assert set(a) < set(b)
    for name, row in a.items():
        assert b[name] == row


def test_batches_equal_single_runs(tmp_path):
    """Runs sharing one simulate_batch give the rows of runs one per batch, bit for bit."""
    sweep(write(tmp_path, SHORT, "a.yaml"), tmp_path / "batched", workers=0)
    sweep(write(tmp_path, SHORT + "batch: 1\n", "b.yaml"), tmp_path / "single", workers=0)
    assert len(list((tmp_path / "batched").glob("part-*.parquet"))) == 1
    assert len(list((tmp_path / "single").glob("part-*.parquet"))) == 10
    assert table(tmp_path / "batched") == table(tmp_path / "single")


def test_crossed_zipped_repeated_and_random_axes(tmp_path):
    text = """\
scenario: case1
seed: 11
set: {duration: 0.2}
axes:
  controller.k: {values: [4.0, 5.0]}
  swarm.formation.ring.radius: {uniform: [6.0, 9.0], samples: 3}
  swarm.formation.ring.speed: {normal: [10.0, 1.0], samples: 3}
  controller.repulsive.p: {integers: [1, 3], samples: 2}
zip: [[swarm.formation.ring.radius, swarm.formation.ring.speed]]
repeat: 2
"""
    plan = plan_study(*load_study(write(tmp_path, text)))
    ps = {p for p in plan.study.axes["controller.repulsive.p"].integers}
    assert len(ps) == 2
    distinct = len({p.params["controller.repulsive.p"] for p in plan.points})
    assert len(plan.points) == 2 * 3 * distinct * 2  # an integer drawn twice is one run
    again = plan_study(*load_study(write(tmp_path, text, "again.yaml")))
    assert [p.params for p in plan.points] == [p.params for p in again.points]  # draws are seeded
    radii = [p.params["swarm.formation.ring.radius"] for p in plan.points]
    speeds = [p.params["swarm.formation.ring.speed"] for p in plan.points]
    assert all(6.0 <= r <= 9.0 for r in radii)
    assert len(set(zip(radii, speeds))) == 3  # zipped: three pairs, not nine
    assert {p.params["controller.repulsive.p"] for p in plan.points} <= {1, 2, 3}
    assert all(isinstance(p.params["controller.repulsive.p"], int) for p in plan.points)
    assert len({p.seed for p in plan.points}) == len(plan.points)
    sweep(write(tmp_path, text, "run.yaml"), tmp_path / "out", workers=0)
    rows = table(tmp_path / "out")
    assert {r["repeat"] for r in rows} == {0, 1} and all(r["status"] == "ok" for r in rows)


def test_log_axis_and_integer_grid(tmp_path):
    text = """\
scenario: case1
set: {duration: 0.05}
axes:
  controller.repulsive.gain: {log: "0.1:10:3"}
  swarm.formation.ring.count: {grid: "3:5:1"}
"""
    plan = plan_study(*load_study(write(tmp_path, text)))
    assert sorted({p.params["controller.repulsive.gain"] for p in plan.points}) == [0.1, 1.0, 10.0]
    assert sorted({p.params["swarm.formation.ring.count"] for p in plan.points}) == [3, 4, 5]
    sweep(write(tmp_path, text, "run.yaml"), tmp_path / "out", workers=0)
    rows = table(tmp_path / "out")
    assert sorted({r["n_agents"] for r in rows}) == [3, 4, 5]


def test_perturbed_starts_stay_in_their_box_and_plane(tmp_path):
    text = """\
scenario: case1
seed: 5
set: {duration: 0.05}
perturb: {position: {box: 0.5}, velocity: {ball: 0.2}}
repeat: 4
"""
    from swarmfield.scenario.generators import build_swarm
    from swarmfield.studies.plan import start_of

    plan = plan_study(*load_study(write(tmp_path, text)))
    nominal = build_swarm(plan.base_scenario)
    starts = [start_of(plan.scenario(p), p, plan.study.perturb) for p in plan.points]
    for x, v in starts:
        dx, dv = x - nominal.positions, v - nominal.velocities
        assert np.all(np.abs(dx) <= 0.5) and np.all(np.linalg.norm(dv, axis=1) <= 0.2 + 1e-12)
        assert np.all(x[:, 2] == 0) and np.all(v[:, 2] == 0)  # Case I is planar: perturbed in its plane
    assert not np.allclose(starts[0][0], starts[1][0])  # each repetition its own draw


def test_a_bad_value_is_that_runs_error_row(tmp_path):
    text = """\
scenario: case1
set: {duration: 0.05}
axes:
  swarm.formation.ring.radius: {values: [8.0, -1.0]}
"""
    report = sweep(write(tmp_path, text), tmp_path / "out", workers=0)
    assert (report.ok, report.errors) == (1, 1)
    rows = {r["swarm.formation.ring.radius"]: r for r in table(tmp_path / "out")}
    assert rows[8.0]["status"] == "ok" and rows[8.0]["message"] is None
    assert rows[-1.0]["status"] == "error" and "radius" in rows[-1.0]["message"]
    assert rows[-1.0]["min_distance"] is None


def test_readers_read_the_folder_directly(tmp_path):
    pd = pytest.importorskip("pandas")
    pl = pytest.importorskip("polars")
    duckdb = pytest.importorskip("duckdb")
    import pyarrow.dataset as ds

    out = tmp_path / "out"
    sweep(write(tmp_path, SHORT + "batch: 4\n"), out, workers=0)
    assert len(list(out.glob("part-*.parquet"))) == 3
    assert len(pd.read_parquet(out)) == 10
    assert ds.dataset(out).count_rows() == 10
    assert pl.read_parquet(f"{out}/*.parquet").height == 10
    n = duckdb.sql(f"SELECT count(*) FROM '{out}/*.parquet' WHERE status = 'ok'").fetchall()[0][0]
    assert n == 10
    frame = pd.read_parquet(out)
    assert frame["swarm.formation.ring.speed"].dtype == np.int64 and frame["min_distance"].dtype == np.float64


def test_rerun_of_a_finished_study_does_nothing(tmp_path):
    study = write(tmp_path, SHORT)
    sweep(study, tmp_path / "out", workers=0)
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").glob("part-*")}
    again = sweep(study, tmp_path / "out", workers=0)
    assert (again.skipped, again.ok, again.errors) == (10, 0, 0)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").glob("part-*")} == before


def test_another_study_in_the_folder_is_refused(tmp_path):
    from swarmfield.errors import ScenarioError

    sweep(write(tmp_path, SHORT), tmp_path / "out", workers=0)
    seeds = {r["seed"] for r in table(tmp_path / "out")}
    other = write(tmp_path, SHORT.replace("seed: 3", "seed: 4"), "other.yaml")
    with pytest.raises(ScenarioError, match="holds this study with seed changed; its runs are not these"):
        sweep(other, tmp_path / "out", workers=0)
    assert {r["seed"] for r in table(tmp_path / "out")} == seeds  # untouched
    sweep(other, tmp_path / "out", workers=0, force=True)
    assert {r["seed"] for r in table(tmp_path / "out")}.isdisjoint(seeds)  # replaced whole


def _cli(args, cwd, **kw):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "swarmfield", *args], cwd=cwd, env=env, **kw)


@pytest.mark.heavy
def test_safety_map_killed_half_way_resumes_to_the_uninterrupted_rows_and_maps(tmp_path):
    """The acceptance sweep (Case I, radius 5-10 m by 0.1 x speed 6-14 m/s by 1, 459 runs): SIGINT
    part-way gives exit 130, a line saying how to go on and whole fragments only; the same command
    then completes with exactly the rows of an uninterrupted run; the heat map and its r_min curve
    follow, r_min computed as ``rmin`` computes it."""
    from swarmfield.studies.maps import write_map
    from swarmfield.studies.rmin import parse_radii, rmin

    sweep("case1-safety-map", tmp_path / "whole", workers=0)
    whole = table(tmp_path / "whole")
    assert len(whole) == 51 * 9
    out = tmp_path / "out"
    proc = _cli(
        ["sweep", "case1-safety-map", "--out", str(out), "--workers", "0"], tmp_path, stderr=subprocess.PIPE, text=True
    )
    deadline = time.time() + 120
    while not list(out.glob("part-*.parquet")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, err
    assert "run the same command again" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    kept = sum(pq.read_metadata(p).num_rows for p in out.glob("part-*.parquet"))  # whole fragments only
    assert 0 < kept < len(whole)
    assert not list(out.glob(".part-*"))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmfield",
            "sweep",
            "case1-safety-map",
            "--out",
            str(out),
            "--workers",
            "0",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    )
    assert f'"skipped": {kept}' in done.stdout
    assert table(out) == whole
    path, m = write_map(out, "swarm.formation.ring.radius", "min_distance", "swarm.formation.ring.speed")
    assert path.suffix == ".png" and path.stat().st_size > 0 and path.with_suffix(".json").is_file()
    assert m.values.shape == (9, 51) and m.line == 1.0
    grid = parse_radii("5:10:0.1")
    for speed in (8.0, 10.0):
        expected = rmin(load_scenario("case1", [f"swarm.formation.ring.speed={speed}"]), grid).r_min
        assert m.r_min[speed] == expected


def _free_port() -> int:
    return free_ports(1)


@pytest.mark.heavy
def test_same_rows_serial_local_clusters_and_an_external_scheduler(tmp_path, monkeypatch):
    """Serial, --workers 1, --workers 2, a LocalCluster of 3 processes and an external ``dask
    scheduler`` with two ``dask worker`` processes on 127.0.0.1 give identical datasets."""
    pytest.importorskip("distributed")
    from swarmfield.studies import cluster

    monkeypatch.setattr(cluster, "max_workers", lambda: 3)  # three processes even on fewer cores
    text = SHORT + "batch: 3\n"
    study = write(tmp_path, text)
    sweep(study, tmp_path / "serial", workers=0)
    reference = table(tmp_path / "serial")
    for n in (1, 2, 3):
        sweep(study, tmp_path / f"local{n}", workers=n)
        assert table(tmp_path / f"local{n}") == reference
    dask = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
    if dask is None:
        pytest.skip("the dask command is not installed beside this Python")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        dask,
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        report = sweep(study, tmp_path / "external", scheduler=address)
        assert report.executor.endswith(address)
        assert table(tmp_path / "external") == reference
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)


BAD = {
    "unknown key": ("scenario: case1\naxis: {}\n", "axis"),
    "malformed study file": ("[1, 2\n", "study: malformed YAML"),  # the study's, not a scenario field
    "empty axis": (
        "scenario: case1\naxes: {swarm.formation.ring.radius: {values: []}}\n",
        "axes.swarm.formation.ring.radius",
    ),
    "not a scenario key": (
        "scenario: case1\naxes: {swarm.formation.ring.radiuss: {values: [1.0]}}\n",
        "axes.swarm.formation.ring.radiuss",
    ),
    "step 0": ('scenario: case1\naxes: {swarm.formation.ring.radius: {grid: "5:6:0"}}\n', "grid"),
    "constraint on an unknown metric": (
        "scenario: case1\ntune:\n  parameters: {controller.k: {range: [1, 10]}}\n"
        "  objective: {metric: convergence_time}\n  constraints: ['min_distanc >= security_distance']\n",
        "tune.constraints[0]",
    ),
    "zip of unequal axes": (
        "scenario: case1\naxes:\n  controller.k: {values: [1.0, 2.0]}\n  swarm.formation.ring.radius: {values: [8.0]}\n"
        "zip: [[controller.k, swarm.formation.ring.radius]]\n",
        "zip[0]",
    ),
    "not YAML": ("scenario: [case1\n", "line"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_study_files_get_one_line(tmp_path, one_line_error, case):
    text, field = BAD[case]
    study = tmp_path.parent / f"{tmp_path.name}-study.yaml"
    study.write_text(text)
    one_line_error(["sweep", str(study), "--workers", "0"], field)


def test_an_unreachable_scheduler_gets_one_line(tmp_path, one_line_error):
    pytest.importorskip("distributed")
    study = tmp_path.parent / f"{tmp_path.name}-study.yaml"
    study.write_text(SHORT)
    line = one_line_error(["sweep", str(study), "--scheduler", f"tcp://127.0.0.1:{_free_port()}"], "--scheduler")
    assert "cannot reach" in line


@pytest.mark.heavy
def test_progress_bar_on_a_terminal_only(tmp_path):
    """A bar (runs done of total, failures, rate) under a terminal; piped and --json output unchanged."""
    study = write(tmp_path, SHORT + "batch: 2\n")
    seen = under_a_terminal(["sweep", str(study), "--out", str(tmp_path / "tty"), "--workers", "0"], tmp_path)
    assert "10/10" in seen and "failed" in seen and "/s" in seen  # the bar's columns
    piped = subprocess.run(
        [sys.executable, "-m", "swarmfield", "sweep", str(study), "--out", str(tmp_path / "pipe"), "--workers", "0"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert piped.stderr == "" and piped.stdout.count("\n") == 1 and piped.stdout.startswith("10 runs: 0 already done")
    as_json = under_a_terminal(
        ["sweep", str(study), "--out", str(tmp_path / "json"), "--workers", "0", "--json"], tmp_path
    )
    import json

    assert json.loads(as_json)["ok"] == 10  # nothing but the JSON, even at a terminal
    quiet = under_a_terminal(["sweep", str(study), "--out", str(tmp_path / "q"), "--workers", "0", "--quiet"], tmp_path)
    assert "10/10" not in quiet and quiet.strip().startswith("10 runs")


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dataset")
    study = folder / "s.yaml"
    study.write_text(SHORT.replace("set: {duration: 1.0}", "set: {duration: 0.3}"))
    sweep(study, folder / "s", workers=0)
    return folder / "s"


@pytest.mark.parametrize(
    "args, field",
    [
        (["--x", "controller.k", "--z", "min_distance"], "--x"),
        (["--x", "swarm.formation.ring.radius", "--z", "min_distanc"], "--z"),
        (["--x", "swarm.formation.ring.radius", "--y", "swarm.formation.ring.radius", "--z", "min_distance"], "--y"),
    ],
)
def test_bad_plot_options_get_one_line(small_dataset, one_line_error, args, field):
    one_line_error(["plot", str(small_dataset), *args], field)


def test_plot_of_a_folder_without_a_study_gets_one_line(tmp_path_factory, one_line_error):
    empty = tmp_path_factory.mktemp("nostudy")
    one_line_error(["plot", str(empty), "--x", "a", "--z", "min_distance"], "DIR")


def test_plot_curve_over_one_axis(small_dataset, tmp_path):
    from swarmfield.studies.maps import write_map

    path, m = write_map(small_dataset, "swarm.formation.ring.radius", "security_margin", out=tmp_path / "c.png")
    assert path.is_file() and m.values.shape == (5,) and m.line == 0.0
    assert (m.counts == 2).all()  # two speeds at each radius: the mean and its band
    assert m.r_min is not None and None in m.r_min


def test_plot_writes_an_interactive_map_that_opens_in_a_browser(small_dataset, tmp_path, browser):
    from browser import Page
    from swarmfield.studies.maps import write_map

    path, m = write_map(small_dataset, "swarm.formation.ring.radius", "min_distance", out=tmp_path / "c.png")
    page = Page(browser, path.with_suffix(".html"))
    assert page.traces() == {"map": 3}  # the band's two edges and the mean
    ys = page.evaluate("() => Array.from(document.getElementById('map')._fullData[2].y)")
    np.testing.assert_allclose(ys, m.values, rtol=1e-12)
    hover = page.evaluate("() => document.getElementById('map')._fullData[2].text[0]")
    assert "swarm.formation.ring.radius" in hover and "2 rows" in hover
    assert page.errors == []
    page.close()


def test_a_folder_of_other_columns_is_not_resumed(tmp_path):
    import json

    from swarmfield.errors import ScenarioError

    study = write(tmp_path, SHORT.replace("set: {duration: 1.0}", "set: {duration: 0.2}"))
    sweep(study, tmp_path / "out", workers=0)
    info = json.loads((tmp_path / "out" / "_study.json").read_text())
    info["columns"] = info["columns"][:-1]  # as if written by a swarmfield with one metric fewer
    (tmp_path / "out" / "_study.json").write_text(json.dumps(info))
    with pytest.raises(ScenarioError, match="other columns"):
        sweep(study, tmp_path / "out", workers=0)

"""One law, one file, everywhere: the law, vehicle and metric of docs/examples/extensions.py,
installed as a plugin (an entry point of a distribution that is not swarmfield), run through every
command that takes a law: compare, degrade, bench --laws, bench --batch, sweep, tune, falsify.

The plugin is a distribution's metadata on the path (a ``.dist-info`` folder with its
``entry_points.txt``, as pip leaves it) beside the example file: each command runs in a fresh
process that finds the components through :mod:`importlib.metadata`, as an installed package's are
found, with no registration line run by hand. Sizes and budgets are the smallest each command takes.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.heavy  # a fresh process per command, each its study's runs

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples" / "extensions.py"
MODULE = "swarmfield_example_plugin"
ENTRY_POINTS = f"""\
[swarmfield.laws]
soft_separation = {MODULE}:SoftSeparation

[swarmfield.vehicles]
draggy = {MODULE}:Draggy

[swarmfield.metrics]
peak_speed = {MODULE}:PeakSpeed
"""
SCENARIO = """\
name: plugin-scenario
duration: 0.3
dt: 0.001
swarm:
  formation: {ring: {count: 5, radius: 8.0, speed: 10.0}}
  security_distance: 1.0
  max_acceleration: 10.0
  vehicle: {type: draggy, drag: 0.8}
controller: {law: soft_separation, k: 5.0, params: {gain: 1.5, radius: 4.0}}
targets: [{velocity: [-5, -1, 0]}]
"""
STUDIES = {
    "sweep.yaml": "axes:\n  controller.k: {values: [4.0, 6.0]}\n",
    "tune.yaml": "tune:\n  parameters:\n    controller.k: {range: [2.0, 8.0]}\n"
    "  objective: {metric: peak_speed}\n  trials: 2\n",
    "falsify.yaml": "perturb:\n  position: {box: 0.2}\nfalsify:\n  space:\n    controller.k: [2.0, 8.0]\n  budget: 4\n",
}


@pytest.fixture(scope="module")
def plugin(tmp_path_factory) -> Path:
    """A folder with the plugin installed on its path, the scenario and the study files."""
    folder = tmp_path_factory.mktemp("plugin")
    site = folder / "site"
    info = site / "swarmfield_example_plugin-1.0.dist-info"
    info.mkdir(parents=True)
    shutil.copy(EXAMPLES, site / f"{MODULE}.py")
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: swarmfield-example-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    (folder / "scenario.yaml").write_text(SCENARIO)
    for name, body in STUDIES.items():
        (folder / name).write_text(f"scenario: scenario.yaml\nname: plugin-{name[:-5]}\nseed: 1\n{body}")
    return folder


def swarmfield(plugin: Path, *argv: str, installed: bool = True) -> subprocess.CompletedProcess:
    """``swarmfield ARGV`` in a fresh process in ``plugin``, the plugin on its path (or not)."""
    paths = [str(plugin / "site")] if installed else []
    paths += [str(ROOT / "src"), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    return subprocess.run(
        [sys.executable, "-m", "swarmfield", *argv], cwd=plugin, env=env, capture_output=True, text=True, timeout=600
    )


def ok(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    return proc.stdout


def rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_without_the_plugin_its_names_are_unknown_and_said_so(plugin):
    proc = swarmfield(plugin, "validate", "scenario.yaml", installed=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "soft_separation" in proc.stderr or "draggy" in proc.stderr


def test_a_plugin_that_does_not_load_is_one_line_naming_it(tmp_path):
    site = tmp_path / "site"
    info = site / "broken_plugin-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[swarmfield.metrics]\nbroken = no_such_module_here:Broken\n")
    proc = swarmfield(tmp_path, "run", "case1", "--set", "duration=0.01", "--json")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip()
    assert (
        "\n" not in line
        and "swarmfield.metrics: the plugin broken = 'no_such_module_here:Broken' does not load" in line
    )


def test_run_takes_the_plugins_law_vehicle_and_metric(plugin):
    values = json.loads(ok(swarmfield(plugin, "run", "scenario.yaml", "--json")))
    assert values["peak_speed"] == pytest.approx(10.0)  # the start's speed: draggy only slows down
    assert values["n_agents"] == 5


def test_compare_takes_the_plugins_law_and_tabulates_its_metric(plugin):
    argv = ["compare", "--laws", "soft_separation,thesis:sinusoidal", "--scenarios", "case1_r8"]
    ok(swarmfield(plugin, *argv, "--safety", "none", "--out", "cmp", "--quiet"))
    table = rows(plugin / "cmp" / "comparison.csv")
    assert [r["law"] for r in table] == ["soft_separation", "thesis:sinusoidal"]
    assert all(float(r["peak_speed"]) >= 10.0 for r in table)  # the plugin's metric, a column
    assert "--set controller.law=soft_separation" in table[0]["overrides"]


def test_degrade_takes_the_plugins_law(plugin):
    argv = ["degrade", "scenario.yaml", "--laws", "soft_separation", "--position-noise", "0.1"]
    argv += ["--velocity-noise", "none", "--latency", "none", "--loss", "none", "--out", "deg", "--quiet"]
    ok(swarmfield(plugin, *argv))
    table = rows(plugin / "deg" / "degrade.csv")
    assert [(r["law"], r["factor"]) for r in table] == [
        ("soft_separation", "none"),
        ("soft_separation", "position_noise"),
    ]
    assert all(r["peak_speed"] for r in table)


def test_bench_laws_times_the_plugins_law_in_its_own_worker_process(plugin):
    argv = ["bench", "--sizes", "2", "--steps", "1", "--no-baseline", "--laws", "--law-sizes", "8"]
    report = json.loads(ok(swarmfield(plugin, *argv, "--law-names", "soft_separation", "--json")))
    got = [(r["law"], r["safety"], r["n"]) for r in report["laws"]]
    assert got == [("soft_separation", "none", 8), ("soft_separation", "cbf", 8)]
    assert all(r["s_per_step"] > 0 for r in report["laws"])


def test_bench_batch_takes_the_plugins_law(plugin):
    argv = ["bench", "--sizes", "2", "--steps", "1", "--no-baseline", "--batch", "--runs", "2", "--workers", "1"]
    report = json.loads(ok(swarmfield(plugin, *argv, "--batch-laws", "soft_separation", "--json")))
    laws = report["batch"]["laws"]
    assert [(r["law"], r["safety"], r["runs"]) for r in laws] == [("soft_separation", "none", 2)]
    assert laws[0]["runs_per_second"] > 0


def test_sweep_runs_the_plugins_scenario_and_keeps_its_metric(plugin):
    ok(swarmfield(plugin, "sweep", "sweep.yaml", "--out", "sw", "--workers", "0", "--quiet"))
    table = pq.read_table(next((plugin / "sw").glob("part-*.parquet"))).to_pylist()
    assert sorted(r["controller.k"] for r in table) == [4.0, 6.0]
    assert all(r["status"] == "ok" and r["peak_speed"] == pytest.approx(10.0) for r in table)


def test_tune_optimises_the_plugins_metric(plugin):
    ok(swarmfield(plugin, "tune", "tune.yaml", "--out", "tu", "--workers", "0", "--quiet"))
    trials = pq.read_table(plugin / "tu" / "trials.parquet").to_pylist()
    assert len(trials) == 2 and all(t["peak_speed (mean)"] == pytest.approx(10.0) for t in trials)
    assert "law: soft_separation" in (plugin / "tu" / "best.yaml").read_text()


def test_falsify_searches_the_plugins_law(plugin):
    ok(swarmfield(plugin, "falsify", "falsify.yaml", "--out", "fa", "--workers", "0", "--quiet"))
    report = json.loads((plugin / "fa" / "falsify.json").read_text())
    assert report["budget"] == 4 and report["complete"]
    assert "law: soft_separation" in (plugin / "fa" / "counterexample.yaml").read_text()

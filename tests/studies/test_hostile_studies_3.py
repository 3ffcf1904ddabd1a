"""Hostile inputs to plot and to a resumed sweep: a mixed-validity axis is drawn where it is
numeric, a non-numeric axis is one line naming it, and fragments of another schema are refused."""

from __future__ import annotations

import pytest

from swarmfield.cli import main

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

MIXED = """\
scenario: case1
seed: 7
set: {duration: 0.2}
axes:
  controller.k: {values: [5, abc, -1]}
"""
VECTOR = """\
scenario: case1
seed: 7
set: {duration: 0.2}
axes:
  targets.0.velocity: {values: [[-5, -1, 0], [-4, -1, 0]]}
"""
PLAIN = """\
scenario: case1
seed: 7
set: {duration: 0.2}
axes:
  swarm.formation.ring.radius: {values: [5.0, 6.0]}
"""


def _swept(tmp_path, text, name="s"):
    study = tmp_path / f"{name}.yaml"
    study.write_text(text)
    out = tmp_path / name
    assert main(["sweep", str(study), "--out", str(out), "--workers", "0", "--quiet"]) in (0, 1)  # 1: a run failed
    return study, out


def test_plot_draws_the_numeric_points_of_a_mixed_axis(tmp_path, capsys):
    from swarmfield.studies.maps import study_map

    _, out = _swept(tmp_path, MIXED)
    capsys.readouterr()
    got = study_map(out, "controller.k", "min_distance")
    assert set(got.xs.tolist()) <= {5.0, -1.0} and 5.0 in got.xs.tolist()
    assert got.errors + got.dropped >= 1  # the run at "abc" is counted, not drawn
    assert main(["plot", str(out), "--x", "controller.k", "--z", "min_distance"]) == 0
    assert "Traceback" not in capsys.readouterr().err


def test_plot_of_an_axis_with_no_number_is_one_line_naming_the_axis(tmp_path, capsys, refused):
    _, out = _swept(tmp_path, VECTOR)
    capsys.readouterr()
    line = refused(["plot", out, "--x", "targets.0.velocity", "--z", "min_distance"], "--x", tmp_path)
    assert "'targets.0.velocity'" in line, line


@pytest.mark.parametrize("damage", ["extra-column", "metric-as-text"])
def test_resume_refuses_a_fragment_of_another_schema_naming_it(tmp_path, capsys, refused, damage):
    study, out = _swept(tmp_path, PLAIN)
    part = sorted(out.glob("part-*.parquet"))[0]
    table = pq.read_table(part)
    metadata = table.schema.metadata
    columns = table.to_pydict()
    if damage == "extra-column":
        columns["extra"] = [1] * table.num_rows
    else:
        columns["min_distance"] = ["abc"] * table.num_rows
    pq.write_table(pa.table(columns).replace_schema_metadata(metadata), part)
    capsys.readouterr()
    line = refused(["sweep", study, "--out", out, "--workers", "0", "--quiet"], "--out", tmp_path, part.name)
    assert "delete it" in line and "columns" in line, line


TUNE = """\
scenario: case1
seed: 7
set: {duration: 0.2}
tune:
  parameters: {controller.k: {range: [1.0, 9.0]}}
  objective: {metric: min_distance, direction: maximize}
  trials: TRIALS
"""
FALSIFY = """\
scenario: case1
set: {duration: 0.3}
perturb: {position: {box: 0.5}}
falsify: {budget: BUDGET, baseline: false}
"""


@pytest.mark.parametrize(
    ("text", "extra", "field"),
    [
        (TUNE.replace("TRIALS", "100000000000"), [], "tune.trials"),
        (TUNE.replace("TRIALS", "2"), ["--trials", "100000000000"], "--trials"),
        (FALSIFY.replace("BUDGET", "100000000000"), [], "falsify.budget"),
        (FALSIFY.replace("BUDGET", "8"), ["--budget", "5000001"], "--budget"),
    ],
    ids=["tune-file", "tune-option", "falsify-file", "falsify-option"],
)
def test_trials_and_budgets_are_capped_as_a_sweeps_runs(tmp_path, refused, text, extra, field):
    pytest.importorskip("optuna")
    (tmp_path / "s.yaml").write_text(text)
    command = "tune" if "tune:" in text else "falsify"
    argv = [command, tmp_path / "s.yaml", "--out", tmp_path / "o", "--workers", "0", *extra]
    line = refused(argv, field, tmp_path)
    assert "5000000" in line.replace(",", ""), line

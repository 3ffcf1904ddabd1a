"""Every subcommand, as a user runs it."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from swarmfield.cli import main
from swarmfield.record.result import read_trajectory
from swarmfield.scenario.load import load_scenario

RUN_KEYS = {
    "convergence_time",
    "min_distance",
    "min_distance_time",
    "min_distance_pair",
    "security_violation",
    "min_obstacle_distance",
    "obstacle_violation",
    "control_effort",
    "saturated_fraction",
    "lyapunov_nonincreasing",
}


def _json(argv, capsys):
    assert main(argv) == 0
    out = capsys.readouterr().out
    return json.loads(out)  # exactly one JSON object, nothing else


def test_run_json_keys_and_types(capsys):
    d = _json(["run", "obstacles", "--json", "--per-agent"], capsys)
    assert RUN_KEYS <= set(d)
    assert isinstance(d["convergence_time"], float)
    assert d["min_distance_pair"] == [0, 1]
    assert len(d["control_effort"]) == 2 and len(d["saturated_fraction"]) == 2
    assert isinstance(d["min_obstacle_distance"], float)
    assert isinstance(d["security_violation"], bool) and isinstance(d["lyapunov_nonincreasing"], bool)


def test_run_set_changes_the_run(capsys):
    base = _json(["run", "case1", "--json", "--set", "duration=3"], capsys)
    other = _json(
        [
            "run",
            "case1",
            "--json",
            "--set",
            "duration=3",
            "--set",
            "controller.repulsive.type=gaussian",
            "--set",
            "swarm.formation.ring.radius=9.5",
        ],
        capsys,
    )
    assert base["min_distance"] != other["min_distance"]
    assert other["security_violation"] is False  # r = 9.5 m is safe for gaussian (see the report)
    assert base["min_obstacle_distance"] is None


def test_run_human_summary(capsys):
    assert main(["run", "case1", "--set", "duration=3"]) == 0
    out = capsys.readouterr().out
    assert "convergence_time" in out and "min_distance" in out


def test_run_out_writes_trajectory_metrics_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    d = _json(["run", "case2", "--json", "--out", str(out)], capsys)
    names = {p.name for p in out.iterdir()}
    assert {
        "trajectory.parquet",
        "metrics.json",
        "scenario.yaml",
        "trajectories.png",
        "distances.png",
        "velocities.png",
        "control.png",
        "potential.png",
        "initial.png",
    } <= names
    assert json.loads((out / "metrics.json").read_text()) == {"complete": True, **d}
    assert "control_effort" not in d  # per agent: in agents.parquet, and in --json with --per-agent
    agents = pq.read_table(out / "agents.parquet").to_pydict()
    assert agents["agent"] == [0, 1, 2, 3, 4] and len(agents["control_effort"]) == 5
    full = _json(["run", "case2", "--json", "--per-agent"], capsys)
    assert full["control_effort"] == agents["control_effort"] and {k: full[k] for k in d} == d
    table, scenario_yaml, versions = read_trajectory(out / "trajectory.parquet")
    scn = load_scenario(yaml.safe_load(scenario_yaml))
    assert scn.name == "case2" and versions["swarmfield"]
    n_samples = round(scn.duration / scn.dt) + 1
    assert table.num_rows == n_samples * 5
    t = table.column("t").to_numpy()
    assert t[0] == 0.0 and t[-1] == pytest.approx(scn.duration)
    assert set(table.column("target_index").to_numpy()) == {0, 1}
    # the file's positions give the metrics' minimum distance back
    x = np.stack([table.column(c).to_numpy() for c in "xyz"], axis=1).reshape(n_samples, 5, 3)
    dist = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1) + np.eye(5) * 1e9
    assert dist.min() == pytest.approx(d["min_distance"], rel=1e-12)


def test_rmin_json(capsys):
    d = _json(
        ["rmin", "case1", "--radii", "7.5:9:0.5", "--json", "--set", "controller.repulsive.type=gradient"], capsys
    )
    assert d["radii"] == [7.5, 8.0, 8.5, 9.0]
    assert len(d["min_distance"]) == 4
    assert d["r_min"] == 8.0  # the report's value for the gradient law


def test_rmin_human(capsys):
    assert main(["rmin", "case1", "--radii", "8:9:1"]) == 0
    assert "r_min" in capsys.readouterr().out


def test_validate(capsys):
    assert main(["validate", "case2"]) == 0
    assert "valid" in capsys.readouterr().out


def test_scenarios_and_show_roundtrip(tmp_path, capsys):
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    for name in ("case1", "case2", "obstacles"):
        assert name in listing
        assert main(["show", name]) == 0
        text = capsys.readouterr().out
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        assert load_scenario(path) == load_scenario(name)


def test_show_unknown(capsys):
    assert main(["show", "nope"]) == 2
    assert "no built-in scenario 'nope'" in capsys.readouterr().err


@pytest.mark.heavy
def test_reproduce_quick(tmp_path, capsys, request):
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    assert (out / "report.html").is_file()
    from swarmfield.reproduction.reproduce import OWN
    from swarmfield.view.manifest import foreign_files

    assert foreign_files(out, OWN) == []  # all its own: a second reproduce replaces it without --force
    report = (out / "report.md").read_text()
    for text in (
        "Table 2.1",
        "1.7896",
        "2.19",
        "r_min",
        "step size",
        "Case II",
        "Obstacles",
        "number of agents",
        "Discussion",
    ):
        assert text in report
    pngs = {p.name for p in out.glob("*.png")}
    for k in range(1, 13):
        assert any(name.startswith(f"fig2_{k:02d}") for name in pngs), k
    # last, as it may skip where no browser is installed: report.html in a real Chromium
    from browser import check_reproduction_report

    check_reproduction_report(request.getfixturevalue("browser"), out)


def test_human_summary_of_a_large_swarm_is_short(capsys):
    assert (
        main(
            [
                "run",
                "case1",
                "--set",
                "swarm.formation={lattice: {shape: [5, 5], spacing: 3.0}}",
                "--set",
                "duration=0.2",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "min " in out and "mean " in out and "max " in out


def test_version(capsys):
    from swarmfield.version import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"swarmfield {__version__}"


def test_scenarios_lists_the_built_ins_and_compares_names(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("case1", "million", "case1_r8", "obstacles_v5", "lattices_90"):
        assert name in out
    assert "* case1_r5" in out and "  lattices_90" in out  # the default matrix is starred, the large one not


def test_compare_runs_the_small_matrix_unless_asked(monkeypatch, tmp_path):
    import swarmfield.studies.compare as compare_mod

    seen = {}
    monkeypatch.setattr(
        compare_mod, "compare", lambda laws, scenarios, safety, out, log, progress, **_: seen.update(s=scenarios)
    )
    assert main(["compare", "--out", str(tmp_path / "c")]) == 0
    assert tuple(seen["s"]) == compare_mod.DEFAULT_SCENARIOS
    assert "lattices_90" not in seen["s"] and "head_on" not in seen["s"]
    assert main(["compare", "--scenarios", "all", "--out", str(tmp_path / "c")]) == 0
    assert tuple(seen["s"]) == tuple(compare_mod.SCENARIOS)


def test_compare_takes_each_law_once_and_refuses_an_empty_list(monkeypatch, tmp_path, capsys):
    import swarmfield.studies.compare as compare_mod

    seen = {}
    monkeypatch.setattr(
        compare_mod,
        "compare",
        lambda laws, scenarios, safety, out, log, progress, **_: seen.update(l=laws, s=scenarios),
    )
    assert main(["compare", "--laws", "thesis,thesis", "--laws", "thesis", "--out", str(tmp_path / "c")]) == 0
    assert list(seen["l"]) == ["thesis"]
    for option in ("--laws=", "--scenarios=", "--safety= , "):
        seen.clear()
        assert main(["compare", option, "--out", str(tmp_path / "d")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and option.split("=")[0] in err[0] and "at least one name" in err[0], err
        assert not seen  # nothing ran


def test_floats_are_rounded_for_display_and_whole_in_json(capsys):
    from swarmfield.cli.app import _fmt

    assert _fmt(2.1550000000000002) == "2.155"
    assert _fmt({"t": 0.30000000000000004, "pairs": [[0, 1]]}) == "{t: 0.3, pairs: [[0, 1]]}"
    assert _fmt(list(range(465))).startswith("465: 0, 1, 2, ...")

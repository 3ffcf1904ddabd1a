"""Studies under hostile input, continued: --force beside the user's files, storage paths from a
study file, damaged or shared tune storage, falsify's searches that cannot succeed, tampered
datasets, and figure paths that cannot be written.

Each refusal is one line on stderr naming the field, exit 2, and nothing written or changed on disk.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from swarmfield.cli import main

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
  objective: {metric: min_distance, direction: maximize}
  trials: 2
"""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A finished sweep of SMALL (the study file beside it), copied by each test that changes it."""
    from swarmfield.studies.sweep import sweep

    root = tmp_path_factory.mktemp("hostile2")
    (root / "s.yaml").write_text(SMALL)
    sweep(root / "s.yaml", root / "s", workers=0)
    return root


def _copy(dataset: Path, tmp_path: Path) -> tuple[Path, Path]:
    shutil.copy(dataset / "s.yaml", tmp_path / "s.yaml")
    shutil.copytree(dataset / "s", tmp_path / "s")
    return tmp_path / "s.yaml", tmp_path / "s"


# --- --force replaces a study's files, never the user's ---------------------------------------


def test_sweep_force_refuses_a_folder_with_the_users_files(tmp_path, refused):
    (tmp_path / "s.yaml").write_text(SMALL)
    out = tmp_path / "out"
    (out / "sub").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    (out / "sub" / "data.csv").write_text("1,2")
    refused(["sweep", tmp_path / "s.yaml", "--out", out, "--workers", "0", "--force"], "--out", tmp_path, "notes.txt")
    line = refused(["sweep", tmp_path / "s.yaml", "--out", out, "--workers", "0"], "--out", tmp_path, "sub/")
    assert "--force" not in line  # --force would not help: it is not offered


@pytest.mark.parametrize(
    "command",
    [["compare", "--scenarios", "case1_r8", "--laws", "thesis:sinusoidal", "--safety", "none", "--quiet"],
     ["degrade", "case1", "--laws", "thesis", "--quiet"]],
)  # fmt: skip
def test_another_commands_force_never_replaces_a_study(dataset, tmp_path, refused, command):
    _, out = _copy(dataset, tmp_path)
    refused([*command, "--out", out, "--force"], "--out", tmp_path, "holds a study's record", "_study.json")


def test_sweep_force_replaces_a_studys_own_files(dataset, tmp_path, capsys):
    study, out = _copy(dataset, tmp_path)
    (out / "_plots").mkdir()
    (out / "_plots" / "old.png").write_bytes(b"x")
    stale = out / "part-zzzz.parquet"
    shutil.copy(next(out.glob("part-*.parquet")), stale)
    assert main(["sweep", str(study), "--out", str(out), "--workers", "0", "--force", "--quiet"]) == 0
    assert "0 already done" in capsys.readouterr().out
    assert not stale.exists() and not (out / "_plots").exists()


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("part-0.parquet", None),  # a pyarrow dataset of the user's: its files are named as a sweep's
        ("part-mine.parquet", b"x"),
        ("best.yaml", b"mine: 1\n"),
        ("_plots/mychart.png", b"png"),
    ],
)
def test_sweep_force_never_takes_the_users_files_for_a_studys_by_their_names(tmp_path, refused, name, content):
    (tmp_path / "s.yaml").write_text(SMALL)
    out = tmp_path / "out"
    (out / "_plots").mkdir(parents=True)
    if content is None:
        pq.write_table(pa.table({"a": [1, 2, 3]}), out / name)
    else:
        (out / name).write_bytes(content)
    before = (out / name).read_bytes()
    for force in ([], ["--force"]):
        line = refused(["sweep", tmp_path / "s.yaml", "--out", out, "--workers", "0", *force], "--out", tmp_path)
        assert "no study record" in line
    assert (out / name).read_bytes() == before


def test_sweep_force_refuses_a_users_parquet_file_in_a_studys_folder(dataset, tmp_path, refused):
    study, out = _copy(dataset, tmp_path)
    pq.write_table(pa.table({"a": [1]}), out / "part-mine.parquet")
    line = refused(["sweep", study, "--out", out, "--workers", "0", "--force"], "--out", tmp_path, "part-mine.parquet")
    assert "not a sweep's whole fragments" in line
    assert (out / "part-mine.parquet").exists()


def test_tune_force_keeps_the_users_files(tmp_path, refused):
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    refused(["tune", tmp_path / "t.yaml", "--out", out, "--workers", "0", "--force"], "--out", tmp_path, "notes.txt")


# --- tune storage: where a study file may write, a damaged storage, two tunes on one folder -----


@pytest.mark.parametrize("path", ["//tmp/elsewhere.db", "/../../relative.db", "/sub/x.db", "/.."])
def test_a_study_files_sqlite_storage_stays_inside_out(tmp_path, refused, path):
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE + f'  storage: "sqlite://{path}"\n')
    out = tmp_path / "out"
    refused(["tune", tmp_path / "t.yaml", "--out", out, "--workers", "0"], "tune.storage", tmp_path, "--storage")
    assert not out.exists()


def test_a_study_files_sqlite_file_name_is_kept_in_out(tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    from swarmfield.studies.tune_storage import file_storage

    monkeypatch.chdir(tmp_path)
    assert file_storage("sqlite:///mine.db", tmp_path / "o") == f"sqlite:///{(tmp_path / 'o' / 'mine.db').resolve()}"
    assert file_storage("postgresql://u@h/db", tmp_path / "o") == "postgresql://u@h/db"


def test_a_storage_password_is_never_printed(tmp_path, refused):
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE + '  storage: "postgresql://user:s3cret@127.0.0.1:1/db"\n')
    line = refused(["tune", tmp_path / "t.yaml", "--out", tmp_path / "o", "--workers", "0"], "tune.storage", tmp_path)
    assert "s3cret" not in line and "user:***@" in line


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    pytest.importorskip("optuna")
    from swarmfield.studies.tune import tune

    root = tmp_path_factory.mktemp("tuned")
    (root / "t.yaml").write_text(TUNE)
    tune(root / "t.yaml", root / "t", workers=0)
    return root


@pytest.mark.parametrize("damage", ["empty", "drop trials", "drop studies"])
def test_a_damaged_tune_storage_is_refused_not_restarted(tuned, tmp_path, refused, damage):
    shutil.copy(tuned / "t.yaml", tmp_path / "t.yaml")
    shutil.copytree(tuned / "t", tmp_path / "t")
    db = tmp_path / "t" / "optuna.db"
    if damage == "empty":
        db.write_bytes(b"")
    else:
        con = sqlite3.connect(db)
        con.execute("PRAGMA foreign_keys = OFF")
        con.execute(f"DROP TABLE {damage.split()[1]}")
        con.commit()
        con.close()
    refused(
        ["tune", tmp_path / "t.yaml", "--out", tmp_path / "t", "--workers", "0", "--trials", "3"],
        "tune.storage",
        tmp_path,
        "--force",
    )


def test_a_second_tune_on_one_folder_is_refused_in_one_line(tuned, tmp_path, refused):
    from swarmfield.view.output import output_lock

    shutil.copy(tuned / "t.yaml", tmp_path / "t.yaml")
    out = tmp_path / "fresh"
    holder = subprocess.Popen(  # another process holds the folder's lock, as a running tune does
        [
            sys.executable,
            "-c",
            "import sys,time;from swarmfield.view.output import output_lock\n"
            "with output_lock(sys.argv[1], 'tune'):\n print('held', flush=True); time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        refused(
            ["tune", tmp_path / "t.yaml", "--out", out, "--workers", "0"], "--out", tmp_path, "being written by a tune"
        )
    finally:
        holder.kill()
        holder.wait()
    with output_lock(out):  # released with its process
        pass


# --- falsify: what cannot be searched is refused; a search never reports better than it saw ----

FALSIFY = """\
scenario: case1
set: {duration: 0.3}
perturb: {position: {box: 0.5}}
falsify: {budget: 4, baseline: false}
"""


@pytest.mark.parametrize(
    "extra, field, word",
    [
        ('  stl: "always[0:1e400] (margin >= 0)"', "falsify.stl", "1e400"),
        ('  stl: "always[0:1e6] (margin >= 0)"', "falsify.stl", "duration"),
        ("  space: {swarm.formation.ring.speed: [-100, 1e300]}", "falsify.space.swarm.formation.ring.speed", "1e+06"),
        ("  space: {controller.k: [1, 2e6]}", "falsify.space.controller.k", "within"),
    ],
)
def test_falsify_refuses_what_no_run_can_evaluate(tmp_path, refused, extra, field, word):
    pytest.importorskip("cma")
    pytest.importorskip("rtamt")
    text = FALSIFY.replace(
        "falsify: {budget: 4, baseline: false}", "falsify:\n  budget: 4\n  baseline: false\n" + extra
    )
    (tmp_path / "f.yaml").write_text(text)
    out = tmp_path / "out"
    refused(["falsify", tmp_path / "f.yaml", "--out", out, "--workers", "0"], field, tmp_path, word)
    assert not out.exists()


def test_falsify_refuses_a_study_whose_own_point_fails(tmp_path, refused, monkeypatch):
    pytest.importorskip("cma")
    from swarmfield.studies import falsify as mod

    def failing(self, Z, method):  # every run errors, as an STL that cannot be evaluated makes them
        self.log.extend({"method": method, "robustness": None, "status": "error", "message": "boom"} for _ in Z)
        return [float("nan")] * len(Z)

    monkeypatch.setattr(mod._Evaluator, "__call__", failing)
    (tmp_path / "f.yaml").write_text(FALSIFY)
    refused(["falsify", tmp_path / "f.yaml", "--out", tmp_path / "o", "--workers", "0"], "falsify", tmp_path, "boom")
    assert not (tmp_path / "o").exists()


def test_cmaes_never_reports_better_than_its_start():
    from swarmfield.studies.falsify import _summary

    def entry(method, rob):
        return {"method": method, "robustness": rob, "status": "ok", "message": None, "params": {"k": rob}}

    log = [
        entry("nominal", -0.289),
        entry("cmaes", 7.44),
        entry("cmaes", 3.0),
        {**entry("cmaes", None), "status": "error"},
    ]
    got = _summary(log, "cmaes", start=True)
    assert got["worst_margin"] == -0.289 and got["violation_found"] and got["worst_is_start"]
    assert got["_worst"]["method"] == "nominal" and got["evaluations"] == 3 and got["failed"] == 1
    none = _summary([entry("nominal", None), {**entry("cmaes", None), "status": "error", "message": "x"}], "cmaes")
    assert none["worst_margin"] is None and not none["violation_found"] and none["first_failure"] == "x"


# --- compare: when the only law asked for cannot run ---------------------------------------------


def test_compare_of_orca_pyrvo_alone_without_pyrvo_is_refused(tmp_path, refused, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrvo", None)  # as if it were not installed
    out = tmp_path / "c"
    argv = ["compare", "--laws", "orca_pyrvo", "--scenarios", "case1_r8", "--safety", "none", "--out", out, "--quiet"]
    refused(argv, "orca_pyrvo", tmp_path, "pip install")
    assert not out.exists()


# --- plot: a figure path that cannot be written ------------------------------------------------


@pytest.mark.parametrize("where", ["a folder", "below a file", "unwritable"])
def test_plot_to_a_path_it_cannot_write_is_one_line(dataset, tmp_path, refused, where):
    _, folder = _copy(dataset, tmp_path)
    if where == "a folder":
        target = tmp_path / "adir.png"
        target.mkdir()
    elif where == "below a file":
        (tmp_path / "afile").write_text("x")
        target = tmp_path / "afile" / "p.png"
    else:
        target = Path("/proc/p.png")
    argv = ["plot", folder, "--x", "swarm.formation.ring.radius", "--z", "min_distance", "--out", target]
    refused(argv, "--out", tmp_path)


# --- tampered datasets: rows and records that are not the study's -------------------------------


def _tamper(folder: Path, name: str, **changes) -> None:
    """A fragment copied from one of ``folder``'s, its rows changed as ``changes`` (column -> value)."""
    table = pq.read_table(next(folder.glob("part-*.parquet")))
    for column, value in changes.items():
        i = table.schema.get_field_index(column)
        table = table.set_column(i, table.schema.field(i), pa.array([value] * len(table), table.schema.field(i).type))
    pq.write_table(table, folder / f"part-{name}.parquet")


PLOT = ["--x", "swarm.formation.ring.radius", "--z", "min_distance"]


@pytest.mark.parametrize(
    "changes, word",
    [
        ({"run": "00000000deadbeef", "swarm.formation.ring.radius": 99.0, "min_distance": -5.0}, "does not plan"),
        ({}, "again"),  # the same rows twice
        ({"swarm.formation.ring.radius": 99.0}, "other axis values"),
    ],
)
def test_rows_that_are_not_the_studys_are_refused(dataset, tmp_path, refused, changes, word):
    study, folder = _copy(dataset, tmp_path)
    if "run" in changes or not changes:
        _tamper(folder, "zz-copied", **changes)
    else:  # an edited fragment, in place
        victim = next(folder.glob("part-*.parquet"))
        _tamper(folder, "tmp", **changes)
        (folder / "part-tmp.parquet").replace(victim)
    refused(["plot", folder, *PLOT], "DIR", tmp_path, word)
    refused(["sweep", study, "--out", folder, "--workers", "0"], "--out", tmp_path, word, "delete it")


@pytest.mark.parametrize(
    "edit, word",
    [
        ({"runs": 10**30}, "runs"),
        ({"runs": -1}, "runs"),
        ({"runs": 9}, "plans 10"),
        ({"axes": ["controller.k"]}, "axes"),
        ({"fingerprint": "0" * 64}, "fingerprint"),
    ],
)
def test_a_study_record_that_does_not_describe_its_study_is_refused(dataset, tmp_path, refused, edit, word):
    _, folder = _copy(dataset, tmp_path)
    record = folder / "_study.json"
    record.write_text(json.dumps({**json.loads(record.read_text()), **edit}))
    refused(["plot", folder, *PLOT], "DIR", tmp_path, word)


def test_a_fragment_of_other_columns_is_named_and_no_force_advised(dataset, tmp_path, refused):
    import pyarrow.parquet as pq

    _, folder = _copy(dataset, tmp_path)
    victim = sorted(folder.glob("part-*.parquet"))[-1]
    pq.write_table(pq.read_table(victim).drop_columns(["min_distance"]), victim)
    line = refused(["plot", folder, *PLOT], "DIR", tmp_path, victim.name, "delete")
    assert "--force" not in line and "\\n" not in line


# --- study files that are not what they seem -------------------------------------------------------


def test_a_folder_or_a_device_as_the_study_file_is_named_so(tmp_path, refused):
    (tmp_path / "z.yaml").symlink_to("/dev/zero")
    refused(["sweep", tmp_path, "--out", tmp_path / "o", "--workers", "0"], "study", tmp_path, "is a directory")
    refused(
        ["sweep", tmp_path / "z.yaml", "--out", tmp_path / "o", "--workers", "0"],
        "study",
        tmp_path,
        "is a character device",
    )


def test_a_study_file_as_a_studys_scenario_is_named_so(tmp_path, refused):
    (tmp_path / "inner.yaml").write_text(SMALL)
    (tmp_path / "outer.yaml").write_text("scenario: inner.yaml\naxes: {controller.k: {values: [1, 2]}}\n")
    refused(
        ["sweep", tmp_path / "outer.yaml", "--out", tmp_path / "o", "--workers", "0"],
        "scenario",
        tmp_path,
        "study file",
    )


def test_an_axis_no_value_of_which_is_valid_is_refused_up_front(tmp_path, refused):
    (tmp_path / "s.yaml").write_text(
        "scenario: case1\nset: {duration: 0.2}\naxes: {controller.k: {values: [abc, def]}}\n"
    )
    refused(
        ["sweep", tmp_path / "s.yaml", "--out", tmp_path / "o", "--workers", "0"],
        "axes.controller.k",
        tmp_path,
        "every run",
    )
    assert not (tmp_path / "o").exists()


def test_a_damaged_tune_record_advises_the_same_command(tuned, tmp_path, refused):
    shutil.copy(tuned / "t.yaml", tmp_path / "t.yaml")
    shutil.copytree(tuned / "t", tmp_path / "t")
    (tmp_path / "t" / "_study.json").write_text("{")
    line = refused(
        ["tune", tmp_path / "t.yaml", "--out", tmp_path / "t", "--workers", "0"], "--out", tmp_path, "same command"
    )
    assert "sweep" not in line


def test_a_tune_whose_every_trial_fails_says_why(tmp_path, capsys):
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE.replace("min_distance, direction: maximize", "convergence_time"))
    # nothing to use is no success: exit 1, one line on stderr (stdout keeps the report)
    assert main(["tune", str(tmp_path / "t.yaml"), "--out", str(tmp_path / "t"), "--workers", "0", "--quiet"]) == 1
    captured = capsys.readouterr()
    out = captured.out
    assert "0 of 2 trials complete" in out and "no trial completed: convergence_time has no value" in out
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "tune: no trial completed" in err[0] and "best.yaml" in err[0], err


def test_a_tune_with_no_feasible_trial_exits_1(tmp_path, capsys):
    pytest.importorskip("optuna")
    study = TUNE.replace("  trials: 2\n", "  constraints: ['min_distance >= 1000']\n  trials: 2\n")
    (tmp_path / "t.yaml").write_text(study)
    argv = ["tune", str(tmp_path / "t.yaml"), "--out", str(tmp_path / "t"), "--workers", "0", "--quiet"]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no trial was feasible (2 of 2 complete, 0 feasible)" in err[0], err
    assert not (tmp_path / "t" / "best.yaml").exists()
    assert main([*argv, "--json"]) == 1  # --json says the same by its exit code


def test_a_sweep_with_failed_runs_exits_1_stating_the_count(tmp_path, capsys):
    study = 'scenario: case1\nset: {duration: 0.2}\naxes:\n  controller.k: {values: [1, "abc"]}\n'
    (tmp_path / "s.yaml").write_text(study)
    argv = ["sweep", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "s"), "--workers", "0", "--quiet"]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "1 ok, 1 failed now" in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "sweep: 1 of 2 runs failed" in err[0], err


def test_sweep_force_keeps_the_users_file_inside_plots(dataset, tmp_path, refused):
    study, out = _copy(dataset, tmp_path)
    (out / "_plots").mkdir()
    (out / "_plots" / "min_distance.png").write_bytes(b"x")
    (out / "_plots" / "my-notes.txt").write_text("mine")
    refused(["sweep", study, "--out", out, "--workers", "0", "--force"], "--out", tmp_path, "_plots/my-notes.txt")


# --- interrupted compare, degrade and reproduce keep what they finished -------------------------


def _stop_on_call(n: int, real):
    """``real``, but the ``n``-th call is a Ctrl-C (as a SIGINT in the middle of that cell)."""
    calls = []

    def wrapped(*a, **k):
        calls.append(1)
        if len(calls) == n:
            raise KeyboardInterrupt
        return real(*a, **k)

    return wrapped


def _interrupted_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert "run the same command again" in err[0] and " t = " not in err[0], err[0]
    return err[0]


def test_an_interrupted_compare_keeps_its_finished_cells(tmp_path, capsys, monkeypatch):
    from swarmfield.studies import compare as mod

    monkeypatch.setattr(mod, "_run_cell", _stop_on_call(2, mod._run_cell))
    out = tmp_path / "c"
    argv = ["compare", "--laws", "thesis:sinusoidal", "--scenarios", "case1_r8", "--safety", "none,cbf", "--out", out]
    assert main([str(a) for a in [*argv, "--quiet"]]) == 130
    assert "1 finished cells of 2" in _interrupted_line(capsys)
    md = (out / "comparison.md").read_text()
    assert "Partial: interrupted after 1 of 2 cells" in md and (out / "comparison.csv").read_text().count("\n") == 2
    monkeypatch.undo()  # the same command again replaces the partial folder
    assert main([str(a) for a in [*argv, "--quiet"]]) == 0
    assert "Partial" not in (out / "comparison.md").read_text()


def test_a_compare_interrupted_before_any_cell_writes_nothing(tmp_path, capsys, monkeypatch):
    from swarmfield.studies import compare as mod

    monkeypatch.setattr(mod, "_run_cell", _stop_on_call(1, mod._run_cell))
    out = tmp_path / "c"
    argv = ["compare", "--laws", "thesis:sinusoidal", "--scenarios", "case1_r8", "--safety", "none", "--out", out]
    assert main([str(a) for a in [*argv, "--quiet"]]) == 130
    assert "nothing was written" in _interrupted_line(capsys) and not out.exists()


def test_an_interrupted_degrade_keeps_its_finished_runs(tmp_path, capsys, monkeypatch):
    from swarmfield.studies import degrade as mod

    monkeypatch.setattr(mod, "simulate", _stop_on_call(3, mod.simulate))
    out = tmp_path / "d"
    argv = [
        "degrade",
        "case1",
        "--set",
        "duration=0.3",
        "--position-noise",
        "0.1,0.2",
        "--latency",
        "",
        "--loss",
        "",
        "--velocity-noise",
        "",
        "--out",
        out,
        "--quiet",
    ]
    assert main([str(a) for a in argv]) == 130
    assert "2 finished runs of 3" in _interrupted_line(capsys)
    assert "Partial: interrupted after 2 of 3 runs" in (out / "degrade.md").read_text()
    assert (out / "degrade.csv").read_text().count("\n") == 3


def test_degrade_refuses_a_bad_level_before_any_run(tmp_path, refused, monkeypatch):
    from swarmfield.studies import degrade as mod

    def never(*a, **k):
        raise AssertionError("a run started before every level was checked")

    monkeypatch.setattr(mod, "simulate", never)
    argv = ["degrade", "case1", "--set", "duration=0.3", "--latency", "1,1e12", "--out", tmp_path / "d", "--quiet"]
    refused(argv, "sensing.latency", tmp_path)
    refused(["degrade", "case1", "--laws", "", "--out", tmp_path / "d"], "--laws", tmp_path, "at least one")


def test_an_interrupted_reproduce_keeps_its_finished_sections(tmp_path, capsys, monkeypatch):
    from swarmfield.reproduction import reproduce as mod

    def stop(*a, **k):  # Ctrl-C at the r_min grids, after Case I's three runs
        raise KeyboardInterrupt

    monkeypatch.setattr(mod, "rmin", stop)
    out = tmp_path / "r"
    assert main(["reproduce", "--quick", "--out", str(out), "--quiet"]) == 130
    assert "Case I: r_min grids" in _interrupted_line(capsys)
    report = (out / "report.md").read_text()
    assert "Partial: interrupted during Case I: r_min grids" in report
    assert not (out / ".partial").exists()


# --- messages that say what happened ---------------------------------------------------------------


def test_antlrs_token_errors_stay_off_the_terminal(capfd):
    pytest.importorskip("rtamt")
    import warnings

    from swarmfield.studies.stl import parse_stl

    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        try:
            parse_stl("always (margin >= 0)\n\x1b")
        except Exception:  # noqa: BLE001 - refused or warned: either way in swarmfield's own words
            pass
    assert "token recognition error" not in capfd.readouterr().err


def test_a_long_plain_list_is_not_blamed_on_aliases(monkeypatch):
    from swarmfield.errors import ScenarioError
    from swarmfield.scenario import safe_yaml

    monkeypatch.setattr(safe_yaml, "MAX_VALUES", 10)
    with pytest.raises(ScenarioError, match="holds more than 10 values") as got:
        safe_yaml.load_yaml("[" + ", ".join(map(str, range(20))) + "]")
    assert "through its aliases" not in str(got.value)


@pytest.mark.parametrize("name", ["_study.json", "best.yaml", "_lock", "trials.parquet", "history.png", "_plots"])
def test_a_study_files_storage_named_as_a_file_tune_writes_is_refused(tmp_path, refused, name):
    """``sqlite:///_study.json`` was an SQLAlchemy traceback, ``sqlite:///best.yaml`` a database that
    best.yaml was then written over (the study lost): tune's own names are refused before anything."""
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE + f'  storage: "sqlite:///{name}"\n')
    out = tmp_path / "out"
    refused(["tune", tmp_path / "t.yaml", "--out", out, "--workers", "0"], "tune.storage", tmp_path, name)
    assert not out.exists()


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:"])
@pytest.mark.parametrize("where", ["file", "--storage"])
def test_an_in_memory_storage_that_cannot_resume_is_refused(tmp_path, refused, url, where):
    pytest.importorskip("optuna")
    text = TUNE + (f'  storage: "{url}"\n' if where == "file" else "")
    (tmp_path / "t.yaml").write_text(text)
    out = tmp_path / "out"
    extra = ["--storage", url] if where == "--storage" else []
    field = "tune.storage" if where == "file" else "--storage"
    refused(["tune", tmp_path / "t.yaml", "--out", out, "--workers", "0", *extra], field, tmp_path, "in-memory")
    assert not out.exists()


# --- a failing axis is the one blamed ----------------------------------------------------------------


@pytest.mark.parametrize("order", ["bad axis last", "bad axis first"])
def test_the_axis_whose_every_value_fails_is_the_one_blamed(tmp_path, refused, order):
    """``swarm.mass`` fails at every value; ``controller.k`` is fine: the line names swarm.mass,
    whichever of the two comes first (the runs of every k fail too, because of the mass)."""
    axes = ["controller.k: {values: [1.0, 2.0]}", "swarm.mass: {values: [-1.0, -2.0]}"]
    if order == "bad axis first":
        axes.reverse()
    study = tmp_path / "s.yaml"
    study.write_text("scenario: case1\nset: {duration: 0.2}\naxes:\n" + "".join(f"  {a}\n" for a in axes))
    line = refused(["sweep", study, "--out", tmp_path / "o", "--workers", "0"], "axes.swarm.mass", tmp_path)
    assert "axes.controller.k" not in line


def test_a_combination_that_always_fails_is_named_as_a_combination(tmp_path, refused):
    """Each axis's value is valid alone (dt 0.5 s in case1's longer run, a 0.2 s run at case1's dt),
    but the one run pairs them and dt exceeds the duration: no axis is to blame, the line names
    the run's values."""
    study = tmp_path / "s.yaml"
    study.write_text(
        "scenario: case1\naxes:\n  dt: {values: [0.5]}\n  duration: {values: [0.2]}\n"
    )  # dt 0.5 alone is valid (case1 runs longer); with duration 0.2 it exceeds the duration
    line = refused(["sweep", study, "--out", tmp_path / "o", "--workers", "0"], "axes:", tmp_path, "dt=0.5")
    assert "duration=0.2" in line and "axes.dt" not in line and "axes.duration" not in line


def test_a_fragment_of_a_study_whose_base_differs_only_off_its_axes_is_refused(dataset, tmp_path, refused):
    """Another study, the same seed and axes, its base another ``duration`` (no axis varies it): its
    fragment, copied into this study's folder in place of one of this study's own, is not taken as
    this study's runs (their names hash the base too), and the line names the file."""
    import pyarrow.parquet as pq

    from swarmfield.studies.sweep import sweep

    study, folder = _copy(dataset, tmp_path)
    other = tmp_path / "other.yaml"
    other.write_text(SMALL.replace("duration: 0.3", "duration: 0.4"))
    assert other.read_text() != SMALL
    sweep(other, tmp_path / "other", workers=0)
    victim = sorted(folder.glob("part-*.parquet"))[0]
    radii = set(pq.read_table(victim).column("swarm.formation.ring.radius").to_pylist())
    foreign = next(
        p
        for p in sorted((tmp_path / "other").glob("part-*.parquet"))
        if set(pq.read_table(p).column("swarm.formation.ring.radius").to_pylist()) == radii
    )
    victim.unlink()  # as if this study was killed before that task
    shutil.copy(foreign, folder / "part-zz-foreign.parquet")
    for argv, label in (
        (["sweep", study, "--out", folder, "--workers", "0"], "--out"),
        (["plot", folder, *PLOT], "DIR"),
    ):
        line = refused(argv, label, tmp_path, "part-zz-foreign.parquet", "another base scenario", "move it out")
        assert "Traceback" not in line


def test_a_study_resumes_across_keys_that_change_no_run_and_names_the_key_that_does(dataset, tmp_path, refused, capsys):
    study, out = _copy(dataset, tmp_path)
    regrouped = tmp_path / "b.yaml"
    regrouped.write_text(SMALL.replace("batch: 2", "batch: 5") + "description: the same runs, grouped otherwise\n")
    assert main(["sweep", str(regrouped), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert "0 ok" in capsys.readouterr().out  # every run was already done
    other = tmp_path / "o.yaml"
    other.write_text(SMALL.replace("values: [6, 10]", "values: [6, 9]"))
    line = refused(["sweep", other, "--out", out, "--workers", "0"], "--out", tmp_path)
    assert "this study with axes.swarm.formation.ring.speed.values changed" in line, line


def test_a_tune_resumes_to_more_trials_given_in_its_file(tmp_path, capsys):
    pytest.importorskip("optuna")
    (tmp_path / "t.yaml").write_text(TUNE)
    out = tmp_path / "t"
    assert main(["tune", str(tmp_path / "t.yaml"), "--out", str(out), "--workers", "0", "--json"]) in (0, 1)
    capsys.readouterr()
    (tmp_path / "t3.yaml").write_text(TUNE.replace("trials: 2", "trials: 3"))
    assert main(["tune", str(tmp_path / "t3.yaml"), "--out", str(out), "--workers", "0", "--json"]) in (0, 1)
    report = json.loads(capsys.readouterr().out)
    assert report["complete"] == 3, report


@pytest.mark.parametrize(
    ("falsify", "field", "words"),
    [
        (
            '{space: {swarm.formation.ring.speed: [8, 9]}, budget: 8, stl: "eventually[0.2:0.1] (distance >= 1)"}',
            "falsify.stl",
            "ends before it begins",  # once "max() arg is an empty sequence" from the study's own point
        ),
        (
            "{space: {controller.repulsive.type: [1, 2]}, budget: 8}",
            "falsify.space.controller.repulsive.type",
            "holds str",
        ),
    ],
)
def test_falsify_names_a_reversed_interval_and_a_range_over_text(tmp_path, refused, falsify, field, words):
    (tmp_path / "f.yaml").write_text(f"scenario: case1\nset: {{duration: 0.3}}\nfalsify: {falsify}\n")
    line = refused(["falsify", tmp_path / "f.yaml", "--out", tmp_path / "o", "--workers", "0"], field, tmp_path)
    assert words in line, line


def test_tune_force_never_replaces_a_sweeps_dataset(dataset, tmp_path, refused):
    _, out = _copy(dataset, tmp_path)
    (tmp_path / "t.yaml").write_text(TUNE)
    refused(["tune", tmp_path / "t.yaml", "--out", out, "--workers", "0", "--force"], "--out", tmp_path,
            "holds a sweep study, not a tune")  # fmt: skip


def test_a_bad_value_first_in_its_axis_does_not_refuse_a_study_with_valid_runs(tmp_path, capsys):
    study = tmp_path / "first_bad.yaml"
    study.write_text(
        "scenario: case1\nset: {duration: 0.05}\naxes:\n  swarm.formation.ring.radius: {values: [5, 6]}\n"
        "  controller.repulsive.type: {values: [bogus, gradient]}\n"
    )
    rc = main(["sweep", str(study), "--out", str(tmp_path / "out"), "--workers", "0", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and "valid scenario" not in err, err  # the two bogus runs are error rows, the others ran

"""Output folders under hostile timing: an interrupted rerun never replaces an earlier complete
output (the partial one goes beside it), and two commands on one folder cannot both write it (the
second is refused in one line, exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import snapshot
from swarmfield.cli import main
from swarmfield.view.manifest import MANIFEST
from swarmfield.view.output import staged_directory

COMPARE = ["compare", "--laws", "thesis:sinusoidal", "--scenarios", "case1_r8", "--safety", "none,cbf", "--quiet"]
DEGRADE = [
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
    "--quiet",
]


def _stop_on_call(n: int, real):
    """``real``, but the ``n``-th call is a Ctrl-C (a SIGINT in the middle of that run)."""
    calls = []

    def wrapped(*a, **k):
        calls.append(1)
        if len(calls) == n:
            raise KeyboardInterrupt
        return real(*a, **k)

    return wrapped


def _complete_column(path: Path, complete: bool, rows: int) -> None:
    """What a pandas user sees: a bool column ``complete``, false on every row of a partial table."""
    pd = pytest.importorskip("pandas")
    table = pd.read_csv(path)
    assert len(table) == rows and table["complete"].dtype == bool
    assert (table["complete"] == complete).all(), table["complete"].tolist()


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_an_interrupted_compare_rerun_keeps_the_earlier_complete_output(tmp_path, capsys, monkeypatch):
    from swarmfield.studies import compare as mod

    out = tmp_path / "c"
    assert main([*COMPARE, "--out", str(out)]) == 0
    before = snapshot(out)
    capsys.readouterr()
    monkeypatch.setattr(mod, "_run_cell", _stop_on_call(2, mod._run_cell))
    assert main([*COMPARE, "--out", str(out)]) == 130
    line = _one_line(capsys)
    beside = tmp_path / "c.partial-1"
    assert snapshot(out) == before  # the complete output, byte for byte
    assert "Partial: interrupted after 1 of 2 cells" in (beside / "comparison.md").read_text()
    assert str(beside) in line and f"{out} keeps its earlier output" in line, line
    assert json.loads((beside / MANIFEST).read_text())["complete"] is False
    _complete_column(beside / "comparison.csv", False, 1)
    _complete_column(out / "comparison.csv", True, 2)
    monkeypatch.undo()  # the same command again still replaces the complete output without --force
    assert main([*COMPARE, "--out", str(out)]) == 0


def test_an_interrupted_degrade_rerun_keeps_the_earlier_complete_output(tmp_path, capsys, monkeypatch):
    from swarmfield.studies import degrade as mod

    out = tmp_path / "d"
    assert main([*DEGRADE, "--out", str(out)]) == 0
    before = snapshot(out)
    capsys.readouterr()
    monkeypatch.setattr(mod, "simulate", _stop_on_call(2, mod.simulate))
    assert main([*DEGRADE, "--out", str(out)]) == 130
    line = _one_line(capsys)
    assert snapshot(out) == before
    assert "Partial" in (tmp_path / "d.partial-1" / "degrade.md").read_text()
    assert "1 finished runs of 3 are kept in " + str(tmp_path / "d.partial-1") in line, line
    _complete_column(tmp_path / "d.partial-1" / "degrade.csv", False, 1)
    _complete_column(out / "degrade.csv", True, 3)


def test_an_interrupted_staged_write_goes_beside_an_earlier_output(tmp_path):
    """What reproduce and run --out do: the interrupt comes inside the staged block."""
    dest = tmp_path / "r"
    with staged_directory(dest, own=("report.md",)) as stage:
        (stage / "report.md").write_text("whole\n")
    stop = KeyboardInterrupt()
    with pytest.raises(KeyboardInterrupt) as info:
        with staged_directory(dest, own=("report.md",)) as stage:
            (stage / "report.md").write_text("partial\n")
            (stage / ".partial").write_text("")
            raise stop
    assert info.value is stop
    assert (dest / "report.md").read_text() == "whole\n"
    assert (tmp_path / "r.partial-1" / "report.md").read_text() == "partial\n"
    assert stop.kept == str(tmp_path / "r.partial-1") and "untouched" in stop.resume
    # an earlier partial output is no complete one: the next partial replaces it in place
    with pytest.raises(KeyboardInterrupt):
        with staged_directory(tmp_path / "r.partial-1", own=("report.md",)) as stage:
            (stage / "report.md").write_text("partial again\n")
            (stage / ".partial").write_text("")
            raise KeyboardInterrupt
    assert (tmp_path / "r.partial-1" / "report.md").read_text() == "partial again\n"
    assert not (tmp_path / "r.partial-1.partial-1").exists()


@pytest.fixture
def held(tmp_path):
    """Another process holding the output lock of ``tmp_path / 'o'`` while the test runs."""
    code = (
        "import sys, time\n"
        "from swarmfield.view.output import output_lock\n"
        "with output_lock(sys.argv[1], 'run'):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(120)\n"
    )
    dest = tmp_path / "o"
    src = str(Path(__file__).resolve().parents[2] / "src")
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(dest)],
        stdout=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": src, "PATH": "/usr/bin:/bin"},
    )
    try:
        assert proc.stdout.readline().strip() == "held"
        yield dest
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "case1", "--set", "duration=0.2", "--quiet"],
        DEGRADE,
        COMPARE,
        ["reproduce", "--quick", "--quiet"],
    ],
    ids=["run", "degrade", "compare", "reproduce"],
)
def test_a_second_writer_of_one_folder_is_refused_in_one_line(held, capsys, argv):
    assert main([*argv, "--out", str(held)]) == 2
    line = _one_line(capsys)
    assert "--out" in line and "being written by a run (pid " in line, line
    assert not held.exists()


def test_a_whole_output_removes_the_partial_folders_its_interrupted_reruns_kept(tmp_path):
    """Only those it can prove it kept (they carry the mark naming this folder): a user's own
    ``r.partial-7``, one marked for another folder, a link and a ``r.partial-x`` stay."""
    from swarmfield.view.manifest import PARTIAL_OF

    dest = tmp_path / "r"

    def interrupted():
        stop = KeyboardInterrupt()
        with pytest.raises(KeyboardInterrupt):
            with staged_directory(dest, own=("report.md",)) as stage:
                (stage / "report.md").write_text("partial\n")
                (stage / ".partial").write_text("")
                raise stop
        return stop

    with staged_directory(dest, own=("report.md",)) as stage:
        (stage / "report.md").write_text("whole\n")
    first, second = interrupted(), interrupted()
    assert first.kept == str(tmp_path / "r.partial-1") and second.kept == str(tmp_path / "r.partial-2")
    assert "removes " + str(tmp_path / "r.partial-1") in first.resume, first.resume
    mine = tmp_path / "r.partial-7"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    other = tmp_path / "r.partial-8"
    other.mkdir()
    (other / PARTIAL_OF).write_text("q\n")  # kept beside another folder
    (tmp_path / "r.partial-9").symlink_to(tmp_path / "r.partial-1")
    (tmp_path / "r.partial-x").mkdir()
    (tmp_path / "r.partial-x" / PARTIAL_OF).write_text("r\n")
    # the partial folder of the rerun is its own output: a rerun into it replaces it without --force
    assert (tmp_path / "r.partial-1" / PARTIAL_OF).read_text() == "r\n"

    with staged_directory(dest, own=("report.md",)) as stage:
        (stage / "report.md").write_text("whole again\n")
    assert not (tmp_path / "r.partial-1").exists() and not (tmp_path / "r.partial-2").exists()
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["r", "r.partial-7", "r.partial-8", "r.partial-9", "r.partial-x"], left
    assert (mine / "notes.txt").read_text() == "mine\n"


def test_an_interrupted_degrade_rerun_says_its_partial_folder_goes_with_the_next_whole_one(
    tmp_path, capsys, monkeypatch
):
    from swarmfield.studies import degrade as mod

    out = tmp_path / "d"
    assert main([*DEGRADE, "--out", str(out)]) == 0
    capsys.readouterr()
    with monkeypatch.context() as m:
        m.setattr(mod, "simulate", _stop_on_call(2, mod.simulate))
        assert main([*DEGRADE, "--out", str(out)]) == 130
    line = _one_line(capsys)
    assert f"its next whole output removes {tmp_path / 'd.partial-1'}" in line, line
    assert main([*DEGRADE, "--out", str(out)]) == 0
    assert not (tmp_path / "d.partial-1").exists() and (out / "degrade.md").is_file()

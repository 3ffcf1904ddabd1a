"""``--out`` folders are never half-written: refusals, --force, signals, a killed run, a full disk."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from swarmfield.cli import main
from swarmfield.view.output import STAGE_TAG, staged_directory

RUN = ["run", "case1", "--set", "duration=0.05"]


def _err(capsys) -> str:
    return capsys.readouterr().err


@pytest.mark.parametrize("out", ["", "."])
def test_the_current_directory_is_refused(tmp_path, capsys, monkeypatch, out):
    monkeypatch.chdir(tmp_path)
    assert main([*RUN, "--out", out]) == 2
    assert "current directory" in _err(capsys)
    assert list(tmp_path.iterdir()) == []


def test_a_non_empty_folder_is_refused_unless_forced_and_then_replaced_whole(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("a user's file")
    assert main([*RUN, "--out", str(out)]) == 2
    assert "--force" in _err(capsys)
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
    assert main([*RUN, "--out", str(out), "--force"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "old.txt" not in names and "metrics.json" in names  # replaced, not merged
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging or old copy left beside it


def test_an_empty_folder_is_used_and_gets_normal_permissions(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    assert main([*RUN, "--out", str(out)]) == 0
    mode = stat.S_IMODE(os.stat(out).st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o777 & ~umask  # not mkdtemp's 0700


def test_a_failure_while_writing_leaves_the_destination_as_it_was(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), staged_directory(out) as stage:
        (stage / "half.txt").write_text("x")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_read_only_parent_is_one_line(tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root writes through read-only modes")
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    try:
        assert main([*RUN, "--out", str(parent / "out")]) == 2
        assert "cannot write" in _err(capsys)
    finally:
        parent.chmod(0o700)


def test_a_folder_that_cannot_be_made_is_one_line(capsys):
    """Runs as root too (the read-only test above cannot): a parent below a file cannot be made."""
    assert main([*RUN, "--out", "/dev/null/below/out"]) == 2
    err = _err(capsys)
    assert len(err.strip().splitlines()) == 1 and "cannot write" in err and "Traceback" not in err


def test_a_full_disk_is_one_line_and_leaves_no_staging(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        r = subprocess.run(
            [sys.executable, "-m", "swarmfield.cli", "run", "case1", "--set", "duration=2", "--out", str(mnt / "out")],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
        assert "No space left" in r.stderr
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def _start_stream(tmp_path: Path, out: Path) -> subprocess.Popen:
    """A long streaming run in a child process; returns once its trajectory file exists."""
    argv = [
        "run",
        "case2",
        "--set",
        "duration=500",
        "--set",
        "recording.every=5",
        "--set",
        "recording.chunk_samples=20",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmfield.cli", *argv, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        stages = list(tmp_path.glob(f".{out.name}{STAGE_TAG}*/trajectory.parquet"))
        if stages and stages[0].stat().st_size > 0:
            return proc
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the run never started writing")


@pytest.mark.heavy
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_keeps_a_valid_partial_record_marked_incomplete(tmp_path, sig, code):
    out = tmp_path / "out"
    proc = _start_stream(tmp_path, out)
    time.sleep(1.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert len(err.strip().splitlines()) == 1 and "interrupted by" in err and str(out) in err
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["complete"] is False and 0 < meta["t_reached"] < 500
    table = pq.read_table(out / "trajectory.parquet")  # a valid file: the writer was closed
    assert table.num_rows > 0 and table.column("t").to_numpy().max() <= meta["t_reached"] + 1e-9
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


@pytest.mark.heavy
def test_a_killed_runs_staging_is_removed_by_the_next_run_or_clean(tmp_path, capsys):
    out = tmp_path / "out"
    proc = _start_stream(tmp_path, out)
    proc.kill()
    proc.wait(timeout=60)
    stale = list(tmp_path.glob(f".out{STAGE_TAG}*"))
    assert len(stale) == 1
    assert main(["clean", str(out)]) == 0
    assert "removed" in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []
    # and a run into the same place removes one by itself
    proc = _start_stream(tmp_path, out)
    proc.kill()
    proc.wait(timeout=60)
    assert main([*RUN, "--out", str(out)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def _earlier_output(out, own, study):
    """A folder as the study writes it (through staged_directory, so with its manifest)."""
    from swarmfield.view.output import staged_directory

    with staged_directory(out, own=own) as stage:
        (stage / own[0]).write_text("# earlier\n")
        (stage / "report.html").write_text("<p>earlier</p>")
        if study == "reproduce":
            (stage / "fig2_a.png").write_bytes(b"png")
        else:
            (stage / "figures").mkdir()
            (stage / "figures" / "a.png").write_bytes(b"png")


#: Where each study that writes a report folder lives.
_MODULE = {
    "compare": "swarmfield.studies.compare",
    "degrade": "swarmfield.studies.degrade",
    "reproduce": "swarmfield.reproduction.reproduce",
}


@pytest.mark.parametrize("study", ["compare", "degrade", "reproduce"])
def test_a_study_replaces_only_a_folder_of_its_own_files(tmp_path, study):
    """Each study's folder check: the files its manifest lists are an earlier output (replaced
    without --force); anything else beside them, at the top or in figures/, is refused, named."""
    import importlib

    from swarmfield.errors import ScenarioError
    from swarmfield.view.manifest import MANIFEST
    from swarmfield.view.output import check_destination

    own = importlib.import_module(_MODULE[study]).OWN
    out = tmp_path / "out"
    _earlier_output(out, own, study)
    assert (out / MANIFEST).is_file()
    check_destination(out, own=own)  # an earlier output of the same study
    for foreign in ("notes.txt", "figures/notes.txt", "sub/deep/x.png", "empty/"):
        if foreign.endswith("/"):
            (out / foreign).mkdir()
        else:
            (out / foreign).parent.mkdir(parents=True, exist_ok=True)
            (out / foreign).write_text("mine\n")
        with pytest.raises(ScenarioError, match="--out") as exc:
            check_destination(out, own=own)
        message = str(exc.value)
        assert f"({foreign})" in message and "--force" in message  # the user's file, and only it
        check_destination(out, force=True, own=own)
        gone = out / foreign
        gone.rmdir() if foreign.endswith("/") else gone.unlink()
        while gone.parent != out and not any(gone.parent.iterdir()):  # the folders made for it
            gone = gone.parent
            gone.rmdir()
    (out / MANIFEST).unlink()  # without its manifest the folder is no output of the study's at all
    with pytest.raises(ScenarioError, match="not empty.*--force"):
        check_destination(out, own=own)


@pytest.mark.parametrize("study", ["compare", "degrade", "reproduce"])
def test_a_users_file_named_like_a_studys_own_is_not_its_own(tmp_path, study):
    """Names decide nothing: a file the manifest does not list, or lists with other content, is the
    user's, and a folder of such files alone (no manifest) is refused as not empty."""
    import importlib

    from swarmfield.errors import ScenarioError
    from swarmfield.view.output import check_destination

    own = importlib.import_module(_MODULE[study]).OWN
    sketch = "fig2_my_sketch.png" if study == "reproduce" else "figures/my_plot.png"
    out = tmp_path / "out"
    _earlier_output(out, own, study)
    (out / sketch).write_bytes(b"the user's figure")
    with pytest.raises(ScenarioError, match="--out") as exc:
        check_destination(out, own=own)
    assert f"({sketch})" in str(exc.value)
    (out / sketch).unlink()
    (out / own[0]).write_text("# earlier, with the user's notes added\n")  # edited since: the user's now
    with pytest.raises(ScenarioError, match="changed since") as exc:
        check_destination(out, own=own)
    assert f"({own[0]})" in str(exc.value)

    mine = tmp_path / "mine"  # the user's own report, figure and page: names like the study's
    mine.mkdir()
    for name in (own[0], "report.html", sketch):
        (mine / name).parent.mkdir(parents=True, exist_ok=True)
        (mine / name).write_text("mine\n")
    with pytest.raises(ScenarioError, match="not empty.*--force"):
        check_destination(mine, own=own)
    other = "degrade" if study != "degrade" else "compare"  # another study's earlier output
    theirs = importlib.import_module(_MODULE[other]).OWN
    _earlier_output(tmp_path / "theirs", theirs, other)
    with pytest.raises(ScenarioError, match="not empty.*--force"):
        check_destination(tmp_path / "theirs", own=own)


def test_clean_removes_only_a_stage_a_writer_marked_and_says_only_what_it_removed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cl").mkdir()
    mine = tmp_path / f".cl{STAGE_TAG}mine"  # a user's folder named like a stage: no owner, no manifest
    mine.mkdir()
    (mine / "data.txt").write_text("precious")
    (tmp_path / f".cl{STAGE_TAG}lnk").symlink_to(tmp_path / "important")
    (tmp_path / f".cl{STAGE_TAG}file").write_text("f")
    dead = tmp_path / f".cl{STAGE_TAG}dead"  # a killed writer's: its pid runs no more
    dead.mkdir()
    finished = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (dead / ".owner").write_text(finished.stdout)
    assert main(["clean", "cl"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [f"removed {dead}"], out
    assert (mine / "data.txt").read_text() == "precious"
    assert (tmp_path / f".cl{STAGE_TAG}lnk").is_symlink() and (tmp_path / f".cl{STAGE_TAG}file").is_file()
    assert main(["clean", ""]) == 2
    assert "OUT: must name an --out folder" in capsys.readouterr().err


def test_clean_of_a_path_whose_folder_does_not_exist_is_one_line(tmp_path, capsys):
    assert main(["clean", str(tmp_path / "no" / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "OUT:" in err[0] and "does not exist" in err[0], err

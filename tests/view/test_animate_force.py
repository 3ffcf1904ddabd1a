"""animate never replaces a file that is there without --force: a user's file given as --out, or a
swarm.gif / swarm.mp4 already in the run's folder (a run's folder records no video as its own)."""

from __future__ import annotations

import pytest

from swarmfield.cli import main


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim") / "run"
    assert main(["run", "case1", "--set", "duration=0.2", "--out", str(out), "--quiet"]) == 0
    return out


def _refused(capsys, argv, path):
    before = path.read_bytes()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and str(path) in err[0] and "--force" in err[0], err
    assert path.read_bytes() == before  # untouched


def test_a_users_file_given_as_out_is_refused_without_force(run_dir, tmp_path, capsys):
    mine = tmp_path / "myvideo.gif"
    mine.write_text("usr")
    _refused(capsys, ["animate", str(run_dir), "--gif", "--fps", "5", "--out", str(mine), "--quiet"], mine)


@pytest.mark.parametrize("name, extra", [("swarm.gif", ["--gif"]), ("swarm.mp4", [])])
def test_an_existing_video_in_the_run_folder_is_refused_without_force(run_dir, tmp_path, capsys, name, extra):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    (run / name).write_text("usr")
    _refused(capsys, ["animate", str(run), *extra, "--fps", "5", "--quiet"], run / name)


def test_force_replaces_the_file(run_dir, tmp_path, capsys):
    mine = tmp_path / "v.gif"
    mine.write_text("usr")
    assert main(["animate", str(run_dir), "--gif", "--fps", "5", "--out", str(mine), "--force", "--quiet"]) == 0
    assert mine.read_bytes()[:3] == b"GIF"

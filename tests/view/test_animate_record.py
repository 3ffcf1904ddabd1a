"""animate draws the run its folder records: a scenario.yaml edited after the run (another count,
another security distance) is refused in one line naming what differs; a broken one reads as one line."""

from __future__ import annotations

import shutil

import pytest
import yaml

from swarmfield.cli import main


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim") / "run"
    assert main(["run", "case1", "--set", "duration=0.2", "--out", str(out), "--quiet"]) == 0
    return out


def _edited(recorded, tmp_path, edit):
    folder = tmp_path / "run"
    shutil.copytree(recorded, folder)
    path = folder / "scenario.yaml"
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))
    return folder


def _count(data):
    data["swarm"]["formation"]["ring"]["count"] = 7


def _distance(data):
    data["swarm"]["security_distance"] = 3.5


@pytest.mark.parametrize(
    ("edit", "key"),
    [(_count, "swarm.formation.ring.count"), (_distance, "swarm.security_distance")],
    ids=["count", "security-distance"],
)
def test_an_edited_scenario_is_refused_naming_what_differs(recorded, tmp_path, capsys, edit, key):
    folder = _edited(recorded, tmp_path, edit)
    assert main(["animate", str(folder), "--gif", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "RUN_DIR" in err[0] and key in err[0] and "records" in err[0], err
    assert not (folder / "swarm.gif").exists()


def test_a_broken_scenario_yaml_is_one_line_without_escapes(recorded, tmp_path, capsys):
    folder = tmp_path / "run"
    shutil.copytree(recorded, folder)
    (folder / "scenario.yaml").write_text("name: [\n")
    assert main(["animate", str(folder), "--gif", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "RUN_DIR" in err[0] and "\\n" not in err[0], err

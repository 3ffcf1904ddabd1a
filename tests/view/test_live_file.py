"""Where ``run --view`` saves its .rrd without a display: never over a file without --force, never
through a link, and an interrupted run says what it kept. rerun itself is replaced by a stand-in
that writes a few bytes per log call (what the file holds is rerun's business, tested in test_live)."""

from __future__ import annotations

import sys
import types

import pytest
import yaml

from swarmfield.cli import main
from swarmfield.scenario.load import load_scenario, scenario_data


class _Recording:
    def __init__(self, *a, **k):
        self.file = None

    def save(self, path):
        self.file = open(path, "wb")  # noqa: SIM115 - held open as rerun's file sink is

    def spawn(self):
        raise RuntimeError("no viewer here")

    def log(self, *a, **k):
        if self.file is not None:
            self.file.write(b"chunk\n")

    def set_time(self, *a, **k):
        pass

    def flush(self):
        if self.file is not None:
            self.file.flush()

    def disconnect(self):
        if self.file is not None:
            self.file.close()
            self.file = None


@pytest.fixture
def here(tmp_path, monkeypatch):
    fake = types.ModuleType("rerun")
    fake.RecordingStream = _Recording
    fake.Points3D = fake.Arrows3D = fake.Scalars = lambda *a, **k: None
    monkeypatch.setitem(sys.modules, "rerun", fake)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    data = scenario_data(load_scenario("case1", ["duration=2"]))
    data["name"] = "plain"
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(data))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_an_existing_recording_is_refused_without_force(here, capsys):
    (here / "plain.rrd").write_text("PRECIOUS")
    assert main(["run", "p.yaml", "--view", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "plain.rrd" in err[0] and "--force" in err[0], err
    assert (here / "plain.rrd").read_text() == "PRECIOUS"
    assert sorted(p.name for p in here.iterdir()) == ["p.yaml", "plain.rrd"]  # no hidden file left
    assert main(["run", "p.yaml", "--view", "--quiet", "--force"]) == 0
    assert (here / "plain.rrd").read_bytes().startswith(b"chunk")


def test_a_link_at_the_recording_is_never_written_through(here, capsys):
    (here / "precious.txt").write_text("PRECIOUS")
    (here / "plain.rrd").symlink_to(here / "precious.txt")
    assert main(["run", "p.yaml", "--view", "--quiet"]) == 2
    assert "plain.rrd" in capsys.readouterr().err
    assert main(["run", "p.yaml", "--view", "--quiet", "--force"]) == 0
    assert (here / "precious.txt").read_text() == "PRECIOUS"
    assert not (here / "plain.rrd").is_symlink() and (here / "plain.rrd").read_bytes().startswith(b"chunk")


def test_an_interrupted_view_says_it_kept_a_partial_recording(here, capsys, monkeypatch):
    import swarmfield.engine.run as run_mod

    asked = iter([None])
    monkeypatch.setattr(run_mod, "stop_requested", lambda: next(asked, 2))  # SIGINT after the first block
    assert main(["run", "p.yaml", "--view", "--quiet"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kept a partial plain.rrd" in err[0] and "nothing was written" not in err[0], err
    assert (here / "plain.rrd").read_bytes().startswith(b"chunk")
    assert sorted(p.name for p in here.iterdir()) == ["p.yaml", "plain.rrd"]

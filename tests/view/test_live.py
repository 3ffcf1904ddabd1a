"""The live view: a run streamed to rerun, saved as .rrd without a display and read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario

rr = pytest.importorskip("rerun", reason="the view extra (rerun-sdk) is not installed")


def read_back(path) -> dict:
    """Entity path -> the rows (record batches) logged to it."""
    out: dict = {}
    for chunk in rr.chunk.RrdReader(str(path)).store().stream():
        out.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    return out


def test_live_view_recording_reads_back(tmp_path):
    from swarmfield.view.live import LiveView

    scn = load_scenario("obstacles", ["duration=1"])
    live = LiveView.open(scn, tmp_path / "run.rrd", spawn=False)
    res = simulate(scn, observers=(live,))
    live.close()
    got = read_back(tmp_path / "run.rrd")
    for entity in ("/swarm/agents", "/swarm/velocity", "/swarm/violations", "/obstacles", "/metrics/min_distance"):
        assert entity in got, sorted(got)
    agents = got["/swarm/agents"]
    times = np.concatenate([b.column("sim_time").to_numpy() for b in agents]).astype("int64")
    # every 33rd step of 1 ms (30 per simulated second) and the last: 0, 33 ms, ..., 990 ms, 1 s
    expected = np.r_[np.arange(0, 1000, 33), 1000] * 1_000_000
    np.testing.assert_array_equal(np.sort(times), expected)
    first = next(b for b in agents if b.column("sim_time").to_numpy()[0].astype("int64") == 0)
    pos = np.array(first.column("Points3D:positions")[0].as_py())
    np.testing.assert_allclose(pos, res.positions[0], rtol=0, atol=1e-5)  # float32 in rerun
    dmin = np.concatenate(
        [b.column("Scalars:scalars").to_numpy(zero_copy_only=False) for b in got["/metrics/min_distance"]]
    )
    assert len(dmin) == len(expected)


def test_run_view_without_display_saves_rrd_in_the_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "run"
    assert main(["run", "case1", "--set", "duration=0.5", "--out", str(out), "--view"]) == 0
    assert (out / "swarm.rrd").is_file()
    assert "swarm.rrd" in capsys.readouterr().out
    assert "/swarm/agents" in read_back(out / "swarm.rrd")


@pytest.mark.parametrize(
    "name, stem",
    [("../x", "x"), ("{tmp}/abs/y", "{tmp}_abs_y"), ("a/../../b", "a_.._.._b"), ("..", "swarm"), ("c1 <v>", "c1_v")],
)
def test_a_scenario_name_never_chooses_where_run_view_writes(tmp_path, monkeypatch, capsys, name, stem):
    """``run --view`` without --out or a display saves ``<name>.rrd`` in the current folder, the
    name made one plain file name: ``../x`` or an absolute path never leaves that folder."""
    import yaml

    from swarmfield.scenario.load import scenario_data

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    data = scenario_data(load_scenario("case1", ["duration=0.2"]))
    tmp = str(tmp_path).strip("/").replace("/", "_")  # the absolute path is under tmp_path
    name, stem = name.replace("{tmp}", str(tmp_path)), stem.replace("{tmp}", tmp)
    data["name"] = name
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    here = tmp_path / "a" / "here"
    here.mkdir(parents=True)
    monkeypatch.chdir(here)
    assert main(["run", str(tmp_path / "s.yaml"), "--view", "--quiet"]) == 0
    assert sorted(p.name for p in here.iterdir()) == [f"{stem}.rrd"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "s.yaml"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["here"]
    assert not (tmp_path / "abs").exists()
    assert "/swarm/agents" in read_back(here / f"{stem}.rrd")
    assert f"{stem}.rrd" in capsys.readouterr().out


def test_file_stem_is_one_plain_component():
    from swarmfield.view.output import file_stem

    for name in ("../x", "/etc/passwd", "a\\b", "..", "", "x" * 500, "\x00\n", "C:\\w", "~/.ssh/k", "ü.名"):
        stem = file_stem(name)
        assert stem and len(stem) <= 100 and stem not in (".", "..")
        assert Path(stem).name == stem and "/" not in stem and "\\" not in stem and not stem.startswith(".")

"""Animations: frame count = duration x fps / speed, read back with imageio; density for large swarms
from the streamed frames; the run's own record used when it holds every agent; bad input refused."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pyarrow.parquet as pq
import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario
from swarmfield.view.frames import FrameStream, frame_times, iter_frames


def frames_of(path) -> int:
    if str(path).endswith(".gif"):
        import imageio.v3 as iio

        return iio.imread(str(path), index=None).shape[0]
    reader = imageio.get_reader(str(path))
    try:
        return reader.count_frames()
    finally:
        reader.close()


def test_frame_times_span_the_run_at_the_rate():
    t = frame_times(5.0, 30, 1.0)
    assert len(t) == 150 and t[0] == 0.0 and t[-1] == 5.0
    assert len(frame_times(5.0, 30, 2.5)) == 60  # 2.5 simulated seconds per second of video
    assert len(frame_times(0.01, 30, 1.0)) == 2  # both ends, however short


@pytest.mark.heavy
def test_run_video_case1_frame_count_and_animate(tmp_path, capsys, request):
    out = tmp_path / "c1"
    assert main(["run", "case1", "--set", "duration=2", "--out", str(out), "--video", "--quiet"]) == 0
    assert frames_of(out / "swarm.mp4") == 60  # 2 s x 30 fps
    meta = imageio.get_reader(str(out / "swarm.mp4")).get_meta_data()
    assert meta["fps"] == 30 and meta["size"] == (1280, 640)
    assert not (out / "frames.parquet").exists()  # the trajectory holds every agent at every sample
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    # the same folder, drawn again at twice the speed, as a GIF
    assert main(["animate", str(out), "--speed", "2", "--gif", "--quiet"]) == 0
    assert frames_of(out / "swarm.gif") == 30
    assert "wrote" in capsys.readouterr().out
    # and its report.html in a real browser (last: it skips where no Chromium is installed)
    import json

    from browser import Page, drag_slider, metrics_table, run_traces

    page = Page(request.getfixturevalue("browser"), out / "report.html")
    assert page.traces() == {"run": run_traces(5, thesis=True, obstacles=False)}
    moved = drag_slider(page, "run", 0.6)
    assert moved["active"] > 0 and moved["after"] != moved["before"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert all(v == metrics[k] for k, v in metrics_table(page).items())
    assert page.errors == []
    page.close()


def test_frame_stream_holds_every_agent_at_the_frames(tmp_path):
    """A run that records 3 of 40 agents every 7th step still gets every agent at every frame,
    in agent order, equal to the full run's positions at those samples."""
    base = ["swarm.formation.random.count=40", "duration=0.3"]
    scn = load_scenario("dense_random", base + ["recording.every=7", "recording.agents=[0,1,2]"])
    full = simulate(load_scenario("dense_random", base))
    times = frame_times(scn.duration, 30, 1.0)
    stream = FrameStream(tmp_path / "frames.parquet", times, scn.dt)
    simulate(scn, observers=(stream,))
    stream.close()
    frames = list(iter_frames(tmp_path / "frames.parquet", times))
    assert len(frames) == len(times) == 9
    for f, t in zip(frames, times):
        s = int(np.ceil(t / scn.dt - 1e-9))
        assert f.t == pytest.approx(s * scn.dt)
        np.testing.assert_array_equal(f.agents, np.arange(40))
        np.testing.assert_allclose(f.positions, full.positions[s], rtol=0, atol=1e-4)  # float32 on disk
        d = np.linalg.norm(full.positions[s][:, None] - full.positions[s][None], axis=-1)
        np.fill_diagonal(d, np.inf)
        np.testing.assert_allclose(f.ratio, d.min(axis=1) / full.security_distance, rtol=1e-5)


def test_large_swarm_video_is_a_density_from_the_frame_stream(tmp_path):
    """3,000 agents with 5 recorded: the video is binned from frames.parquet (one row group per frame)."""
    out = tmp_path / "big"
    argv = ["run", "dense_random", "--set", "swarm.formation.random.count=3000", "--set", "duration=0.1"]
    argv += ["--set", "recording.agents=[0,1,2,3,4]", "--set", "swarm.formation.random.size=[400,400,40]"]
    assert main([*argv, "--out", str(out), "--video", "--quiet"]) == 0
    frames = pq.ParquetFile(str(out / "frames.parquet"))
    assert frames.metadata.num_row_groups == 3 and frames.metadata.num_rows == 3 * 3000
    assert frames_of(out / "swarm.mp4") == 3
    frame = imageio.get_reader(str(out / "swarm.mp4")).get_data(1)
    assert frame.std() > 10  # drawn, not blank


def test_video_bad_input_one_line(tmp_path, capsys):
    for argv, field in (
        (["run", "case1", "--video"], "--video"),
        (["run", "case1", "--video", "--fps", "0", "--out", str(tmp_path / "x")], "--fps"),
        (["run", "case1", "--video", "--speed", "-1", "--out", str(tmp_path / "y")], "--speed"),
        (["animate", str(tmp_path)], "RUN_DIR"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and field in err[0] and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_video_keeps_the_finished_run_and_says_how_to_draw_it(tmp_path, monkeypatch):
    import json

    import swarmfield.view.video as video_mod
    from swarmfield.errors import Interrupted
    from swarmfield.view.to_directory import run_to_directory
    from swarmfield.view.video import VideoOptions

    asked = iter([None, None, None, 2])  # SIGINT arrives while the fourth frame is due
    monkeypatch.setattr(video_mod, "stop_requested", lambda: next(asked, 2))
    out = tmp_path / "run"
    with pytest.raises(Interrupted) as exc:
        run_to_directory(load_scenario("case1", ["duration=0.5"]), out, video=VideoOptions())
    assert "swarmfield animate" in exc.value.resume and str(out) in exc.value.resume
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    assert (out / "trajectory.parquet").is_file() and (out / "report.html").is_file()
    assert not (out / "swarm.mp4").exists() and not [p for p in out.iterdir() if p.name.startswith(".")]
    monkeypatch.setattr(video_mod, "stop_requested", lambda: None)
    assert main(["animate", str(out), "--quiet"]) == 0
    assert frames_of(out / "swarm.mp4") == 15


@pytest.mark.parametrize(
    "options, field",
    [
        (["--fps", "1e12"], "--fps"),  # 2e12 frames: terabytes of times and pixels
        (["--fps", "0.01"], "--fps"),  # ffmpeg reads a rate this low as 0
        (["--speed", "1e-12"], "--speed"),
        (["--speed", "1e-308"], "--speed"),  # duration fps / speed overflows to inf
    ],
)
def test_a_video_past_the_frame_budget_is_one_line_before_anything_runs(tmp_path, capsys, monkeypatch, options, field):
    import swarmfield.view.to_directory as to_directory

    def no_run(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(to_directory, "simulate", no_run)
    assert main(["run", "case1", "--video", *options, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_the_frame_budget_is_checked_before_the_times_are_made():
    from swarmfield.errors import ScenarioError
    from swarmfield.view.frames import MAX_FRAMES, frame_count

    assert frame_count(10.0, 30, 1.0) == 300
    assert frame_count(MAX_FRAMES / 30, 30, 1.0) == MAX_FRAMES  # the budget itself is allowed
    with pytest.raises(ScenarioError, match="--speed"):
        frame_times(MAX_FRAMES / 30 + 1, 30, 1.0)  # a long run at the default speed: raise --speed
    with pytest.raises(ScenarioError, match="--fps"):
        frame_times(10.0, 1e12, 1.0)


def test_frames_streamed_past_the_byte_budget_are_one_line_before_the_run(tmp_path, capsys, monkeypatch):
    """2,000 agents recorded as one, drawn at 90,000 frames: 4.7 GiB of frames.parquet, refused."""
    import swarmfield.view.to_directory as to_directory
    from swarmfield.view.frames import MAX_STREAM_BYTES, STREAM_ROW_BYTES, check_stream

    monkeypatch.setattr(to_directory, "simulate", lambda *a, **k: pytest.fail("the run started"))
    argv = ["run", "dense_random", "--set", "swarm.formation.random.count=2000", "--set", "duration=3000"]
    argv += ["--set", "recording.agents=[0]", "--video", "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--video" in err[0] and "GiB" in err[0], err
    assert list(tmp_path.iterdir()) == []
    check_stream(1000, MAX_STREAM_BYTES // STREAM_ROW_BYTES // 1000)  # within the budget: no error


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim") / "run"
    assert main(["run", "case1", "--set", "duration=0.2", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.parametrize(
    "out, extra, said",
    [
        ("a.txt", [], "expected a .mp4 file"),
        ("a.gif", [], "expected a .mp4 file"),  # a GIF needs --gif
        ("a.mp4", ["--gif"], "expected a .gif file"),
        ("no_extension", [], "expected a .mp4 file"),
        ("missing/a.mp4", [], "is not a folder"),
        ("a_folder.mp4", [], "is a folder"),
    ],
)
def test_animate_checks_the_video_file_before_ffmpeg_starts(short_run, tmp_path, capsys, monkeypatch, out, extra, said):
    import swarmfield.view.video as video_mod

    monkeypatch.setattr(video_mod, "_writer", lambda *a, **k: pytest.fail("ffmpeg started"))
    (tmp_path / "a_folder.mp4").mkdir()
    before = sorted(p.name for p in short_run.iterdir())
    assert main(["animate", str(short_run), *extra, "--out", str(tmp_path / out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and said in err[0] and "Traceback" not in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder.mp4"]
    assert sorted(p.name for p in short_run.iterdir()) == before


@pytest.mark.parametrize("options, field", [(["--fps", "1e12"], "--fps"), (["--speed", "1e-12"], "--speed")])
def test_animate_past_the_frame_budget_is_one_line(short_run, capsys, monkeypatch, options, field):
    import swarmfield.view.video as video_mod

    monkeypatch.setattr(video_mod, "_writer", lambda *a, **k: pytest.fail("ffmpeg started"))
    before = sorted(p.name for p in short_run.iterdir())
    assert main(["animate", str(short_run), *options, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err
    assert sorted(p.name for p in short_run.iterdir()) == before


def test_ffmpeg_stopping_is_one_line_and_leaves_no_file(short_run, tmp_path, capsys, monkeypatch):
    """ffmpeg failing mid-video (a full disk, a broken pipe): one line naming --out, no partial file."""
    import swarmfield.view.video as video_mod

    def broken(path, fps, gif):
        def gen():
            yield
            raise OSError("[Errno 32] Broken pipe\n\nFFMPEG COMMAND:\nffmpeg -y ...\n\nFFMPEG STDERR OUTPUT:\n...")

        g = gen()
        next(g)
        return g

    monkeypatch.setattr(video_mod, "_writer", broken)
    assert main(["animate", str(short_run), "--out", str(tmp_path / "v.mp4"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "Broken pipe" in err[0] and "FFMPEG" not in err[0], err
    assert list(tmp_path.iterdir()) == []


def _copy_run(short_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(short_run, run)
    return run


@pytest.mark.parametrize("name", ["a $\\frac{a}{$ b", "$x^2$ </script> =HYPERLINK"])
def test_a_name_that_reads_as_mathtext_is_drawn_as_its_characters(short_run, tmp_path, capsys, name):
    """A scenario name with ``$`` (a bad formula, or a good one) is drawn as text: the video is made."""
    import yaml

    run = _copy_run(short_run, tmp_path)
    data = yaml.safe_load((run / "scenario.yaml").read_text())
    data["name"] = name
    (run / "scenario.yaml").write_text(yaml.safe_dump(data))
    assert main(["animate", str(run), "--fps", "5", "--quiet"]) == 0, capsys.readouterr().err
    assert frames_of(run / "swarm.mp4") == 2


def _broken_writer(path, fps, gif):
    def gen():
        yield
        raise OSError("[Errno 28] No space left on device\n\nFFMPEG COMMAND:\nffmpeg -y ...")

    g = gen()
    next(g)
    return g


def _broken_draw(self, frame):
    raise ValueError("no such glyph")


@pytest.mark.parametrize(
    "target, broken, said",
    [("_Canvas.draw", _broken_draw, "no such glyph"), ("_writer", _broken_writer, "No space left")],
)
def test_a_video_that_cannot_be_made_keeps_the_finished_run(tmp_path, capsys, monkeypatch, target, broken, said):
    """A drawing or ffmpeg failure after the run: one line naming --video, what failed (the
    folder's own path, not the staging folder's) and how to draw it later, exit 2, and the run's
    complete folder in place."""
    import json

    import swarmfield.view.video as video_mod

    owner, _, name = target.rpartition(".")
    monkeypatch.setattr(getattr(video_mod, owner) if owner else video_mod, name, broken)
    out = tmp_path / "run"
    argv = ["run", "case1", "--set", "duration=0.2", "--out", str(out), "--video", "--fps", "5", "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--video" in err[0] and said in err[0] and f"animate {out}" in err[0], err
    assert "stage" not in err[0], err
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    assert (out / "trajectory.parquet").is_file() and not (out / "swarm.mp4").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_record_with_no_finite_time_is_one_line_and_no_video(short_run, tmp_path, capsys):
    run = _copy_run(short_run, tmp_path)
    table = pq.read_table(run / "trajectory.parquet")
    import pyarrow as pa

    t = pa.array(np.full(table.num_rows, np.nan))
    pq.write_table(table.set_column(table.schema.get_field_index("t"), "t", t), run / "trajectory.parquet")
    assert main(["animate", str(run), "--fps", "5", "--quiet"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "trajectory.parquet" in err[0] and "no video" in err[0], err
    assert "wrote" not in captured.out
    assert not (run / "swarm.mp4").exists() and not [p for p in run.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize(
    "file, content, said",
    [
        ("scenario.yaml", "name: [unclosed\n", "scenario.yaml"),
        ("scenario.yaml", b"\xff\xfe\x00bad", "scenario.yaml"),
        ("scenario.yaml", "- a list\n", "not a mapping"),
        ("trajectory.parquet", b"PAR1 this is not parquet", "trajectory.parquet"),
    ],
)
def test_animate_on_a_corrupt_run_folder_is_one_line(short_run, tmp_path, capsys, file, content, said):
    run = _copy_run(short_run, tmp_path)
    target = run / file
    target.write_bytes(content) if isinstance(content, bytes) else target.write_text(content)
    assert main(["animate", str(run), "--fps", "5", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and said in err[0] and "Traceback" not in err[0], err
    assert not (run / "swarm.mp4").exists()


@pytest.mark.parametrize(
    "argv, field, said",
    [
        (["--video", "--fps", "240.0001", "--out", "{tmp}/a"], "--fps", "240.0001"),  # the value as given
        (["--gif"], "--gif", "needs --out"),
        (["--fps", "60"], "--fps", "add --video"),  # not silently ignored
        (["--speed", "2", "--out", "{tmp}/b"], "--speed", "add --video"),
    ],
)
def test_video_options_are_refused_naming_what_was_given(tmp_path, capsys, argv, field, said):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["run", "case1", *argv, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"swarmfield: error: {field}:") and said in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_the_title_is_text_never_mathtext():
    """``$x^2$`` (a good formula) is drawn as its five characters too: each ``$`` escaped."""
    from swarmfield.view.video import Decor, _Canvas

    decor = Decor("$x^2$ run", np.empty((0, 3)), 0.0, np.empty((0, 3)), [], 1.0)
    canvas = _Canvas(decor, np.zeros(3), np.ones(3), density=False, speed=1.0)
    texts = [t.get_text() for t in canvas.fig.texts]
    assert r"\$x^2\$ run" in texts and "$x^2$ run" not in texts

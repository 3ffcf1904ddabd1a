"""``run --out``: simulate a scenario and write its folder (trajectory, metrics, scenario, figures,
``report.html``, and on request ``swarm.mp4`` or ``swarm.gif``)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import yaml

from swarmfield.engine.progress import SILENT
from swarmfield.engine.run import simulate
from swarmfield.errors import Interrupted, ScenarioError, one_line
from swarmfield.metrics.summary import summary as summarize
from swarmfield.record.result import read_result
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario, scenario_to_yaml
from swarmfield.view import plots
from swarmfield.view.frames import FrameStream, check_stream, frame_steps, frame_times
from swarmfield.view.html import report_title, run_report
from swarmfield.view.live import LiveView
from swarmfield.view.output import (
    FIGURE_ROWS,
    check_destination,
    json_dumps,
    locked_output,
    staged_directory,
    write_metrics,
)
from swarmfield.view.video import Decor, VideoOptions, check_video_path, write_video

__all__ = ["run_to_directory", "animate"]


#: The most characters of a run's title on its figures (the report's title is whole).
FIGURE_TITLE = 60


def _frames_in_record(scn, times) -> bool:
    """Whether the run's own record holds every agent at every frame's sample."""
    rc = scn.recording
    if rc.agents is not None:
        return False
    steps = round(scn.duration / scn.dt)
    return all(s % rc.every == 0 or s == steps for s in np.minimum(frame_steps(times, scn.dt), steps))


@locked_output("run", "dest")
def run_to_directory(
    scn,
    dest: str | Path,
    force: bool = False,
    progress=SILENT,
    video: VideoOptions | None = None,
    observers: tuple = (),
    view: bool = False,
    overrides: tuple = (),
):
    """Simulate ``scn`` and write its files to ``dest``.

    ``trajectory.parquet`` (what ``recording`` keeps; streamed while the run goes when it keeps
    part of the run), ``metrics.json`` and ``agents.parquet``, ``scenario.yaml`` (as it ran),
    the PNG figures (when the record is small enough to draw, :data:`FIGURE_ROWS`),
    ``report.html`` (:func:`swarmfield.view.html.run_report`) and, with ``video``, the animation
    (:mod:`swarmfield.view.video`); when the record does not hold every agent at every frame,
    the frames are streamed to ``frames.parquet`` during the run. ``progress`` gets a bar in
    simulated seconds and one in frames; ``observers`` watch the run too. ``view``: stream the run
    to the rerun viewer (:mod:`swarmfield.view.live`), or where there is no display record it to
    ``swarm.rrd`` in the folder. ``overrides``: the ``--set`` options ``scn`` was loaded with, named
    in the report's title. Returns (result, summary, names written).

    ``dest`` must be new or empty unless ``force`` (then it is replaced whole). An interrupted
    stream (:class:`~swarmfield.errors.Interrupted`) keeps the rows written, a valid Parquet file,
    in ``dest`` with a ``metrics.json`` of ``"complete": false`` and the time reached. A video that
    cannot be made (a record with no frame, ffmpeg stopping) keeps the run's complete folder and is
    one :class:`~swarmfield.errors.ScenarioError` naming ``--video`` after it is in place.
    """

    rc = scn.recording
    failed = None  # a video that could not be made, once the run's own files are safe
    check_destination(dest, force)  # before the run, not after it
    streamed = not (rc.every == 1 and rc.agents is None)
    times = None if video is None else frame_times(scn.duration, video.fps, video.speed)  # bounded, before the run
    if video is not None and not _frames_in_record(scn, times):
        check_stream(scn.n_agents, len(times))
    with staged_directory(dest, force) as stage:
        path = stage / "trajectory.parquet"
        stream = None
        if video is not None and not _frames_in_record(scn, times):
            stream = FrameStream(stage / "frames.parquet", times, scn.dt)
        live = None
        if view:
            live = LiveView.open(scn, stage / "swarm.rrd")
        watchers = tuple(observers) + (() if stream is None else (stream,)) + (() if live is None else (live,))
        try:
            result = simulate(scn, stream_to=str(path) if streamed else None, observers=watchers, progress=progress)
        except Interrupted as exc:  # keep the rows written, marked partial (staged_directory moves them in)
            if not streamed:
                raise
            (stage / "metrics.json").write_text(
                json_dumps({"complete": False, "t_reached": exc.t_reached, "duration": scn.duration}) + "\n"
            )
            (stage / "scenario.yaml").write_text(scenario_to_yaml(scn))
            (stage / ".partial").touch()
            exc.kept = str(dest)
            raise
        finally:
            if stream is not None:
                stream.close()
            if live is not None:
                live.close()
        metrics = summarize(result)
        if not streamed:
            result.write_parquet(path)
        write_metrics(stage, metrics.to_dict())
        (stage / "scenario.yaml").write_text(scenario_to_yaml(result.scenario))  # as it ran (auto resolved)
        n_sel = scn.n_agents if rc.agents is None else len(rc.agents)
        kept = None  # the record the figures and report.html are drawn from
        if not streamed:
            kept = result
        elif len(result.t) * n_sel <= FIGURE_ROWS:
            kept = read_result(path)
        if kept is not None:
            # the report's title, shortened to fit a figure's: what --set changed is said there too
            label = textwrap.shorten(report_title(scn, overrides), width=FIGURE_TITLE, placeholder=" ...")
            for name, fig in plots.standard_figures(kept, label).items():
                plots.save(fig, stage / f"{name}.png")
        (stage / "report.html").write_text(run_report(kept, metrics.to_dict(), scn, overrides), encoding="utf-8")
        if video is not None:
            source = stage / ("frames.parquet" if stream is not None else "trajectory.parquet")
            progress.section("video", len(times), unit="frames")
            c = None if stream is not None else build_swarm(scn).security_distance
            name = "swarm.gif" if video.gif else "swarm.mp4"
            try:
                write_video(source, stage / name, Decor.of(scn), times, video, c, progress)
            except ScenarioError as exc:  # the run is complete: keep its files, then say what failed
                failed = str(exc).replace(str(stage), str(dest))  # the staging folder is dest once moved
            except Interrupted as exc:  # the run is complete: keep its files, say how to draw the video
                (stage / ".partial").touch()
                exc.t_reached = None
                exc.resume = (
                    f"the run is complete and its files are kept in {dest} (no video); "
                    f"draw it with: swarmfield animate {dest}" + (" --gif" if video.gif else "")
                )
                raise
        names = sorted(p.name for p in stage.iterdir() if not p.name.startswith("."))
    if failed is not None:
        raise ScenarioError(
            "--video",
            # the command first: a long reason is what the one line shortens, never the way on
            f"no video, but the run is complete and kept: draw it with swarmfield animate {dest}"
            + (" --gif" if video.gif else "")
            + f" (the video failed: {one_line(failed, 300)})",
        )
    return result, metrics, names


def _flat(value, prefix: str = "") -> dict:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out or {prefix.rstrip("."): {}}
    if isinstance(value, list) and value and any(isinstance(v, (dict, list)) for v in value):
        out = {}
        for i, v in enumerate(value):
            out.update(_flat(v, f"{prefix}{i}."))
        return out
    return {prefix.rstrip("."): value}


_TITLES = ("name", "description")


def _check_against_record(folder: Path, data: dict) -> None:
    """Refuse a ``scenario.yaml`` that is not the scenario the run's own record holds (the
    trajectory's Parquet metadata, written with it): an edited count or security distance would draw
    the recorded agents as another swarm's."""
    import pyarrow.parquet as pq  # lazy: only animate reads the record here

    try:
        meta = pq.read_schema(folder / "trajectory.parquet").metadata or {}
    except Exception:  # noqa: BLE001 - a damaged trajectory is named by the video's own reading of it
        return
    text = meta.get(b"swarmfield.scenario")
    if text is None:  # a table written without the record: nothing to check against
        return
    try:
        recorded = yaml.safe_load(text.decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError):
        recorded = None
    if not isinstance(recorded, dict):
        raise ScenarioError(
            "RUN_DIR",
            f"{str(folder / 'trajectory.parquet')!r} holds no readable scenario record: run the scenario again",
        )
    a, b = _flat(recorded), _flat(data)
    # the name and description only title the drawing: a user may retitle a run's video
    keys = sorted(k for k in set(a) | set(b) if k not in _TITLES and a.get(k, "<none>") != b.get(k, "<none>"))
    if not keys:
        return
    shown = ", ".join(keys[:4]) + (f" and {len(keys) - 4} more" if len(keys) > 4 else "")
    raise ScenarioError(
        "RUN_DIR",
        f"{str(folder / 'scenario.yaml')!r} is not the scenario its trajectory.parquet records (it differs in "
        f"{shown}): restore it, or run the scenario again",
    )


def animate(
    folder: str | Path, video: VideoOptions, progress=SILENT, out: str | Path | None = None, force: bool = False
) -> Path:
    """Draw ``swarm.mp4`` (or ``.gif``) of a run's folder (``run --out``); return its path.

    An existing file at the video's path (the user's, or a video drawn before: a run's folder has no
    record of which) is refused in one line naming it unless ``force``.

    The frames come from the folder's ``frames.parquet`` when it has one, else from its
    ``trajectory.parquet`` (the agents it recorded; each agent's colour needs every agent).
    """
    folder = Path(folder)
    for need in ("scenario.yaml", "trajectory.parquet"):
        if not (folder / need).is_file():
            raise ScenarioError("RUN_DIR", f"{str(folder)!r} has no {need}: give a folder written by run --out")
    try:
        data = yaml.safe_load((folder / "scenario.yaml").read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, OSError) as exc:
        said = one_line(" ".join(str(exc).split()), 160)  # the parser's lines as one line, no literal \\n
        raise ScenarioError("RUN_DIR", f"{str(folder / 'scenario.yaml')!r} is not a scenario's YAML: {said}") from None
    if not isinstance(data, dict):
        raise ScenarioError("RUN_DIR", f"{str(folder / 'scenario.yaml')!r} is not a scenario (not a mapping)")
    _check_against_record(folder, data)
    scn = load_scenario(data)
    frames = folder / "frames.parquet"
    source = frames if frames.is_file() else folder / "trajectory.parquet"
    whole = not frames.is_file() and scn.recording.agents is None
    c = build_swarm(scn).security_distance if whole else None
    path = check_video_path(out if out is not None else folder / f"swarm{video.suffix}", video)  # before ffmpeg
    if not force and (path.exists() or path.is_symlink()):
        raise ScenarioError("--out", f"{str(path)!r} exists: pass --force to replace it, or name another file")
    times = frame_times(scn.duration, video.fps, video.speed)
    progress.section("video", len(times), unit="frames")
    write_video(source, path, Decor.of(scn), times, video, c, progress)
    return path

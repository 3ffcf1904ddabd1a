"""``swarmfield run`` and ``swarmfield animate``: one run, its folder and its video."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmfield.cli.app import JsonOption, QuietOption, SetOption, _command, _console, _fmt
from swarmfield.errors import ScenarioError

FpsOption = Annotated[float, typer.Option("--fps", help="Video frames per second (of video).")]


SpeedOption = Annotated[float, typer.Option("--speed", help="Simulated seconds per second of video.")]


GifOption = Annotated[bool, typer.Option("--gif", help="An animated GIF (lighter) instead of the MP4.")]


@_command()
def run(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    set_: SetOption = None,
    json_: JsonOption = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write trajectory, metrics, figures and report.html here (a new or empty folder)."),
    ] = None,
    force: Annotated[
        bool,
        typer.Option("--force", help="Replace a non-empty --out folder (whole, at once), or --view's existing .rrd."),
    ] = False,
    per_agent: Annotated[
        bool, typer.Option("--per-agent", help="With --json: also the per-agent arrays (one value per agent).")
    ] = False,
    video: Annotated[
        bool, typer.Option("--video", help="With --out: also swarm.mp4 (or swarm.gif with --gif).")
    ] = False,
    gif: GifOption = False,
    fps: Annotated[float | None, typer.Option("--fps", help="With --video: frames per second (of video); 30.")] = None,
    speed: Annotated[
        float | None, typer.Option("--speed", help="With --video: simulated seconds per second of video; 1.")
    ] = None,
    view: Annotated[
        bool,
        typer.Option(
            "--view", help="Stream the run to the rerun viewer (swarmfield[view]); without a display, save a .rrd."
        ),
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Simulate a scenario and print its metrics."""
    from swarmfield.engine.run import simulate  # lazy
    from swarmfield.metrics.summary import split_per_agent, summary, table_rows  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy
    from swarmfield.view.output import json_dumps  # lazy
    from swarmfield.view.progress import bars_for  # lazy
    from swarmfield.view.to_directory import run_to_directory  # lazy
    from swarmfield.view.video import VideoOptions  # lazy

    asked = "--video" if video else "--gif"
    if (video or gif) and out is None:
        raise ScenarioError(asked, "needs --out DIR (the video is written into the run's folder)")
    for name, value in (("--fps", fps), ("--speed", speed)):
        if value is not None and not (video or gif):
            raise ScenarioError(name, "applies to a video: add --video (and --out DIR)")
    options = (
        VideoOptions(30.0 if fps is None else fps, 1.0 if speed is None else speed, gif) if (video or gif) else None
    )
    scn = load_scenario(scenario, set_ or [])
    live = None
    if view and out is None:
        from swarmfield.view.live import LiveView  # lazy

        live = LiveView.open(scn, force=force)
    bars = bars_for(scn.name, quiet or json_)
    watchers = () if live is None else (live,)
    try:
        if out is not None:
            result, metrics, written = run_to_directory(
                scn, out, force, bars, options, view=view, overrides=tuple(set_ or ())
            )
        else:
            result = simulate(scn, observers=watchers, progress=bars)
            metrics, written = summary(result), []
    except KeyboardInterrupt as exc:  # the live view's recording so far is kept, and said so
        if live is not None:
            live.close()
            if live.saved is not None:
                exc.resume = f"kept a partial {live.saved} (the run up to there; open it with: rerun {live.saved})"
            live = None
        raise
    except BaseException:
        if live is not None:
            live.close(keep=False)  # a run that failed: no recording left behind
            live = None
        raise
    finally:
        bars.close()
        if live is not None:
            live.close()
    if json_:
        print(json_dumps(metrics.to_dict() if per_agent else split_per_agent(metrics)[0]))
        return
    from rich.table import Table  # lazy

    table = Table(title=f"{scn.name}: {scn.n_agents} agents, {metrics.duration:g} s, dt = {scn.dt:g} s")
    table.add_column("metric")
    table.add_column("value")
    for label, values, per_agent in table_rows(metrics):  # every registered metric's rows
        if not per_agent:
            table.add_row(label, _fmt(values))
        elif len(values) <= 12:
            table.add_row(label, ", ".join(f"{x:.3f}" if isinstance(x, float) else str(x) for x in values))
        else:  # a per-agent list is unreadable here; --json has it whole
            table.add_row(label, f"min {min(values):.3f}, mean {sum(values) / len(values):.3f}, max {max(values):.3f}")
    table.caption = "agents are numbered from 0 (the reproduction's report numbers them from 1, as the thesis)"
    con = _console()
    con.print(table)
    if out is not None:
        con.print(f"wrote {', '.join(written)} to {out}")
    # plain print: a path is never wrapped at the terminal's width (it is to be copied)
    if live is not None and live.saved is not None:
        print(f"live view recorded to {live.saved} (open it with: rerun {live.saved})")
    elif view and out is not None and "swarm.rrd" in written:
        print(f"live view recorded to {out / 'swarm.rrd'} (open it with: rerun {out / 'swarm.rrd'})")


@_command()
def animate(
    run_dir: Annotated[Path, typer.Argument(help="A run's folder (from run --out).")],
    gif: GifOption = False,
    fps: FpsOption = 30.0,
    speed: SpeedOption = 1.0,
    out: Annotated[Path | None, typer.Option("--out", help="The video file (default RUN_DIR/swarm.mp4).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing video file.")] = False,
    quiet: QuietOption = False,
) -> None:
    """Draw swarm.mp4 (or swarm.gif) of a run's folder."""
    from swarmfield.view.progress import bars_for  # lazy
    from swarmfield.view.to_directory import animate as draw  # lazy
    from swarmfield.view.video import VideoOptions  # lazy

    options = VideoOptions(fps, speed, gif)
    bars = bars_for("animate", quiet)
    try:
        path = draw(run_dir, options, bars, out, force)
    finally:
        bars.close()
    print(f"wrote {path}")

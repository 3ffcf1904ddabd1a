"""The ``swarmfield`` command. It parses arguments and calls the library; no logic lives here.

Each command imports what it needs when it runs (the imports marked ``# lazy``), so that
``swarmfield --help`` and a bad option answer at once. Any bad input ends with one line on
stderr, ``swarmfield: error: FIELD: PROBLEM``, and exit code 2.
"""

from __future__ import annotations

import atexit
import functools
import os
import signal
import sys
import threading
import warnings
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from swarmfield.errors import ScenarioError, SwarmfieldError, SwarmfieldWarning, one_line
from swarmfield.extras import missing_extra, require
from swarmfield.runtime import clear_stop, request_stop, stop_requested


def _version(value: bool) -> None:
    if value:
        from swarmfield.version import __version__  # lazy

        print(f"swarmfield {__version__}")
        raise typer.Exit()


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Decentralized control of UAV swarms by artificial potential functions.",
)


class _Stopped(Exception):
    """A KeyboardInterrupt carried through typer, which would turn it into a bare exit code 130."""

    def __init__(self, interrupt: KeyboardInterrupt):
        super().__init__("interrupted")
        self.interrupt = interrupt


def _command(*args, **kwargs):
    """``app.command``, with Ctrl-C and SIGTERM reaching :func:`main` with how far the command got."""

    def register(fn):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            try:
                return fn(*a, **k)
            except KeyboardInterrupt as exc:
                raise _Stopped(exc) from None

        return app.command(*args, **kwargs)(wrapper)

    return register


@app.callback()
def _options(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    threads: Annotated[
        int | None,
        typer.Option(
            "--threads",
            help="Threads for the compiled kernels (default: SWARMFIELD_THREADS, else every core).",
        ),
    ] = None,
) -> None:
    """Decentralized control of UAV swarms by artificial potential functions."""
    from swarmfield.runtime import set_threads, threads_from_environment  # lazy

    try:
        from_env = threads_from_environment()
        if threads is not None:
            set_threads(threads)
        elif from_env is not None:
            set_threads(from_env)
    except ValueError as exc:
        field, _, problem = str(exc).partition(": ")
        raise ScenarioError(field, problem) from None


SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a key by dotted path, e.g. controller.repulsive.type=gaussian."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print exactly one JSON object on stdout.")]


def _console():
    from rich.console import Console  # lazy

    return Console()


QuietOption = Annotated[bool, typer.Option("--quiet", help="No progress bar.")]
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


def _fmt(x, depth: int = 0) -> str:
    """A value for the terminal: floats to 6 significant digits (``--json`` keeps them whole), long
    lists as their length and first items."""
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.6g}"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k}: {_fmt(v, depth + 1)}" for k, v in x.items()) + "}"
    if isinstance(x, (list, tuple)):
        if len(x) > 6 and depth == 0:
            return f"{len(x):,}: " + ", ".join(_fmt(v, depth + 1) for v in x[:3]) + ", ... (all in --json)"
        return "[" + ", ".join(_fmt(v, depth + 1) for v in x) + "]"
    return str(x)


@_command("rmin")
def rmin_cmd(
    scenario: Annotated[str, typer.Argument(help="A ring scenario file or a built-in name.")],
    radii: Annotated[str, typer.Option("--radii", help="Grid of start radii START:STOP:STEP, m.")],
    set_: SetOption = None,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Find the minimum safe start radius r_min on a grid of radii."""
    from swarmfield.scenario.load import load_scenario  # lazy
    from swarmfield.studies.rmin import parse_radii, rmin  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    scn = load_scenario(scenario, set_ or [])
    grid = parse_radii(radii)
    res = _under_bars("rmin", quiet or json_, lambda bars: _rmin_with(bars, scn, grid, rmin))
    if json_:
        print(json_dumps(res.to_dict()))
        return
    from rich.table import Table  # lazy

    table = Table(title=f"{scn.name}: r_min = {_fmt(res.r_min)} m")
    for col in ("radius (m)", "min distance (m)", "violation"):
        table.add_column(col)
    for r, d, v in zip(res.radii, res.min_distance, res.violation):
        table.add_row(f"{r:g}", f"{d:.6f}", "yes" if v else "")
    _console().print(table)


def _under_bars(label: str, quiet: bool, fn):
    """``fn(bars)`` with progress bars on a terminal (none with --quiet, --json or a pipe), closed after."""
    from swarmfield.view.progress import bars_for  # lazy

    bars = bars_for(label, quiet)
    try:
        return fn(bars)
    finally:
        bars.close()


def _rmin_with(bars, scn, grid, rmin):
    bars.section(scn.name, len(grid))
    return rmin(scn, grid, bars)


@_command()
def reproduce(
    out: Annotated[Path, typer.Option("--out", help="Folder for report.md, report.html and figures.")] = Path(
        "reproduction"
    ),
    quick: Annotated[bool, typer.Option("--quick", help="Coarser grids and fewer runs (for tests).")] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Replace --out whole even where it holds files this command did not write.")
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Reproduce the thesis's Chapter 2 results and write report.md and report.html."""
    from swarmfield.reproduction.reproduce import reproduce as run_reproduction  # lazy

    con = _console()
    path = _under_bars(
        "reproduce",
        quiet,
        lambda bars: run_reproduction(out, quick=quick, log=lambda msg: con.print(msg), progress=bars, force=force),
    )
    con.print(f"report written to {path} and {path.with_suffix('.html')}")


def _names(values: list[str] | None, option: str) -> list[str] | None:
    """Repeated and comma-separated option values as one list, each once (in the order given);
    None where the option is not given. Given with no name (``--laws=``) is refused, naming
    ``option``: an empty list must not mean the defaults."""
    if not values:
        return None
    names = list(dict.fromkeys(v.strip() for item in values for v in item.split(",") if v.strip()))
    if not names:
        raise ScenarioError(option, "expected at least one name (leave the option out for the default)")
    return names


@_command()
def compare(
    laws: Annotated[list[str] | None, typer.Option("--laws", help="Laws, comma-separated (default: all).")] = None,
    scenarios: Annotated[
        list[str] | None,
        typer.Option(
            "--scenarios",
            help="Scenarios, comma-separated, or 'all' (default: the thesis's: case1_r5, case1_r6, case1_r7, "
            "case1_r8, case2, obstacles_v5, obstacles_v10, obstacles_v15; also head_on and dense_random, "
            "200 agents, and lattices_90, 20,000 agents, which take an hour or more).",
        ),
    ] = None,
    safety: Annotated[list[str] | None, typer.Option("--safety", help="none, cbf or both (default: both).")] = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for comparison.md, comparison.csv, report.html and figures.")
    ] = Path("comparison"),
    force: Annotated[
        bool, typer.Option("--force", help="Replace --out whole even where it holds files this command did not write.")
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Compare control laws, with and without the safety filter, on a matrix of scenarios."""
    from swarmfield.studies.compare import DEFAULT_LAWS, DEFAULT_SCENARIOS, SAFETY, SCENARIOS  # lazy
    from swarmfield.studies.compare import compare as run_compare  # lazy

    con = _console()
    chosen = _names(scenarios, "--scenarios") or DEFAULT_SCENARIOS
    chosen_laws = _names(laws, "--laws") or DEFAULT_LAWS  # before anything runs
    chosen_safety = _names(safety, "--safety") or SAFETY
    _under_bars(
        "compare",
        quiet,
        lambda bars: run_compare(
            chosen_laws,
            tuple(SCENARIOS) if list(chosen) == ["all"] else chosen,
            chosen_safety,
            out,
            log=lambda msg: con.print(msg, highlight=False),
            progress=bars,
            force=force,
        ),
    )
    con.print(f"wrote {out / 'comparison.md'}, {out / 'comparison.csv'}, {out / 'report.html'} and {out / 'figures'}")


def _levels(option: str, text: str | None):
    """Comma-separated numbers; '' or 'none' leaves the factor out; None keeps the default."""

    if text is None:
        return None
    if text.strip().lower() in ("", "none"):
        return ()
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ScenarioError(option, f"expected numbers separated by commas, got {text!r}") from None


@_command()
def degrade(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    laws: Annotated[
        list[str] | None,
        typer.Option("--laws", help="Laws, comma-separated, as compare names them (default: the scenario's own)."),
    ] = None,
    position_noise: Annotated[
        str | None, typer.Option("--position-noise", help="Levels, m (default 0.05,0.1,0.2,0.5; none to skip).")
    ] = None,
    velocity_noise: Annotated[
        str | None, typer.Option("--velocity-noise", help="Levels, m/s (default 0.1,0.2,0.5,1).")
    ] = None,
    latency: Annotated[str | None, typer.Option("--latency", help="Levels, samples (default 1,2,5,10).")] = None,
    loss: Annotated[str | None, typer.Option("--loss", help="Levels, probability (default 0.1,0.3,0.5,0.8).")] = None,
    timeout: Annotated[
        float | None, typer.Option("--timeout", help="Sensing failsafe timeout, s (default none).")
    ] = None,
    predict: Annotated[
        bool, typer.Option("--predict", help="Agents dead-reckon their neighbours over the information's age.")
    ] = False,
    noise: Annotated[str, typer.Option("--noise", help="gaussian or uniform (bounded) sensing noise.")] = "gaussian",
    declare: Annotated[
        bool, typer.Option("--declare", help="Declare each level to the robust safety filter as its bound.")
    ] = False,
    beyond: Annotated[
        float, typer.Option("--beyond", help="Draw errors this many times the declared bounds (with --declare).")
    ] = 1.0,
    set_: SetOption = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for degrade.md, degrade.csv, report.html and figures.")
    ] = Path("degrade"),
    force: Annotated[
        bool, typer.Option("--force", help="Replace --out whole even where it holds files this command did not write.")
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Run one scenario across sensing noise, latency and loss; tabulate and plot what survives."""
    from swarmfield.studies.degrade import DEFAULT_LEVELS  # lazy
    from swarmfield.studies.degrade import degrade as run_degrade  # lazy

    given = {
        "position_noise": _levels("--position-noise", position_noise),
        "velocity_noise": _levels("--velocity-noise", velocity_noise),
        "latency": _levels("--latency", latency),
        "loss": _levels("--loss", loss),
    }
    levels = {f: (DEFAULT_LEVELS[f] if v is None else v) for f, v in given.items()}
    con = _console()
    chosen_laws = _names(laws, "--laws")  # before anything runs; None: the scenario's own law
    _under_bars(
        "degrade",
        quiet,
        lambda bars: run_degrade(
            scenario,
            chosen_laws,
            levels,
            set_ or [],
            timeout,
            out,
            log=lambda msg: con.print(msg, highlight=False),
            predict=predict,
            noise=noise,
            declare=declare,
            beyond=beyond,
            progress=bars,
            force=force,
        ),
    )
    con.print(f"wrote {out / 'degrade.md'}, {out / 'degrade.csv'}, {out / 'report.html'} and {out / 'figures'}")


def _sizes(text: str, option: str) -> list[int]:
    try:
        ns = [int(float(s)) for s in text.split(",") if s.strip()]
    except (ValueError, OverflowError):
        raise ScenarioError(option, f"expected numbers separated by commas, got {text!r}") from None
    if not ns or min(ns) < 2:
        raise ScenarioError(option, "every size must be at least 2")
    return ns


def _law_names(text: str | None, dim: int | None, option: str) -> tuple[str, ...] | None:
    """The laws ``option`` names (any registered), None where it names none (the bench's own)."""
    from swarmfield.benchmarks.laws import check_laws  # lazy

    if text is None:
        return None
    return check_laws((s.strip() for s in text.split(",") if s.strip()), dim, option)


@_command("bench")
def bench_cmd(
    sizes: Annotated[
        str, typer.Option("--sizes", help="Comma-separated swarm sizes, e.g. 1e3,1e4,1e5,1e6.")
    ] = "1e3,1e4,1e5,1e6",
    dim: Annotated[int, typer.Option("--dim", help="2 or 3.")] = 3,
    steps: Annotated[int, typer.Option("--steps", help="Timed RK4 steps per size (after one warm-up).")] = 5,
    no_baseline: Annotated[bool, typer.Option("--no-baseline", help="Skip the cKDTree baseline.")] = False,
    batch: Annotated[
        bool,
        typer.Option("--batch", help="Also: Case I runs per second through the batch loop against a loop of simulate."),
    ] = False,
    runs: Annotated[int, typer.Option("--runs", help="With --batch: Case I runs through sweep.")] = 1000,
    workers: WorkersOption = None,
    laws: Annotated[
        bool, typer.Option("--laws", help="Also: ms per step of every law, with and without the safety filter.")
    ] = False,
    law_sizes: Annotated[str, typer.Option("--law-sizes", help="With --laws: the swarm sizes.")] = "2e4,1e6",
    law_names: Annotated[
        str | None,
        typer.Option(
            "--law-names", help="With --laws: which laws, comma-separated, any registered (default: the five built-in)."
        ),
    ] = None,
    batch_laws: Annotated[
        str | None,
        typer.Option(
            "--batch-laws",
            help="With --batch: the by-law rows' laws, comma-separated, any registered, unfiltered "
            "(default: its own rows, filters included).",
        ),
    ] = None,
    contention: Annotated[
        bool, typer.Option("--contention", help="Also: each size again with one CPU-bound process on a core.")
    ] = False,
    peers: Annotated[
        bool,
        typer.Option("--peers", help="Also: swarmfield against each peer it can import (pyrvo, rvo23d, vmas)."),
    ] = False,
    peer_scale: Annotated[
        float, typer.Option("--peer-scale", help="With --peers: shorten every run by this factor, in (0, 1].")
    ] = 1.0,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Time an exact RK4 step at several swarm sizes against a baseline and a bandwidth bound."""
    from swarmfield.benchmarks.steps import bench  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    ns = _sizes(sizes, "--sizes")
    law_ns = _sizes(law_sizes, "--law-sizes") if laws else []
    if dim not in (2, 3):
        raise ScenarioError("--dim", f"must be 2 or 3, got {dim}")
    chosen = _law_names(law_names, dim, "--law-names") if laws else None
    batch_chosen = _law_names(batch_laws, None, "--batch-laws") if batch else None
    if steps < 1:
        raise ScenarioError("--steps", f"must be at least 1, got {steps}")
    if batch:
        _check_batch(runs, workers)
    if peers and not 0.0 < peer_scale <= 1.0:
        raise ScenarioError("--peer-scale", f"must be in (0, 1], got {peer_scale}")
    con = _console()
    log = (lambda m: None) if json_ else (lambda m: con.print(m))

    def measure(bars) -> dict:
        report = bench(ns, dim=dim, steps=steps, baseline=not no_baseline, log=log, progress=bars)
        if contention:
            from swarmfield.benchmarks.steps import contention as busy_core  # lazy

            report["contention"] = busy_core(ns, dim=dim, steps=max(steps, 10), log=log, progress=bars)
        if laws:
            from swarmfield.benchmarks.laws import LAWS as BENCH_LAWS  # lazy
            from swarmfield.benchmarks.laws import bench_laws  # lazy

            report["laws"] = bench_laws(law_ns, laws=chosen or BENCH_LAWS, dim=dim, log=log, progress=bars)
        if batch:
            from swarmfield.benchmarks.batch import batch_throughput  # lazy

            report["batch"] = batch_throughput(runs, workers, log=log, progress=bars, laws=batch_chosen)
        if peers:
            from swarmfield.benchmarks.peers import bench_peers  # lazy

            try:
                from swarmfield.envs.gym import SwarmVectorEnv  # lazy; needs the rl extra
            except ImportError:
                SwarmVectorEnv = None  # VMAS then skipped, and said so
            got = bench_peers(peer_scale, SwarmVectorEnv, log=log, progress=bars)
            report["peers"], report["peers_skipped"] = got["peers"], got["skipped"]
        return report

    report = _under_bars("bench", quiet or json_, measure)
    if json_:
        print(json_dumps(report))
        return
    _print_bench(con, report, dim)


def _check_batch(runs: int, workers: int | None) -> None:
    if runs < 2:
        raise ScenarioError("--runs", f"must be at least 2, got {runs}")
    if workers is not None and workers < 1:
        raise ScenarioError("--workers", f"a local cluster needs at least 1 process, got {workers}")


def _print_bench(con, report: dict, dim: int) -> None:
    from rich.table import Table  # lazy

    m = report["machine"]
    table = Table(
        title=f"RK4 step, dt = 1 ms, {dim}-D, {m['cpus']} CPUs ({m['threads']} threads, {m['threading_layer']}), "
        f"triad {m['stream_triad_GBps']:.1f} GB/s"
    )
    for col in (
        "N",
        "swarmfield s/step",
        "baseline s/step",
        "speedup",
        "bound s/step",
        "agent-steps/s",
        "peak B/agent",
    ):
        table.add_column(col)
    for r in report["results"]:
        table.add_row(
            str(r["n"]),
            f"{r['swarmfield_s_per_step']:.4g}",
            "-" if r["baseline_s_per_step"] is None else f"{r['baseline_s_per_step']:.4g}",
            "-" if r["speedup"] is None else f"{r['speedup']:.1f}x",
            f"{r['bound_s_per_step']:.3g}",
            f"{r['agent_steps_per_s']:.3g}",
            f"{r['peak_bytes_per_agent']:.0f}",
        )
    con.print(table)
    if "contention" in report:
        busy = Table(title="One CPU-bound process on a core (fair share on 2 cores: 2x)")
        for col in ("N", "quiet s/step", "busy s/step", "slowdown"):
            busy.add_column(col)
        for r in report["contention"]:
            busy.add_row(
                str(r["n"]), f"{r['quiet_s_per_step']:.4g}", f"{r['busy_s_per_step']:.4g}", f"{r['slowdown']:.2f}x"
            )
        con.print(busy)
    if "laws" in report:
        lt = Table(title="Laws: ms per step (RK4, dt = 1 ms; behind the filter its command is held over the step)")
        for col in ("N", "law", "safety", "ms/step", "vs thesis", "peak B/agent", "engine"):
            lt.add_column(col)
        for r in report["laws"]:
            ratio = "-" if r["vs_thesis"] is None else f"{r['vs_thesis']:.2f}x"
            lt.add_row(
                str(r["n"]), r["law"], r["safety"], f"{r['s_per_step'] * 1e3:.4g}", ratio,
                f"{r['peak_bytes_per_agent']:.0f}", r["engine"],
            )  # fmt: skip
        con.print(lt)
    if "batch" in report:
        _print_batch(report["batch"])
    for r in report.get("peers", []):
        print(
            f"peer {r['peer']}: {r['scenario']}, N = {r['n']}, {r['dim']}-D: peer {r['peer_s']:.4g} s, "
            f"swarmfield {r['swarmfield_s']:.4g} s, ratio {r['ratio']:.2f} (at most 1: swarmfield at least as fast)"
        )
    for r in report.get("peers_skipped", []):
        print(f"peer {r['peer']}: skipped, {r['reason']} ({r['install']})")


def _print_batch(r: dict) -> None:
    s = r["sweep"]
    print(f"{r['workload']}; {r['machine']['cpus']} CPUs")
    print(
        f"sweep, {r['workers']} processes: {r['runs']} runs in {s['wall_s']:.2f} s = {s['runs_per_s']:.1f} runs/s "
        f"(cluster start {s['cluster_start_s']:.2f} s; {s['runs_per_s_after_start']:.1f} runs/s after it)"
    )
    e, lo = r["engine"], r["loop"]
    print(f"batch loop in this process: {e['runs']} runs in {e['wall_s']:.2f} s = {e['runs_per_s']:.1f} runs/s")
    print(f"loop of simulate(): {lo['runs']} runs in {lo['wall_s']:.2f} s = {lo['runs_per_s']:.1f} runs/s")
    print(f"sweep / loop = {r['sweep_over_loop']:.1f}x; batch loop / loop = {r['engine_over_loop']:.1f}x")
    for row in r.get("laws", []):
        print(
            f"  {row['law']} ({row['safety']}): a batch of {row['runs']} runs {row['runs_per_second']:.1f} runs/s; "
            f"loop of simulate() {row['baseline_runs_per_second']:.1f} runs/s "
            f"({row['runs_per_second'] / row['baseline_runs_per_second']:.1f}x)"
        )


def _agent_items(items: list[str] | None, option: str, sep: str, convert) -> dict[int, object]:
    """``AGENT<sep>VALUE`` options as {agent: value}; one clear line where one does not parse, or
    where an agent is given twice (one value per agent: the first was once silently replaced)."""
    out: dict[int, object] = {}
    for item in items or []:
        agent, found, value = item.partition(sep)
        try:
            if not found:
                raise ValueError
            j, got = int(agent), convert(value)
        except ValueError:
            raise ScenarioError(option, f"expected AGENT{sep}VALUE, got {item!r}") from None
        if j in out:
            raise ScenarioError(option, f"agent {j} is given twice ({item!r}); give each agent once")
        out[j] = got
    return out


def _origin(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise ScenarioError("--origin", f"expected N,E,D in metres, got {text!r}")
    if max(abs(v) for v in values) > 1e6:  # beyond it every position would read as a telemetry fault
        raise ScenarioError("--origin", f"expected each of N,E,D within 1e6 m, got {text!r}")
    return values


@_command()
def fly(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    link: Annotated[
        list[str] | None,
        typer.Option("--link", help="A vehicle's MAVLink address (udpout:HOST:PORT, tcp:HOST:PORT...)."),
    ] = None,
    sysid: Annotated[
        str | None, typer.Option("--sysid", help="Comma-separated system ids, one per agent (default: who answers).")
    ] = None,
    autopilot: Annotated[
        str, typer.Option("--autopilot", help="auto (from the heartbeat), px4 or ardupilot.")
    ] = "auto",
    origin: Annotated[
        str, typer.Option("--origin", help="N,E,D (m) of the scenario's origin in the vehicles' local frame.")
    ] = "0,0,0",
    failsafe: Annotated[
        list[str] | None,
        typer.Option("--failsafe", help="On a lost link: hold, brake or land; AGENT=MODE for one agent."),
    ] = None,
    link_timeout: Annotated[
        float,
        typer.Option("--link-timeout", help="Seconds without telemetry before a link is lost (simulated in lockstep)."),
    ] = 1.0,
    connect_timeout: Annotated[
        float, typer.Option("--connect-timeout", help="Seconds to wait for each vehicle's first heartbeat.")
    ] = 5.0,
    lockstep: Annotated[
        bool,
        typer.Option("--lockstep", help="Tick on the vehicles' telemetry stamps (swarmfield sim-vehicle --lockstep)."),
    ] = False,
    peer_timeout: Annotated[
        float,
        typer.Option("--peer-timeout", help="Lockstep: wall-clock seconds a tick waits for a vehicle before going on."),
    ] = 10.0,
    log: Annotated[Path, typer.Option("--log", help="Parquet log of every message sent and received.")] = Path(
        "fly-log.parquet"
    ),
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing --log file.")] = False,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print what would be sent; connect to nothing.")] = False,
    set_: SetOption = None,
    json_: JsonOption = False,
) -> int:
    """Fly a scenario's law on MAVLink vehicles (PX4 OFFBOARD or ArduPilot GUIDED), one link or system id per agent.

    Exit codes: 0 flown to the end; 2 bad input (nothing sent); 3 flown to the end with vehicles
    lost, at fault, taken over (disarmed or switched out of OFFBOARD/GUIDED) or that refused to
    arm or switch (named in one line); 1 an error in the loop (every vehicle sent its failsafe
    first); 130 or 143 interrupted (every vehicle braked, the log kept and marked incomplete).
    """
    require("pymavlink", "fly")  # before anything runs: the mavlink extra
    from swarmfield.mavlink.bridge import Bridge  # lazy
    from swarmfield.mavlink.bridge import dry_run as plan  # lazy
    from swarmfield.mavlink.bridge_state import FAILSAFES  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    scn = load_scenario(scenario, set_ or [])
    ids = None
    if sysid is not None:
        try:
            ids = [int(v) for v in sysid.split(",") if v.strip()]
        except ValueError:
            raise ScenarioError("--sysid", f"expected comma-separated whole numbers, got {sysid!r}") from None
    default = None
    per_agent = {}
    for item in failsafe or []:
        if "=" in item:
            for i, mode in _agent_items([item], "--failsafe", "=", str).items():
                if per_agent.get(i, mode) != mode:  # which one was meant cannot be told
                    raise ScenarioError("--failsafe", f"agent {i} given both {per_agent[i]} and {mode}")
                per_agent[i] = mode
        elif item in FAILSAFES:
            if default not in (None, item):
                raise ScenarioError("--failsafe", f"given both {default} and {item} for every agent")
            default = item
        else:
            raise ScenarioError("--failsafe", f"expected one of {', '.join(FAILSAFES)} or AGENT=MODE, got {item!r}")
    for name, value in (("--link-timeout", link_timeout), ("--connect-timeout", connect_timeout),
                        ("--peer-timeout", peer_timeout)):  # fmt: skip
        if not (value > 0 and np.isfinite(value)):
            raise ScenarioError(name, f"must be > 0 s, got {value}")
    default = default or "brake"
    where = _origin(origin)
    if dry_run:
        for line in plan(scn, list(link or []), ids, autopilot, where):
            print(line)
        return 0
    if log.exists() and log.is_dir():
        raise ScenarioError("--log", f"{log} is a folder")
    if os.path.lexists(log) and not force:  # a symlink too, dangling or not: it is replaced, never followed
        raise ScenarioError("--log", f"{log} exists: give --force to overwrite it, or another --log")
    if not log.parent.is_dir():
        raise ScenarioError("--log", f"{log.parent} is not a folder")
    bridge = Bridge(
        scn, list(link or []), ids, autopilot, where, default, per_agent, link_timeout, lockstep, connect_timeout,
        peer_timeout,
    )  # fmt: skip
    try:  # the log streams to a file beside --log as the flight goes (mavlink.flightlog): found writable now
        bridge.log.open(log)
    except OSError as err:
        raise ScenarioError("--log", f"cannot write a file in {log.parent} ({err.strerror or err})") from None
    failure = None
    stop = None
    log_error = None
    try:
        bridge.connect()
        bridge.arm()
        report = bridge.fly()
    except SwarmfieldError:
        raise
    except KeyboardInterrupt as exc:
        stop = exc
        raise
    except Exception as exc:  # noqa: BLE001 - the loop's own error: the vehicles got their failsafe (Bridge.fly)
        failure = exc
    finally:
        bridge.close()
        if bridge.started:  # commands went out: the log is kept, an interrupted flight's too
            outcome = "complete" if bridge.complete else ("error" if failure is not None else "interrupted")
            try:
                bridge.log.write(log, bridge.complete, outcome)
            except OSError as err:  # the vehicles already had their failsafe: one line, not a traceback
                kept = f"; the rows so far stay in {bridge.log.stream}" if bridge.log.stream else ""
                log_error = f"the log could not be written to {log} ({err.strerror or err}){kept}"
        else:  # nothing was sent: no log
            bridge.log.discard()
        if stop is not None:
            if log_error is not None:
                stop.resume = f"every vehicle was sent its failsafe; {log_error}"
            if json_:  # the one JSON object --json promises, marked interrupted
                name = signal.Signals(getattr(stop, "signum", signal.SIGINT)).name
                kept = None if log_error or not bridge.started else str(log)
                print(json_dumps({"complete": False, "interrupted": name, "started": bridge.started, "log": kept}))
    if failure is not None:
        what = one_line(f"{type(failure).__name__}: {failure}", 300)
        kept = (
            f"every vehicle was sent its failsafe; {log_error or f'the log so far is in {log} (incomplete)'}"
            if bridge.started
            else "nothing was sent to the vehicles"
        )
        print(f"swarmfield: error: fly: {what}; {kept}", file=sys.stderr)
        return 1
    report["log"] = None if log_error else str(log)
    if not report["complete"]:  # stopped by a signal: the vehicles were braked, the log kept
        interrupt = KeyboardInterrupt()
        interrupt.signum = stop_requested() or signal.SIGINT
        interrupt.t_reached = bridge.t
        kept = log_error or f"the log so far is in {log} (swarmfield.complete: false)"
        interrupt.resume = f"every vehicle was braked; {kept}"
        if json_:  # the one JSON object --json promises, marked interrupted
            report["interrupted"] = signal.Signals(interrupt.signum).name
            print(json_dumps(report))
        raise interrupt
    if log_error is not None:
        if json_:
            print(json_dumps(report))
        print(
            f"swarmfield: error: --log: {log_error}; the flight ran to its end (every vehicle braked)", file=sys.stderr
        )
        return 1
    if json_:
        print(json_dumps(report))
    else:
        con = _console()
        t_c = report["convergence_time"]
        d = report["min_distance"]
        con.print(f"flew {scn.name}: {report['ticks']} ticks of {report['control_period']:g} s; "
                  f"t_c = {'not converged' if t_c is None else f'{t_c:.3f} s'}, least distance "
                  f"{'n/a' if d is None else f'{d:.3f} m'}")  # fmt: skip
        for e in report["events"]:
            who = e.get("link") or ("fleet" if e["agent"] == -1 else f"agent {e['agent']}")
            con.print(f"{who}: {e['event']} at t = {e['t']:.3f} s ({e.get('why') or e.get('failsafe')})")
        if report["clock_slips"]:
            con.print(f"the control clock slipped {report['clock_slips']} time(s) (ticks more than "
                      f"{report['clock_slip_tolerance']:g} s late; the latest {report['worst_lag']:.3f} s)")  # fmt: skip
        for lk, address in zip(report["links"], link or [], strict=False):
            if lk.get("foreign_datagrams"):
                con.print(f"{address}: {lk['foreign_datagrams']} datagram(s) from foreign addresses dropped")
        con.print(f"{report['messages_sent']} messages sent, {report['messages_received']} received; log: {log}")
    out = bridge.left_out_line()
    if out:
        print(f"swarmfield: flight ended with {out}", file=sys.stderr)
        return 3
    return 0


@_command("sim-vehicle")
def sim_vehicle(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name (its vehicles: multirotor).")],
    port: Annotated[int, typer.Option("--port", help="Vehicle i listens on 127.0.0.1:PORT+i, system id i+1.")] = 14540,
    autopilot: Annotated[str, typer.Option("--autopilot", help="px4 or ardupilot: whose mode protocol.")] = "px4",
    lockstep: Annotated[
        bool, typer.Option("--lockstep", help="Advance a tick once every vehicle has its setpoint (deterministic).")
    ] = False,
    speed: Annotated[float, typer.Option("--speed", help="Without --lockstep: simulated seconds per second.")] = 1.0,
    silence: Annotated[
        list[str] | None, typer.Option("--silence", help="AGENT@T: that vehicle's link goes silent at T s.")
    ] = None,
    refuse_arm: Annotated[
        list[int] | None, typer.Option("--refuse-arm", help="An agent whose vehicle denies arming.")
    ] = None,
    setpoint_timeout: Annotated[
        float,
        typer.Option(
            "--setpoint-timeout", help="Offboard-loss timeout, s (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT)."
        ),
    ] = 0.5,
    final: Annotated[
        Path | None, typer.Option("--final", help="Write the final states and events here (JSON).")
    ] = None,
    telemetry: Annotated[
        str,
        typer.Option(
            "--telemetry", help="local_position_ned, or odometry (velocity on body axes, FRD, with the attitude)."
        ),
    ] = "local_position_ned",
    home: Annotated[
        str | None,
        typer.Option("--home", help="LAT,LON,ALT (deg, deg, m AMSL) of the local frame's origin (PX4 SITL's)."),
    ] = None,
    vehicle: Annotated[
        str | None,
        typer.Option(
            "--vehicle",
            help="multirotor or rotorpy (RotorPy's quadrotors, attitude and rotors): the model every vehicle flies "
            "(swarm.vehicle; its parameters by --set swarm.vehicle={type: rotorpy, parameters: crazyflie}).",
        ),
    ] = None,
    set_: SetOption = None,
) -> None:
    """Simulated MAVLink vehicles on 127.0.0.1, one per agent, flying swarmfield's vehicle model."""
    require("pymavlink", "sim-vehicle")  # before anything runs: the mavlink extra
    from swarmfield.mavlink.simstate import DEFAULT_HOME  # lazy
    from swarmfield.mavlink.simvehicle import SimFleet  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy

    if vehicle is not None:  # a model that tracks a velocity setpoint, as a MAVLink vehicle does
        from swarmfield.registry import VEHICLES  # lazy

        able = [n for n, cls in VEHICLES.items() if cls.tracks_setpoint]
        if vehicle not in able:
            raise ScenarioError("--vehicle", f"{' or '.join(able)}, got {vehicle!r}")
    scn = load_scenario(scenario, [*(set_ or []), *([f"swarm.vehicle={vehicle}"] if vehicle else [])])
    if not 0 < port < 65536 - scn.n_agents:
        raise ScenarioError("--port", f"must leave room for {scn.n_agents} ports below 65536, got {port}")
    if not (speed > 0 and np.isfinite(speed)):
        raise ScenarioError("--speed", f"must be > 0, got {speed}")
    if not 0 < setpoint_timeout <= 60:
        raise ScenarioError("--setpoint-timeout", f"must be in (0, 60] s, got {setpoint_timeout}")
    silent = _agent_items(silence, "--silence", "@", float)
    for i, at in silent.items():
        if not 0 <= i < scn.n_agents:
            raise ScenarioError("--silence", f"agent {i} is not in 0..{scn.n_agents - 1}")
        if not (np.isfinite(at) and at >= 0):
            raise ScenarioError("--silence", f"agent {i}: the time must be finite and >= 0 s, got {at}")
    if final is not None:  # checked before any port opens: a flight is not lost to a bad path at its end
        if final.is_dir():
            raise ScenarioError("--final", f"{final} is a folder")
        if not final.parent.is_dir():
            raise ScenarioError("--final", f"{final.parent} is not a folder")
        if not os.access(final.parent, os.W_OK):
            raise ScenarioError("--final", f"{final.parent} is not writable")
    home_at = DEFAULT_HOME
    if home is not None:
        try:
            home_at = tuple(float(h) for h in home.split(","))
        except ValueError:
            raise ScenarioError("--home", f"expected LAT,LON,ALT (three numbers), got {home!r}") from None
        if len(home_at) != 3:
            raise ScenarioError("--home", f"expected LAT,LON,ALT (three numbers), got {home!r}")
    fleet = SimFleet(
        scn, port, autopilot, lockstep, speed, silent, tuple(refuse_arm or ()), setpoint_timeout, telemetry=telemetry,
        home=home_at,
    )  # fmt: skip
    try:
        report = fleet.run(out=final)
    finally:
        fleet.close()
    ignored = sum(sum(d.values()) for d in report["setpoints_ignored"])
    print(
        f"simulated {fleet.n} vehicles to t = {report['t']:.3f} s; events: {len(report['events']) + sum(report['events_left_out'].values())}; "
        f"setpoints ignored or not fully flown: {ignored}; commands denied: {sum(report['commands_denied'])}; "
        f"messages dropped: {sum(report['messages_dropped'])}; garbage datagrams: {sum(report['garbage_datagrams'])}; "
        f"clock slips: {report['clock_slips']}"
    )


@_command()
def agents(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    transport: Annotated[str, typer.Option("--transport", help="How the agents talk: zenoh.")] = "zenoh",
    lockstep: Annotated[
        bool, typer.Option("--lockstep", help="A barrier per control step: the trajectory of swarmfield run.")
    ] = False,
    host: Annotated[
        str, typer.Option("--host", help="The address the agents listen on (IPv4, IPv6 such as ::1, or a name).")
    ] = "127.0.0.1",
    port: Annotated[
        int | None,
        typer.Option("--port", help="Agent i listens on PORT+i, the observer on PORT+N (default: free ports)."),
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option("--connect", help="Also connect to this Zenoh endpoint (a router), e.g. tcp/10.0.0.1:7447."),
    ] = None,
    timeout: Annotated[float, typer.Option("--timeout", help="Seconds of silence before a neighbour is lost.")] = 2.0,
    kill: Annotated[
        list[str] | None,
        typer.Option("--kill", help="AGENT@T: kill that agent's process at T s, 0 <= T <= duration (a drill)."),
    ] = None,
    set_: SetOption = None,
    json_: JsonOption = False,
) -> int:
    """Fly a scenario as one operating-system process per agent, talking over Zenoh."""
    from swarmfield.fleet.orchestrate import TRANSPORTS, run_agents  # lazy
    from swarmfield.fleet.wire import check_endpoint, endpoint  # lazy
    from swarmfield.metrics.summary import split_per_agent, summary  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    if transport not in TRANSPORTS:
        raise ScenarioError("--transport", f"expected one of {', '.join(TRANSPORTS)}, got {transport!r}")
    scn = load_scenario(scenario, set_ or [])
    ends = tuple(check_endpoint(e) for e in connect or [])
    host = _check_host(host)
    check_endpoint(endpoint(host, 7447), "--host")
    if port is not None and not 0 < port < 65535 - scn.n_agents:
        raise ScenarioError("--port", f"must leave room for {scn.n_agents + 1} ports below 65536, got {port}")
    if not timeout > 0:
        raise ScenarioError("--timeout", f"must be > 0 s, got {timeout}")
    drills = _agent_items(kill, "--kill", "@", float)
    fleet = run_agents(scn, lockstep, host, port, ends, timeout, drills)
    values = split_per_agent(summary(fleet.result))[0]
    if not lockstep:
        values["measured"] = fleet.measured
    # each only where there is something to say: a clean lockstep run prints the keys of run --json
    events = fleet.events
    if events:
        values["events"] = events
    if fleet.lockstep_lost:
        values["lockstep_lost"] = fleet.lockstep_lost
    if fleet.dropped:
        values["dropped"] = fleet.dropped
    if fleet.killed:
        values["killed"] = {str(j): t for j, t in sorted(fleet.killed.items())}
    if fleet.died:
        values["died"] = {str(j): d for j, d in sorted(fleet.died.items())}
    if json_:
        print(json_dumps(values))
        return _agents_exit(fleet)
    con = _console()
    mode = "lockstep" if lockstep else "free-running"
    con.print(f"{scn.name}: {scn.n_agents} agent processes over Zenoh, {mode}")
    for key in ("convergence_time", "min_distance", "security_violation"):
        if key in values:
            con.print(f"{key}: {_fmt(values[key])}")
    for e in events:
        what = {"killed": "killed by --kill", "died": f"its process died (exit code {e.get('code')})"}
        text = what.get(e["event"], f"{e['event']} {e.get('neighbour', '')}")
        con.print(f"agent {e['agent']}: {text} at t = {e['t']:.3f} s", markup=False)
    if fleet.measured:
        m = fleet.measured
        con.print(f"measured: information age median {m.get('info_age_p50', 0):.4f} s, p95 {m.get('info_age_p95', 0):.4f} s, "
                  f"loss {m['loss']:.3%}; as a sensing section: {m.get('sensing')}")  # fmt: skip
    if fleet.dropped:
        d = fleet.dropped
        reasons = ", ".join(f"{reason}: {count}" for reason, count in sorted(d["by_reason"].items()))
        con.print(f"dropped {d['total']} messages that were not the schema ({reasons}), "
                  f"counted by {', '.join(d['by_receiver'])}", markup=False, soft_wrap=True)  # fmt: skip
    if fleet.lockstep_lost:
        con.print(f"lockstep lost {len(fleet.lockstep_lost)} times a neighbour that was alive: "
                  "this trajectory is not the simulator's", markup=False, soft_wrap=True)  # fmt: skip
    return _agents_exit(fleet)


def _check_host(host: str) -> str:
    """``--host``: an address (IPv4 or IPv6, ``::1`` or ``[::1]``) or name of this machine, where the
    agents can listen; returns it as a socket takes it (an IPv6 address without its brackets).

    Another machine's address (8.8.8.8) cannot be bound, and was a traceback after 200 tries at a
    free port: it is bound here once, on the family of the address, before anything starts."""
    import ipaddress
    import socket

    bare = host.strip()
    if bare.startswith("[") and bare.endswith("]"):
        bare = bare[1:-1]
    try:
        v6 = isinstance(ipaddress.ip_address(bare), ipaddress.IPv6Address)
    except ValueError:
        v6 = False  # a host name: resolved as it is bound
        bare = host
    if v6 and "%" in bare:
        raise ScenarioError("--host", f"{host!r} has a zone (%...): give a global or loopback IPv6 address")
    sock = socket.socket(socket.AF_INET6 if v6 else socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind((bare, 0))
    except (OSError, UnicodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ScenarioError(
            "--host", f"{host!r} is not an address of this machine the agents can listen on ({why})"
        ) from None
    finally:
        sock.close()
    return bare


def _agents_exit(fleet) -> int:
    """0, or 1 (a failed run) with one line naming the agents whose process died (a ``--kill`` drill
    is not one) and the live neighbours a lockstep run lost (docs/agents.md, "Exit codes")."""
    lines = [line for line in (fleet.died_line(), fleet.lockstep_line()) if line]
    if not lines:
        return 0
    print("swarmfield: error: " + "; ".join(lines), file=sys.stderr)
    return 1


@_command()
def validate(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    set_: SetOption = None,
) -> None:
    """Check a scenario file and say what is wrong (exit 2) or that it is valid."""
    from swarmfield.engine.run import preflight  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy

    scn = load_scenario(scenario, set_ or [])
    preflight(scn)  # the run's own checks: budget, generators, engine, vehicles
    print(f"{scenario}: valid ({scn.n_agents} agents, {len(scn.targets)} targets, {len(scn.obstacles)} obstacles)")


@_command()
def clean(out: Annotated[Path, typer.Argument(help="An --out folder whose writer was killed.")]) -> None:
    """Remove the staging folders a killed run left beside an --out folder (the next run does it too)."""
    from swarmfield.view.output import clean_stale  # lazy

    removed = clean_stale(out)
    for stage in removed:
        print(f"removed {stage}")
    if not removed:
        print(f"{out}: no stale staging folders")


OutStudy = Annotated[Path | None, typer.Option("--out", help="The study's folder (default: STUDY's name + -sweep).")]
WorkersOption = Annotated[
    int | None,
    typer.Option("--workers", help="Processes of a local Dask cluster (default: one per core); 0 runs here, serially."),
]
SchedulerOption = Annotated[
    str | None, typer.Option("--scheduler", help="Address of a running Dask scheduler, e.g. tcp://HOST:8786.")
]


def _with_progress(label: str, quiet: bool, fn):
    """``fn(progress)`` with a progress bar on a terminal (none with --quiet, --json or a pipe)."""
    from swarmfield.studies.progress import progress_for  # lazy

    bar = progress_for(label, quiet)
    try:
        return fn(bar)
    finally:
        if bar is not None:
            bar.stop()


def _study_report(label: str, quiet: bool, json_: bool, fn):
    """A study command's report: ``fn(progress)`` under a bar; with --json printed whole (returns None)."""
    from swarmfield.view.output import json_dumps  # lazy

    report = _with_progress(label, quiet or json_, fn)
    if json_:
        print(json_dumps(report.to_dict()))
        return None
    return report


def _study_folder(study: str, out: Path | None, kind: str) -> Path:
    """``--out``, or the study's name with ``-sweep``, ``-tune`` or ``-falsify``."""
    return out if out is not None else Path(f"{Path(study).stem}-{kind}")


@_command()
def sweep(
    study: Annotated[str, typer.Argument(help="A study file (docs/studies.md).")],
    out: OutStudy = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    force: Annotated[bool, typer.Option("--force", help="Start over in a folder that holds something else.")] = False,
    dashboard: Annotated[
        bool, typer.Option("--dashboard", help="Serve the local cluster's Dask dashboard (:8787).")
    ] = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run every run of a study to a Parquet dataset (resumes where it stopped)."""
    from swarmfield.studies.sweep import sweep as run_sweep  # lazy

    folder = _study_folder(study, out, "sweep")
    report = _with_progress(
        "sweep", quiet or json_, lambda bar: run_sweep(study, folder, workers, scheduler, force, dashboard, bar)
    )
    if json_:
        from swarmfield.view.output import json_dumps  # lazy

        print(json_dumps(report.to_dict()))
    else:
        rate = report.to_dict()["runs_per_s"]
        print(
            f"{report.total} runs: {report.skipped} already done, {report.ok} ok, {report.errors} failed now, "
            f"in {report.wall_s:.1f} s"
            + (f" ({rate:.1f} runs/s)" if rate and report.ok + report.errors else "")
            + f" on {report.executor}; dataset in {report.out}"
        )
    if report.errors:  # the dataset is written, rows and all, but not every run ran: not a success
        print(
            f"swarmfield: error: sweep: {report.errors} of {report.total} runs failed (their rows say status "
            f"error and why, in {report.out})",
            file=sys.stderr,
        )
        return 1
    return None


@_command()
def tune(
    study: Annotated[str, typer.Argument(help="A study file with a tune section (docs/studies.md).")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for the results (default: STUDY's name + -tune).")
    ] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    trials: Annotated[
        int | None, typer.Option("--trials", help="Trials in all (default: the file's tune.trials).")
    ] = None,
    storage: Annotated[
        str | None, typer.Option("--storage", help="An optuna storage URL (default: sqlite in --out).")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Start over in a folder that holds something else.")] = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Tune parameters for an objective under constraints with optuna (resumes from its storage)."""
    from swarmfield.studies.tune import tune as run_tune  # lazy

    folder = _study_folder(study, out, "tune")
    report = _with_progress(
        "tune", quiet or json_, lambda bar: run_tune(study, folder, workers, scheduler, trials, storage, force, bar)
    )
    if json_:
        from swarmfield.view.output import json_dumps  # lazy

        print(json_dumps(report.to_dict()))
    else:
        _print_tune(report)
    if report.best is None:  # nothing to use (a Pareto front has a best too): not a success
        why = "no trial completed" if report.complete == 0 else "no trial was feasible"
        print(
            f"swarmfield: error: tune: {why} ({report.complete} of {report.trials} complete, {report.feasible} "
            f"feasible); nothing written to best.yaml, the trials are kept in {report.out}",
            file=sys.stderr,
        )
        return 1
    return None


def _print_tune(report) -> None:
    """A tune's report for the terminal."""
    base = report.baseline
    print(f"{report.complete} of {report.trials} trials complete, {report.feasible} feasible ({report.wall_s:.1f} s)")
    if report.complete == 0 and report.first_failure:
        print(f"no trial completed: {one_line(report.first_failure, 300)}")
    if "values" in base:
        print(
            f"the study's own scenario: {_fmt(base['values'])}, constraints {'hold' if base['feasible'] else 'violated'}"
        )
    if report.best is None:
        print("no feasible trial yet: nothing written to best.yaml")
    else:
        b = report.best
        print(f"best feasible trial {b['number']}: {_fmt(b['values'])} with {_fmt(b['params'])}")
        print(f"wrote {Path(report.out) / 'best.yaml'}, trials.parquet and history.png to {report.out}")
    for t in report.pareto:
        print(f"  Pareto: trial {t['number']}: {_fmt(t['values'])} with {_fmt(t['params'])}")


@_command()
def falsify(
    study: Annotated[str, typer.Argument(help="A study file with a falsify section (docs/studies.md).")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for the results (default: STUDY's name + -falsify).")
    ] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    budget: Annotated[int | None, typer.Option("--budget", help="Runs for the search (default: the file's).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace a non-empty --out folder.")] = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Search for the worst start (and gains, errors, wind) by CMA-ES, beside random sampling."""
    from swarmfield.studies.falsify import falsify as run_falsify  # lazy

    folder = _study_folder(study, out, "falsify")
    report = _study_report(
        "falsify", quiet, json_, lambda bar: run_falsify(study, folder, workers, scheduler, budget, force, bar)
    )
    if report is None:
        return
    print(f"robustness: {report.robustness}; the study's own point: {_fmt(report.nominal_margin)}")
    for name, got in (("CMA-ES", report.cmaes), ("random sampling", report.random)):
        if got is None:
            continue
        if got["worst_margin"] is None:  # not one run measured: no claim either way
            why = got.get("first_failure") or "no robustness"
            print(f"{name}: all {got['evaluations']} runs failed ({why}); no verdict")
            continue
        found = "a violation found" if got["violation_found"] else "no violation found"
        failed = f", {got['failed']} failed" if got.get("failed") else ""
        own = " (the study's own point)" if got.get("worst_is_start") else ""
        print(f"{name}: worst margin {_fmt(got['worst_margin'])}{own} in {got['evaluations']} runs{failed}; {found}")
        if got.get("violations"):  # the search's own violating runs (a violating start is said above)
            inside, outside = got["violations_inside_assumptions"], got["violations_outside_assumptions"]
            print(
                f"  {got['violations']} violating runs: {inside} from a start inside the safety filter's stated "
                f"assumptions (a real break), {outside} from outside them"
            )
        start = got.get("worst_start")
        if start is not None:
            where = "inside" if start["inside_assumptions"] else "outside"
            why = "; ".join(start["outside_because"])
            print(f"  its start: {where} the safety filter's stated assumptions" + (f" ({why})" if why else ""))
    if report.counterexample:
        print(f"counterexample: {report.counterexample} (swarmfield run on it reproduces the margin)")


@_command()
def plot(
    folder: Annotated[Path, typer.Argument(help="A study's folder (from swarmfield sweep).")],
    x: Annotated[str, typer.Option("--x", help="The axis along x (a study axis's key).")],
    z: Annotated[str, typer.Option("--z", help="The metric drawn (a scalar key of run --json).")],
    y: Annotated[str | None, typer.Option("--y", help="A second axis: a heat map instead of a curve.")] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="The figure (.png, .svg, .pdf); default DIR/_plots/.")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an --out figure, or its .json or .html beside it, already there.")
    ] = False,
    json_: JsonOption = False,
) -> None:
    """Draw a metric of a study over one axis (a curve) or two (a heat map), with r_min over a radius axis."""
    import numpy as np  # lazy

    from swarmfield.studies.maps import write_map  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    path, m = write_map(folder, x, z, y, out, force)
    if json_:
        print(json_dumps({"figure": str(path), **m.to_dict()}))
        return
    if m.dropped:
        print(f"left out {m.dropped} row{'s' * (m.dropped != 1)} whose axis value is not a finite number")
    if m.partial:
        shown = len(m.missing_points())
        print(
            f"partial dataset: {m.rows} of {m.runs} runs"
            + (f"; {shown} point{'s' * (shown != 1)} not run yet, marked x in the figure" if shown else "")
            + "; run the same sweep again to finish it"
        )
    if m.r_min is not None:
        partial = m.partial_r_min or {}

        def entry(k, v) -> str:
            n = partial.get(k, 0)
            mark = f" (partial: {n} {'radius' if n == 1 else 'radii'} not run yet)" if n else ""
            if not mark and k is None and m.partial:  # every radius has a row, not every row is there
                mark = " (from a partial dataset)"
            return (f"{k:g}: " if k is not None else "") + _fmt(v) + mark

        items = {**m.r_min, **{k: None for k in partial if k not in m.r_min}}
        shown = ", ".join(
            entry(k, v) if k in m.r_min else f"{k:g}: not run yet"
            for k, v in sorted(items.items(), key=lambda kv: -np.inf if kv[0] is None else kv[0])
        )
        print(f"r_min (m){'' if None in m.r_min else ' by ' + (m.y if m.x.endswith('ring.radius') else m.x)}: {shown}")
    print(f"wrote {path}")


@_command()
def scenarios() -> None:
    """List the built-in scenarios."""
    from swarmfield.scenario.load import builtin_names, load_scenario  # lazy
    from swarmfield.studies.compare import DEFAULT_SCENARIOS, SCENARIOS  # lazy

    names = builtin_names()
    width = max(map(len, [*names, *SCENARIOS]))
    print("Built-in scenarios (run, validate, show):")
    for name in names:
        print(f"  {name:{width}s} {load_scenario(name).description}")
    print("Scenarios of compare (--scenarios; * runs by default):")
    for name, (_, _, what) in SCENARIOS.items():
        print(f"{'*' if name in DEFAULT_SCENARIOS else ' '} {name:{width}s} {what}")
    from swarmfield.studies.spec import builtin_studies, load_study  # lazy

    print("Built-in studies (sweep, tune, falsify; docs/studies.md):")
    for name in builtin_studies():
        study, _ = load_study(name)
        kind = "falsify" if study.falsify else "tune" if study.tune else "sweep"
        print(f"  {name:{max(width, 18)}s} {kind}: {(study.description or '').strip()}".rstrip(": "))


@_command()
def show(name: Annotated[str, typer.Argument(help="A built-in scenario name.")]) -> None:
    """Print a built-in scenario's YAML, to copy and edit."""
    from swarmfield.scenario.load import builtin_text  # lazy

    sys.stdout.write(builtin_text(name))


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turn every bad input into one line and exit code 2."""
    args = sys.argv[1:] if argv is None else argv
    # the command line writes figures to files only: no display backend (a library must not choose one)
    os.environ.setdefault("MPLBACKEND", "Agg")
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    # SIGINT and SIGTERM ask the run to stop at its next step (runtime.request_stop): it closes its
    # stream, keeps what it wrote, and this prints one line and exits 130 or 143
    previous = (
        {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)} if _main_thread() else {}
    )
    try:
        result = app(args=args, standalone_mode=False, prog_name="swarmfield")
    except _Stopped as stop:  # SIGINT, or SIGTERM (see main), carried past typer
        exc = stop.interrupt
        print(f"swarmfield: {_interrupted(exc)}", file=sys.stderr)
        return 128 + getattr(exc, "signum", signal.SIGINT)
    except SwarmfieldError as exc:
        print(f"swarmfield: error: {exc}", file=sys.stderr)
        return exc.exit_code  # 2, bad input; 1, a run that failed (agents' FleetError)
    except ModuleNotFoundError as exc:  # an optional extra's package, wherever a command imports it
        names = {c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands}
        missing = missing_extra(exc, next((a for a in args if a in names), None))
        if missing is None:
            raise
        print(f"swarmfield: error: {missing}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - usage errors of the CLI layer
        # typer's usage errors (missing argument, unknown option, bad value)
        # come from its bundled click, whose classes are not importable the
        # same way in every typer version; they all carry these two.
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            print(f"swarmfield: error: {exc.format_message()}".replace("\n", " "), file=sys.stderr)
            return 2
        raise
    except KeyboardInterrupt as exc:  # a second Ctrl-C, outside any run
        print(f"swarmfield: {_interrupted(exc)}", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        clear_stop()
        _no_colour_reset_at_exit()
    return result if isinstance(result, int) else 0


def _no_colour_reset_at_exit() -> None:
    """Drop colorama's exit hook where a dependency registered it (optuna's colorlog calls
    ``colorama.init``): at a terminal it writes a colour reset after everything else, so that
    ``--json`` output would not be JSON alone."""
    initialise = sys.modules.get("colorama.initialise")
    if initialise is not None and hasattr(initialise, "reset_all"):
        atexit.unregister(initialise.reset_all)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """swarmfield's own warnings as one line, ``swarmfield: warning: ...``; others as Python shows them."""
    if issubclass(category, SwarmfieldWarning):
        print(f"swarmfield: warning: {one_line(str(message), 400)}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _interrupted(exc: KeyboardInterrupt) -> str:
    """The one line for an interrupted command: where it got to and what was kept."""
    name = signal.Signals(getattr(exc, "signum", signal.SIGINT)).name
    t = getattr(exc, "t_reached", None)
    kept = getattr(exc, "kept", None)
    line = f"interrupted by {name}" + ("" if t is None else f" at simulated t = {t:.6g} s")
    resume = getattr(exc, "resume", None)
    if resume:  # a study: what is kept and the command that goes on
        return f"{line}; {resume}"
    if kept:
        return f"{line}; the samples written are kept in {kept} (metrics.json: complete false); run again with --force to redo it"
    return f"{line}; nothing was written"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""``swarmfield compare`` and ``swarmfield degrade``: laws side by side, under imperfect sensing."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmfield.cli.app import QuietOption, SetOption, _command, _console, _under_bars
from swarmfield.errors import ScenarioError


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
    safety: Annotated[
        list[str] | None, typer.Option("--safety", help="Comma-separated: none, cbf or none,cbf (default: none,cbf).")
    ] = None,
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

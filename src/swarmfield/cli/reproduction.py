"""``swarmfield rmin`` and ``swarmfield reproduce``: r_min on a grid of radii, the thesis's Chapter 2."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmfield.cli.app import JsonOption, QuietOption, SetOption, _command, _console, _fmt, _under_bars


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

"""``swarmfield validate`` and ``swarmfield clean``: a scenario file checked, a killed writer's folder cleaned."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmfield.cli.app import SetOption, _command
from swarmfield.errors import ScenarioError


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

    if str(out) in ("", "."):
        raise ScenarioError("OUT", "must name an --out folder, not the current directory")
    if not out.absolute().parent.is_dir():
        raise ScenarioError("OUT", f"{str(out)!r}: its folder {str(out.absolute().parent)!r} does not exist")
    removed = clean_stale(out)
    for stage in removed:
        print(f"removed {stage}")
    if not removed:
        print(f"{out}: no stale staging folders")

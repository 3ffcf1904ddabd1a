"""``swarmfield scenarios`` and ``swarmfield show``: the built-in scenarios."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from swarmfield.cli.app import _command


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

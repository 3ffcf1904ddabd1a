"""Reading scenarios: built-in names, files, YAML, validation, and writing one back as YAML."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from swarmfield.config.scenario import Scenario
from swarmfield.errors import ScenarioError
from swarmfield.scenario.checks import check
from swarmfield.scenario.messages import from_validation_error
from swarmfield.scenario.overrides import apply_overrides
from swarmfield.scenario.safe_yaml import load_yaml, not_regular, read_text_bounded

__all__ = [
    "builtin_names",
    "builtin_text",
    "parse_yaml",
    "parse_scenario",
    "load_scenario",
    "read_scenario_data",
    "scenario_data",
    "scenario_to_yaml",
]


def _folder():
    return resources.files("swarmfield.scenario") / "builtin"


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in the package."""
    return sorted(p.name[: -len(".yaml")] for p in _folder().iterdir() if p.name.endswith(".yaml"))


def builtin_text(name: str) -> str:
    """The YAML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError("scenario", f"no built-in scenario {name!r} (built-ins: {', '.join(builtin_names())})")
    return (_folder() / f"{name}.yaml").read_text()


def _read_source(source: str | Path) -> str:
    path = Path(source)
    kind = not_regular(path)
    if kind is not None:  # there, but not a file to read whole: say what it is (never open a FIFO or /dev/zero)
        raise ScenarioError("scenario", f"{str(source)!r} is {kind}, not a scenario file: give a scenario file (.yaml)")
    if path.is_file():
        return read_text_bounded(path)
    if str(source) in builtin_names():
        return builtin_text(str(source))
    raise ScenarioError(
        "scenario", f"no such file or built-in scenario {str(source)!r} (built-ins: {', '.join(builtin_names())})"
    )


def parse_yaml(text: str, what: str = "scenario") -> dict:
    """A scenario file's text as a mapping; malformed YAML is a :class:`ScenarioError` with its line.

    Read by :func:`~swarmfield.scenario.safe_yaml.load_yaml`: no alias bombs, no duplicate keys,
    YAML 1.2 numbers. ``what``: the kind of file, named in errors (a study file is a ``study``).
    """
    data = load_yaml(text, what)
    if not isinstance(data, dict):
        raise ScenarioError(what, f"the file must hold a mapping of keys (got {type(data).__name__})")
    return data


def parse_scenario(data: dict) -> Scenario:
    """Validate a mapping as a :class:`Scenario`; raise :class:`ScenarioError`."""
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as err:
        raise from_validation_error(err) from None
    return check(scn)


def load_scenario(
    source: str | Path | dict, overrides: list[str] | None = None, values: dict[str, Any] | None = None
) -> Scenario:
    """Load and validate a scenario.

    Parameters
    ----------
    source : path, built-in name, or an already-parsed mapping.
    overrides : ``PATH=VALUE`` strings (a user's ``--set``) applied before validation.
    values : dotted path -> Python value, applied after ``overrides``: the typed way for a study
        to build a scenario from another (``{"controller.law": "reynolds"}``).

    Raises
    ------
    ScenarioError
        Naming the field and the problem.
    """
    data = source if isinstance(source, dict) else read_scenario_data(source)
    if overrides or values:
        data = apply_overrides(data, overrides or [], values)
    return parse_scenario(data)


def read_scenario_data(source: str | Path) -> dict:
    """A scenario file's or built-in's mapping, unvalidated, a relative ``swarm.start`` made absolute."""
    data = parse_yaml(_read_source(source))
    if Path(source).is_file():
        data = _start_beside(data, Path(source).parent)
    return data


def _start_beside(data: dict, folder: Path) -> dict:
    """A relative ``swarm.start`` of a scenario file, made absolute: it is read from the file's folder."""
    swarm = data.get("swarm")
    start = swarm.get("start") if isinstance(swarm, dict) else None
    if isinstance(start, str) and not Path(start).is_absolute():
        data = {**data, "swarm": {**swarm, "start": str((folder / start).resolve())}}
    return data


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def scenario_data(scn: Scenario) -> dict:
    """The validated scenario as a mapping that validates to the same scenario (defaults filled in)."""
    data = scn.model_dump()
    if data.get("commands"):
        data.pop("targets")  # filled in from the timeline; the file gives the timeline
    return _clean(data)


def scenario_to_yaml(scn: Scenario) -> str:
    """The validated scenario as YAML (defaults filled in)."""
    return yaml.safe_dump(scenario_data(scn), sort_keys=False, default_flow_style=None)

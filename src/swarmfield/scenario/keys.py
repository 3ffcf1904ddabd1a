"""Dotted keys of the scenario schema (``swarm.formation.ring.radius``, ``targets.1.velocity``).

What a study may name (``set``, ``axes``, ``tune.parameters``, ``falsify.space``, a constraint's
bound): :func:`check_scenario_key` refuses a path that is not a key of
:class:`~swarmfield.config.scenario.Scenario`, :func:`integer_key` says whether one takes integers
only.
"""

from __future__ import annotations

import re
import types
import typing
from typing import Annotated, Any

from pydantic import BaseModel

from swarmfield.config.scenario import Scenario
from swarmfield.errors import ScenarioError

__all__ = ["check_scenario_key", "integer_key"]


def _unwrap(annotation) -> list:
    """The concrete types an annotation allows (Annotated, Optional and unions taken apart)."""
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _unwrap(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [t for arg in typing.get_args(annotation) for t in _unwrap(arg)]
    return [annotation]


def _leaves(annotation, parts: list[str]) -> list:
    """The types a dotted path ends at (empty if it is not a key of the schema). Below a free-form
    mapping (a law's ``params``) any path is a key, of type ``Any``: the law checks its own keys."""
    if not parts:
        return _unwrap(annotation)
    out = []
    for t in _unwrap(annotation):
        origin = typing.get_origin(t)
        if isinstance(t, type) and issubclass(t, BaseModel):
            field = t.model_fields.get(parts[0])
            if field is not None:
                out += _leaves(field.annotation, parts[1:])
        elif origin is list and _INDEX.match(parts[0]):
            out += _leaves(typing.get_args(t)[0] if typing.get_args(t) else Any, parts[1:])
        elif origin is dict or t is dict or t is Any:
            out.append(Any)
    return out


#: A list item's number as a key names it: ``0``, ``12``; never ``00``, ``+1`` or other digits, so
#: that two spellings cannot name one key (``targets.0.velocity`` and ``targets.00.velocity``).
_INDEX = re.compile(r"^(0|[1-9][0-9]*)$")


def integer_key(path: str) -> bool:
    """Whether a scenario key takes integers only (``controller.repulsive.p``): a searched value is rounded."""
    leaves = _leaves(Scenario, path.split("."))
    return bool(leaves) and all(t is int for t in leaves)


def check_scenario_key(path: str, label: str) -> None:
    """Raise :class:`ScenarioError` naming ``label`` unless ``path`` is a key of the scenario schema.

    List items are numbers (``targets.1.velocity``); a free-form mapping (``controller.params``)
    accepts any key below it, which its law then checks.
    """
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise ScenarioError(label, f"{path!r} is not a dotted scenario key")
    if parts[0] == "seed":
        raise ScenarioError(
            label, "the run's seed comes from the study's seed; use repeat: N for repetitions over seeds"
        )
    if not _leaves(Scenario, parts):
        odd = next((p for p in parts if p.isdigit() and not _INDEX.match(p)), None)
        if odd is not None:
            hint = f": write it as {int(odd)}" if odd.isascii() else ": write list items with the digits 0-9"
            raise ScenarioError(label, f"{path!r}: {odd!r} is not a list item's number{hint}")
        raise ScenarioError(label, f"{path!r} is not a key of the scenario schema (docs/scenario.md)")

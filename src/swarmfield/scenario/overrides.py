"""``--set PATH=VALUE`` overrides (and the same by value) on a scenario's raw mapping."""

from __future__ import annotations

import copy
import shlex
from typing import Any

import yaml

from swarmfield.errors import ScenarioError
from swarmfield.scenario.safe_yaml import load_yaml

__all__ = ["apply_overrides", "check_unique", "set_path", "value_at", "as_set_option", "set_option"]


def set_path(data: dict, path: str, value: Any, label: str | None = None) -> None:
    """Set ``data[path]`` in place, ``path`` dotted (list items by number, ``targets.1.after``).

    Missing mappings on the way are created; the schema then rejects keys it does not know.
    ``label`` names the option in errors (default ``--set PATH``).
    """
    parts = path.strip().split(".")
    if not path.strip() or any(not p for p in parts):
        raise ScenarioError(label or "--set", f"empty key in path {path!r}")
    label = label or f"--set {path}"
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(label, f"{here!r}: no list item {part}")
            key: Any = int(part)
        elif isinstance(node, dict):
            key = part
        else:
            raise ScenarioError(label, f"{'.'.join(parts[:depth])!r} is not a mapping or list")
        if last:
            node[key] = value
        else:
            if isinstance(node, dict) and (key not in node or node[key] is None):
                node[key] = {}
            node = node[key]


def value_at(scenario, path: str) -> Any:
    """The value of a validated scenario at dotted ``path`` (list items by number), the schema's
    default where the file gave none; ``swarm.obstacle_clearance`` unset is c_i (Eq. 2.43)."""
    node = scenario
    for part in path.split("."):
        node = node[int(part)] if isinstance(node, list) else getattr(node, part)
    if node is None and path == "swarm.obstacle_clearance":
        return scenario.swarm.security_distance
    return node


def _canonical(path: str) -> str:
    """The key ``path`` names, one spelling for each: list items by their number (``00`` is ``0``)."""
    parts = path.strip().split(".")
    return ".".join(str(int(p)) if p.isdecimal() else p for p in parts)


def check_unique(overrides: list[str] | None) -> list[str] | None:
    """Refuse two ``--set`` items naming one key, in any spelling (``targets.0.velocity`` and
    ``targets.00.velocity``; ``duration`` twice), or one key and another inside it (``controller``
    and ``controller.k``): on the command line the order would decide silently, where a study
    file's duplicate key is refused. (A library caller's list may override in order.)"""
    seen: dict[str, str] = {}
    for item in overrides or []:
        path = item.split("=", 1)[0]
        canon = _canonical(path)
        if canon in seen:
            first = seen[canon]
            same = f"{first!r} twice" if first.strip() == path.strip() else f"{first!r} and {path!r}, one key"
            raise ScenarioError(f"--set {path.strip()}", f"sets {canon} again ({same}); give it once")
        for other, first in seen.items():  # one inside another: which wins would be the order's
            inner, outer = (canon, other) if len(canon) > len(other) else (other, canon)
            if inner.startswith(outer + "."):
                raise ScenarioError(
                    f"--set {path.strip()}",
                    f"overlaps --set {first.strip()} ({outer!r} holds {inner!r}); give it in one place",
                )
        seen[canon] = path
    return overrides


def apply_overrides(data: dict, overrides: list[str], values: dict[str, Any] | None = None) -> dict:
    """Apply ``PATH=VALUE`` overrides, then ``values`` (path -> Python value), to a deep copy of ``data``.

    ``VALUE`` is read as YAML, so ``3``, ``0.5``, ``null``, ``gaussian`` and
    ``[1, 2, 0]`` all work.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError("--set", f"expected PATH=VALUE, got {item!r}")
        path, raw = item.split("=", 1)
        value = load_yaml(raw, f"--set {path}") if raw.strip() else None
        set_path(data, path, value)
    for path, value in (values or {}).items():
        set_path(data, path, copy.deepcopy(value), label=path)
    return data


def as_set_option(path: str, value: Any) -> str:
    """``--set PATH=VALUE`` that reproduces ``value`` on the command line (for reports), quoted for a
    POSIX shell (:func:`set_option`)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip().removesuffix("...").strip()
    return set_option(f"{path}={text}")


def set_option(item: str) -> str:
    """``--set ITEM`` as a POSIX shell reads it back: ``shlex.quote`` where ``ITEM`` holds anything a
    shell would expand or split (spaces, quotes, ``$``, ``<``, ``;``...), so a line pasted from a
    report runs that option and nothing else."""
    return f"--set {shlex.quote(item)}"

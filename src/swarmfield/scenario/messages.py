"""pydantic's validation errors as one line: the field, then the problem."""

from __future__ import annotations

import re
import reprlib

from pydantic import ValidationError

from swarmfield.errors import ScenarioError
from swarmfield.registry import VEHICLES

__all__ = ["from_validation_error", "nested_error"]

# A repr that looks at a few items of a few levels only, whatever the size of what it shows.
_SHORT = reprlib.Repr()  # keyword arguments only from Python 3.12
_SHORT.maxlevel, _SHORT.maxlist, _SHORT.maxdict, _SHORT.maxstring, _SHORT.maxother = 2, 4, 4, 30, 30


#: What a key of the schema looks like: a key that does not is shown as ``?`` (a file that is not a
#: scenario, /etc/shadow say, is not echoed into the error line).
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]{0,127}\Z")


def _location(loc: tuple) -> str:
    out = ""
    for part in loc:
        if (
            isinstance(part, str)
            and not part.startswith(("tagged-union[", "list[", "function-"))
            and not _KEY.match(part)
        ):
            part = "?"
        if isinstance(part, str) and part.startswith(("tagged-union[", "list[", "function-")):
            continue  # pydantic's names for the branches of a union or a validator, not keys
        if isinstance(part, int):
            out += f"[{part}]"
            continue
        out += ("." if out else "") + str(part)
    return out or "scenario"


def from_validation_error(err: ValidationError) -> ScenarioError:
    """The first error of ``err``, as :class:`ScenarioError` (an unknown key first)."""
    # An unknown key first: a typo also makes its correct spelling "missing".
    errors = sorted(err.errors(), key=lambda e: e["type"] != "extra_forbidden")
    # Of a union's branches (one vehicle or a list of them), the one that got furthest into the input.
    in_list = [e for e in errors if any(isinstance(p, str) and p.startswith("list[") for p in e["loc"])]
    if in_list and isinstance(errors[0].get("input"), list) and errors[0] not in in_list:
        errors = in_list + [e for e in errors if e not in in_list]
    elif in_list:
        errors = [e for e in errors if e not in in_list] + in_list
    first = errors[0]
    kind = first["type"]
    where = _location(first["loc"])
    if kind == "extra_forbidden" and where.split(".")[-1].split("[")[0] == "?":
        where = where.rsplit(".", 1)[0] if "." in where else "scenario"
        where = "scenario" if where == "?" else where
        problem = "holds a key that is no name of the schema (not shown): is it the file you meant?"
    elif kind == "extra_forbidden":
        problem = "unknown key"
    elif kind == "missing" and where.startswith("swarm.vehicle") and where.endswith(".type"):
        where, problem = where[: -len(".type")], f"needs a type: {', '.join(VEHICLES.names())}"
    elif kind == "missing":
        problem = "required key is missing"
    else:
        problem = first["msg"]
        for prefix in ("Value error, ", "Assertion failed, "):
            if problem.startswith(prefix):
                problem = problem[len(prefix) :]
        if "input" in first and kind not in ("model_type", "dict_type") and "got " not in problem:
            shown = _SHORT.repr(first["input"])  # bounded: the input may be huge (aliases) or deep
            if len(shown) <= 40:
                problem = f"{problem} (got {shown})"
    return ScenarioError(where, problem)


def nested_error(prefix: str, err: ValidationError) -> ScenarioError:
    """An error of a model validated inside a field (a law's ``params``), named under ``prefix``."""
    inner = from_validation_error(err)
    where = "" if inner.field == "scenario" else f".{inner.field}"
    return ScenarioError(f"{prefix}{where}", inner.problem)

"""YAML as scenario files need it: safe, bounded, strict about duplicate keys, YAML 1.2 numbers.

PyYAML's ``safe_load`` never executes a tag, but it has three traps for a tool that reads files
it did not write:

- **Aliases.** Nine levels of anchors of ten aliases each ("billion laughs") load as a small
  graph of shared objects, and expand to 10^9 values as soon as anything walks them (validation,
  a copy, an error message). :func:`load_yaml` measures the expanded size on the shared graph
  (linear in its size) and refuses a document above :data:`MAX_VALUES`.
- **Duplicate keys.** The last one wins, silently; here it is an error naming the key and line.
- **Numbers.** YAML 1.1 reads ``1e300`` and ``1e+300`` as strings (its floats need a dot); YAML
  1.2, which users write, reads them as numbers. The loader resolves the YAML 1.2 float forms.

Files above :data:`MAX_FILE_BYTES` are refused before they are read: explicit arrays that large
belong in a start file (``swarm.start: start.npz``, :mod:`swarmfield.scenario.start_file`).
The C parser (``yaml.CSafeLoader``) is used where PyYAML was built with it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import yaml

from swarmfield.errors import ScenarioError

__all__ = ["MAX_FILE_BYTES", "MAX_VALUES", "load_yaml", "read_text_bounded", "expanded_size", "not_regular"]

#: Largest scenario file read (bytes): 8 MiB, about 10^5 agents of explicit positions and velocities.
MAX_FILE_BYTES = 8 * 1024 * 1024

#: Largest number of values (scalars, lists and mappings) a document may expand to through aliases.
MAX_VALUES = 2_000_000

_Base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

# YAML 1.2 core schema floats: 1e3, 1.5E-3, .5, -2.; PyYAML's 1.1 rule is kept for the rest.
_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)
        |[-+]?\.[0-9]+(?:[eE][-+]?[0-9]+)?)$""",
    re.X,
)


class ScenarioLoader(_Base):  # type: ignore[misc,valid-type]
    """Safe loader with YAML 1.2 floats and an error on a key given twice in one mapping."""

    def construct_mapping(self, node, deep=False):
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue  # the base class reports unhashable keys itself
            if key in seen:
                line = key_node.start_mark.line + 1
                raise ScenarioError(_short(key), f"the key appears twice in one mapping (lines {seen[key]} and {line})")
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


ScenarioLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _short(value: Any, limit: int = 60) -> str:
    """A key for an error line: printable, one line, at most ``limit`` characters."""
    text = value if isinstance(value, str) and value.isprintable() else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def expanded_size(data: Any, limit: int = MAX_VALUES) -> int:
    """How many values ``data`` holds once every shared object is counted each time it is reached.

    Computed on the shared graph with memoisation, so the cost is linear in the number of distinct
    objects whatever the expansion; the count stops growing past ``limit`` (it only has to say
    "too big"). A self-referencing document (``&a [*a]``) counts as infinitely large.
    """
    memo: dict[int, int] = {}
    active: set[int] = set()

    def size(obj: Any) -> int:
        if not isinstance(obj, (dict, list)):
            return 1
        key = id(obj)
        if key in memo:
            return memo[key]
        if key in active:
            return limit + 1  # a cycle
        active.add(key)
        items = list(obj.keys()) + list(obj.values()) if isinstance(obj, dict) else obj
        total = 1
        for item in items:
            total = min(limit + 1, total + size(item))
        active.discard(key)
        memo[key] = total
        return total

    return size(data)


def load_yaml(text: str, what: str = "scenario") -> Any:
    """Parse ``text``; a malformed, duplicated or over-expanding document is a :class:`ScenarioError`.

    Parameters
    ----------
    text : the document.
    what : the field named in errors (``scenario``, or ``--set PATH`` for an override's value).
    """
    try:
        data = yaml.load(text, Loader=ScenarioLoader)  # noqa: S506 - a safe loader (SafeLoader's subclass)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "cannot be parsed"
        raise ScenarioError(what, f"malformed YAML{where}: {_short(problem, 120)}") from None
    except RecursionError:
        raise ScenarioError(what, "the YAML is nested too deeply") from None
    try:
        n = expanded_size(data)
    except RecursionError:
        raise ScenarioError(what, "the YAML is nested too deeply") from None
    if n > MAX_VALUES:
        raise ScenarioError(
            what,
            f"the document holds more than {MAX_VALUES:,} values (scalars, lists and mappings, aliases "
            "expanded; refused: it would exhaust memory)",
        )
    return data


def not_regular(path: Path) -> str | None:
    """What ``path`` is when it exists and is not a regular file (``"a directory"``, ``"a character
    device"``, ``"a FIFO (named pipe)"``...), else None. Only ``stat``: a FIFO is never opened, so
    nothing blocks on it, and ``/dev/zero`` is never read."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):  # missing, a dangling link, a name with a NUL: not there
        return None
    for test, what in (
        (stat.S_ISREG, None),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return what
    return "not a regular file"


def read_text_bounded(path: Path, what: str = "scenario") -> str:
    """A scenario file's text, refused with one line above :data:`MAX_FILE_BYTES`."""
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(
                what,
                f"{str(path)!r} is {size / 2**20:.1f} MiB; scenario files are limited to "
                f"{MAX_FILE_BYTES / 2**20:.0f} MiB: put large arrays in a start file "
                "(swarm.start: FILE.npz, .npy or .parquet)",
            )
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(what, f"cannot read {str(path)!r}: {exc}") from None

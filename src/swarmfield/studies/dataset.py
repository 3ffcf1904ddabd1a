"""A study's dataset: Parquet fragments in one folder, one per finished task, written whole or not at all.

The folder is the dataset: ``pandas.read_parquet(DIR)``, ``pyarrow.dataset.dataset(DIR)``,
``polars.read_parquet(f"{DIR}/*.parquet")`` and DuckDB's ``SELECT * FROM 'DIR/*.parquet'`` read
it directly. Every fragment has the same schema (:func:`schema`), fixed by the study before any
run, so that a column which is None in one task is the same type as in the others. What is not
data starts with an underscore, which readers of Parquet datasets skip: ``_study.json`` (the
study as run, to resume it), ``_plots/``. A fragment is written to a temporary name and renamed, so a
study killed at any point leaves only whole fragments, and resuming reads which runs they hold.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from swarmfield.errors import ScenarioError, one_line
from swarmfield.metrics.summary import scalar_types

__all__ = ["schema", "write_fragment", "done_runs", "read_rows", "read_study_file", "FRAGMENT_GLOB", "STUDY_FILE"]

FRAGMENT_GLOB = "part-*.parquet"
STUDY_FILE = "_study.json"

#: A study record is a few kB; one far larger was not written by a sweep (and is not read whole).
MAX_STUDY_FILE_BYTES = 64 << 20

#: What reading a damaged fragment raises (pyarrow's errors are ValueErrors and OSErrors).
_UNREADABLE = (pa.ArrowException, OSError, ValueError, KeyError)

_ARROW = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string(), "json": pa.string()}


def value_kind(values: list) -> str:
    """The column type of an axis's values: bool, int, float, str, or json (anything else, as text).
    A None among them (``sensing_range: null``) is a missing value of that type."""
    values = [v for v in values if v is not None] or [None]
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"


def schema(axis_kinds: dict[str, str]) -> pa.Schema:
    """The dataset's schema: one column per axis, then repeat, seed, run, status, message, version,
    then every scalar metric of ``run --json`` (:func:`~swarmfield.metrics.summary.scalar_types`)."""
    fields = [pa.field(k, _ARROW[kind]) for k, kind in axis_kinds.items()]
    fields += [
        pa.field("repeat", pa.int64()),
        pa.field("seed", pa.int64()),
        pa.field("run", pa.string()),
        pa.field("status", pa.string()),
        pa.field("message", pa.string()),
        pa.field("version", pa.string()),
    ]
    fields += [pa.field(k, _ARROW[kind]) for k, kind in scalar_types().items()]
    return pa.schema(fields)


def _cell(value, kind: str):
    if value is None and kind != "json":
        return None
    if kind == "json":
        return json.dumps(value)
    if kind == "float" and value is not None:
        return float(value)
    return value


def write_fragment(folder: Path, name: str, rows: list[dict], sch: pa.Schema, axis_kinds: dict[str, str]) -> Path:
    """Write ``rows`` as fragment ``part-NAME.parquet`` of the dataset in ``folder``, atomically."""
    columns = {f.name: [_cell(r.get(f.name), axis_kinds.get(f.name, "")) for r in rows] for f in sch}
    table = pa.table(columns, schema=sch)
    final = folder / f"part-{name}.parquet"
    tmp = folder / f".part-{name}.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, final)  # readers (and a resumed study) see the whole fragment or none of it
    return final


def fragments(folder: Path) -> list[Path]:
    return sorted(Path(folder).glob(FRAGMENT_GLOB))


def _damaged(path: Path, exc: BaseException, label: str) -> ScenarioError:
    return ScenarioError(
        label,
        f"{path} is not a whole dataset fragment ({one_line(str(exc) or type(exc).__name__, 160)}); "
        "delete it and run the same sweep again: only its runs are run again",
    )


def done_runs(folder: Path, label: str = "--out") -> set[str]:
    """The names of the runs whose rows the dataset in ``folder`` already holds.

    A fragment that cannot be read (truncated, not Parquet, without a ``run`` column) is a
    :class:`ScenarioError` naming ``label`` and the file, and saying how to go on.
    """
    done: set[str] = set()
    for path in fragments(folder):
        try:
            done.update(pq.read_table(path, columns=["run"]).column("run").to_pylist())
        except _UNREADABLE as exc:
            raise _damaged(path, exc, label) from None
    return done


def read_rows(folder: Path, label: str = "DIR") -> pa.Table:
    """The whole dataset as one table, sorted by run name (the order of a dataset's files is not
    its content: two runs of the same study compare equal as sorted tables).

    A damaged fragment, or fragments of different schemas, are a :class:`ScenarioError` naming ``label``.
    """
    paths = fragments(folder)
    if not paths:
        raise FileNotFoundError(f"no dataset fragments ({FRAGMENT_GLOB}) in {folder}")
    tables = []
    for path in paths:
        try:
            tables.append(pq.read_table(path))
        except _UNREADABLE as exc:
            raise _damaged(path, exc, label) from None
    try:
        table = pa.concat_tables(tables)
        return table.sort_by("run")
    except _UNREADABLE as exc:
        raise ScenarioError(
            label,
            f"the fragments in {folder} are not one dataset ({one_line(str(exc), 160)}); "
            "run the sweep again with --force to start over",
        ) from None


def read_study_file(folder: Path, label: str = "--out") -> dict | None:
    """The study record of ``folder`` (what :mod:`~swarmfield.studies.sweep` wrote), or None without one.

    A record that is not one (truncated, not JSON, not the fields a sweep writes) is a
    :class:`ScenarioError` naming ``label``, the file and how to recover.
    """
    path = Path(folder) / STUDY_FILE
    if not path.is_file():
        return None
    try:
        if path.stat().st_size > MAX_STUDY_FILE_BYTES:
            raise ValueError(f"{path.stat().st_size} bytes, far more than a study record")
        info = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(info, dict):
            raise ValueError(f"a JSON {type(info).__name__}, not an object")
        for key, kind in (("kind", str), ("fingerprint", str), ("axes", list), ("base", dict), ("study", dict)):
            if key in info and not isinstance(info[key], kind):
                raise ValueError(f"{key} is not a {kind.__name__}")
        if not all(isinstance(a, str) for a in info.get("axes", [])):
            raise ValueError("axes is not a list of keys")
        if "runs" in info and (isinstance(info["runs"], bool) or not isinstance(info["runs"], int)):
            raise ValueError("runs is not an integer")
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise ScenarioError(
            label,
            f"{path} is not a whole study record ({one_line(str(exc), 160)}); restore it, or run the sweep "
            "again with --force to start over (its runs are then run again)",
        ) from None
    return info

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

from swarmfield.metrics.summary import scalar_types

__all__ = ["schema", "write_fragment", "done_runs", "read_rows", "FRAGMENT_GLOB", "STUDY_FILE"]

FRAGMENT_GLOB = "part-*.parquet"
STUDY_FILE = "_study.json"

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


def done_runs(folder: Path) -> set[str]:
    """The names of the runs whose rows the dataset in ``folder`` already holds."""
    done: set[str] = set()
    for path in fragments(folder):
        done.update(pq.read_table(path, columns=["run"]).column("run").to_pylist())
    return done


def read_rows(folder: Path) -> pa.Table:
    """The whole dataset as one table, sorted by run name (the order of a dataset's files is not
    its content: two runs of the same study compare equal as sorted tables)."""
    paths = fragments(folder)
    if not paths:
        raise FileNotFoundError(f"no dataset fragments ({FRAGMENT_GLOB}) in {folder}")
    table = pa.concat_tables([pq.read_table(p) for p in paths])
    return table.sort_by("run")


def read_study_file(folder: Path) -> dict | None:
    path = Path(folder) / STUDY_FILE
    if not path.is_file():
        return None
    return json.loads(path.read_text())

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
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.plan import _expand, fingerprint
from swarmfield.studies.spec import MAX_RUNS, Study
from swarmfield.version import __version__
from swarmfield.view.output import STUDY_RECORD

__all__ = [
    "schema",
    "write_fragment",
    "done_runs",
    "verify_fragments",
    "record_plan",
    "read_rows",
    "read_study_file",
    "FRAGMENT_GLOB",
    "STUDY_FILE",
]

FRAGMENT_GLOB = "part-*.parquet"
STUDY_FILE = STUDY_RECORD  # what marks a study's record (view.output: --force keeps it)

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


#: The key, in a fragment's Parquet metadata, of its study's base fingerprint
#: (:func:`~swarmfield.studies.plan.base_fingerprint`): what :func:`verify_fragments` compares.
BASE_KEY = b"swarmfield.base"


def write_fragment(
    folder: Path, name: str, rows: list[dict], sch: pa.Schema, axis_kinds: dict[str, str], base: str = ""
) -> Path:
    """Write ``rows`` as fragment ``part-NAME.parquet`` of the dataset in ``folder``, atomically;
    ``base``, the study's base fingerprint, goes in the file's metadata (no column: the readers'
    schema is the same whatever the base)."""
    columns = {f.name: [_cell(r.get(f.name), axis_kinds.get(f.name, "")) for r in rows] for f in sch}
    table = pa.table(columns, schema=sch)
    if base:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), BASE_KEY: base.encode()})
    final = folder / f"part-{name}.parquet"
    tmp = folder / f".part-{name}.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, final)  # readers (and a resumed study) see the whole fragment or none of it
    return final


def fragments(folder: Path) -> list[Path]:
    return sorted(Path(folder).glob(FRAGMENT_GLOB))


def is_study_fragment(path: Path) -> bool:
    """Whether ``path`` is a fragment a sweep wrote: a readable Parquet footer carrying the study's
    base fingerprint (:data:`BASE_KEY`); a user's file of the same name pattern is not."""
    try:
        metadata = pq.read_schema(path).metadata or {}
    except _UNREADABLE:
        return False
    return BASE_KEY in metadata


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


def read_rows(folder: Path, label: str = "DIR", expected: pa.Schema | None = None) -> pa.Table:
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
        want = expected if expected is not None else tables[0].schema
        if not tables[-1].schema.equals(want):  # named here: concat's own error names no file
            other = "this study's" if expected is not None else f"{paths[0].name}'s"
            raise ScenarioError(
                label,
                f"{path} has other columns than {other}, so the fragments are not one dataset; delete the "
                "fragment that is not this study's and run the same sweep again: only its runs are run again",
            )
    try:
        table = pa.concat_tables(tables)
        return table.sort_by("run")
    except _UNREADABLE as exc:
        raise ScenarioError(
            label, f"the fragments in {folder} are not one dataset ({one_line(str(exc), 160)})"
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
        if "runs" in info and not 1 <= info["runs"] <= MAX_RUNS:
            raise ValueError(f"runs is {info['runs']}, not a study's number of runs (1 to {MAX_RUNS:,})")
        if "axes" in info and isinstance(info.get("study"), dict):
            planned = list((info["study"].get("axes") or {}).keys())
            if info["axes"] != planned:
                raise ValueError(f"axes {info['axes']} are not the study's own ({planned})")
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise ScenarioError(
            label,
            f"{path} is not a whole study record ({one_line(str(exc), 160)}); restore it, or run the same "
            "command again with --force to start over (its runs are then run again)",
        ) from None
    return info


def record_plan(info: dict, folder: Path, label: str = "--out"):
    """The plan of the study that ``info`` (a study record) records, rebuilt from its own study and
    base scenario; a :class:`ScenarioError` naming ``label`` when the record does not describe
    itself (its fingerprint, run count or axes edited). None when it cannot be rebuilt here (a
    record of another swarmfield version): then only the simpler checks apply."""
    import copy

    if info.get("version") != __version__ or "study" not in info or "base" not in info:
        return None
    try:
        study = Study.model_validate(info["study"])
        base = copy.deepcopy(info["base"])
        plan = _expand(study, Path.cwd(), base, load_scenario(copy.deepcopy(base)))
    except Exception:  # noqa: BLE001 - not rebuildable (a study file's relative path): the simpler checks
        return None

    wrong = None
    if info.get("fingerprint") != fingerprint(plan):
        wrong = "its fingerprint is not its study's"
    elif "runs" in info and info["runs"] != len(plan.points):
        wrong = f"it says {info['runs']} runs, its study plans {len(plan.points)}"
    if wrong is not None:
        raise ScenarioError(
            label,
            f"{Path(folder) / STUDY_FILE} does not describe its own study ({wrong}); restore it, "
            "or run the same command again with --force to start over",
        )
    return plan


def _check_schema(path: Path, held: pa.Schema, expected: pa.Schema, label: str) -> None:
    """Refuse a fragment whose columns (names and types) are not the ones this study writes (an extra
    column, a metric rewritten as text): pandas and plot would reject the dataset it joins."""
    have = {f.name: f.type for f in held}
    want = {f.name: f.type for f in expected}
    extra = [n for n in have if n not in want]
    lacking = [n for n in want if n not in have]
    retyped = [f"{n} ({have[n]}, not {want[n]})" for n in want if n in have and have[n] != want[n]]
    if not (extra or lacking or retyped):
        return
    parts = []
    for what, names in (("extra columns", extra), ("no columns", lacking), ("other types", retyped)):
        if names:
            parts.append(f"{what} {', '.join(names[:3])}" + (f" and {len(names) - 3} more" if len(names) > 3 else ""))
    raise ScenarioError(
        label,
        f"{path} holds other columns than this study writes ({'; '.join(parts)}): delete it and run the "
        "same sweep again: only its runs are run again",
    )


def verify_fragments(folder: Path, plan, label: str = "--out") -> set[str]:
    """:func:`done_runs`, checked against ``plan``: every fragment was written for the plan's base
    scenario (its metadata holds the plan's base fingerprint), and every row is a run the study plans,
    held once, with the plan's axis values. A fragment that breaks this (copied from another study,
    even one over the same axes and seed whose base differs only in a key no axis varies; duplicated;
    edited) is a :class:`ScenarioError` naming ``label`` and the file: delete it and run the sweep
    again (only its runs are run again)."""
    points = {p.run: p for p in plan.points}
    kinds = {k: value_kind([p.params[k] for p in plan.points]) for k in plan.axis_keys}
    where: dict[str, Path] = {}
    expected = schema(kinds)
    for path in fragments(folder):
        try:
            held_schema = pq.read_schema(path)
        except _UNREADABLE as exc:
            raise _damaged(path, exc, label) from None
        _check_schema(path, held_schema, expected, label)
        try:
            table = pq.read_table(path, columns=["run", "repeat", *plan.axis_keys])
        except _UNREADABLE as exc:
            raise _damaged(path, exc, label) from None
        held = (held_schema.metadata or {}).get(BASE_KEY, b"").decode("ascii", "replace")
        if plan.base_fingerprint and held != plan.base_fingerprint:
            what = f"base {held[:12]}" if held else "no base fingerprint"
            raise ScenarioError(
                label,
                f"{path} was written for another base scenario ({what}, this study's is "
                f"{plan.base_fingerprint[:12]}): a fragment of another study; move it out and run the same sweep "
                "again: only its runs are run again",
            )
        for row in table.to_pylist():
            run, why = row["run"], None
            point = points.get(run)
            if point is None:
                why = f"run {run!r}, which this study does not plan (a fragment of another study?)"
            elif run in where:
                why = f"run {run!r} again (also in {where[run].name})"
            elif row["repeat"] != point.repeat or any(
                row[k] != _cell(point.params[k], kinds[k]) for k in plan.axis_keys
            ):
                why = f"run {run!r} with other axis values than the study plans for it"
            if why is not None:
                raise ScenarioError(
                    label, f"{path} holds {why}; delete it and run the same sweep again: only its runs are run again"
                )
            where[run] = path
    return set(where)

"""``plot`` on a hostile or damaged dataset folder: one line naming the file and the problem, exit 2,
nothing written; links planted in the folder are never followed; a figure named with ``--out``
replaces nothing already there without ``--force``.

The datasets are written by hand (no run): a few rows in the schema a sweep writes.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from swarmfield.cli import main

R, S = "swarm.formation.ring.radius", "swarm.formation.ring.speed"
CURVE = ["--x", R, "--z", "min_distance"]
HEAT = ["--x", R, "--y", S, "--z", "min_distance"]


def _dataset(folder: Path, radius_kind: str = "float", speed_kind: str = "float") -> Path:
    """Radii 5, 6, 7 by speeds 6, 10: six ok rows in three fragments, unsafe below 6 m."""
    from swarmfield.scenario.load import builtin_text
    from swarmfield.studies.dataset import schema, write_fragment

    folder.mkdir()
    kinds = {R: radius_kind, S: speed_kind}
    sch = schema(kinds)
    for r in (5.0, 6.0, 7.0):
        rows = [
            {R: r, S: s, "run": f"r{r:g}-s{s:g}", "status": "ok", "min_distance": r / 6, "security_violation": r < 6}
            for s in (6.0, 10.0)
        ]
        write_fragment(folder, f"r{r:g}", rows, sch, kinds)
    record = {
        "kind": "sweep",
        "name": "hostile",
        "fingerprint": "0" * 64,
        "runs": 6,
        "axes": [R, S],
        "base": yaml.safe_load(builtin_text("case1")),
    }
    (folder / "_study.json").write_text(json.dumps(record))
    return folder


def _edit_record(folder: Path, **changes) -> None:
    record = json.loads((folder / "_study.json").read_text())
    (folder / "_study.json").write_text(json.dumps({**record, **changes}))


def _drop_column(folder: Path, column: str) -> None:
    for part in folder.glob("part-*.parquet"):
        pq.write_table(pq.read_table(part).drop([column]), part)


DAMAGE = {
    "record a list": (lambda d: (d / "_study.json").write_text("[1, 2]"), "_study.json"),
    "record not JSON": (lambda d: (d / "_study.json").write_text("{bad"), "_study.json"),
    "record not UTF-8": (lambda d: (d / "_study.json").write_bytes(b'{"kind": "\xff\xfe"}'), "_study.json"),
    "an axis without a column": (lambda d: _edit_record(d, axes=[R, S, "zz"]), "'zz'"),
    "no status column": (lambda d: _drop_column(d, "status"), "'status'"),
    "no metric column": (lambda d: _drop_column(d, "min_distance"), "'min_distance'"),
    "no security_violation over a radius": (lambda d: _drop_column(d, "security_violation"), "'security_violation'"),
    "a junk fragment": (lambda d: (d / "part-x.parquet").write_bytes(b"PAR1 not parquet"), "part-x.parquet"),
    "a base that is no scenario": (lambda d: _edit_record(d, base={"swarm": 5}), "_study.json"),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_dataset_is_one_line_naming_the_file(tmp_path, refused, damage):
    folder = _dataset(tmp_path / "ds")
    spoil, named = DAMAGE[damage]
    spoil(folder)
    args = ["zz", "--z", "min_distance"] if damage == "an axis without a column" else CURVE[1:]
    line = refused(["plot", folder, "--x", *args], "DIR", tmp_path, named)
    assert "_study.json" in line or "parquet" in line  # the file at fault, by name


def _set_axis(folder: Path, column: str, value: float) -> None:
    part = sorted(folder.glob("part-*.parquet"))[0]
    table = pq.read_table(part)
    values = table.column(column).to_pylist()
    values[0] = value
    pq.write_table(table.set_column(table.schema.get_field_index(column), column, pa.array(values)), part)


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
@pytest.mark.parametrize("column, args", [(R, CURVE), (R, HEAT), (S, HEAT)])
def test_a_non_finite_axis_value_is_left_out_and_counted(tmp_path, capsys, value, column, args):
    """An edited fragment's inf or NaN has no place on an axis: its row is left out, the line and
    the JSON say how many, and the figure is drawn from the others."""
    folder = _dataset(tmp_path / "ds")
    _set_axis(folder, column, value)
    out = tmp_path / "map.png"
    assert main(["plot", str(folder), *args, "--out", str(out)]) == 0, capsys.readouterr().err
    assert "left out 1 row whose axis value is not a finite number" in capsys.readouterr().out
    got = json.loads(out.with_suffix(".json").read_text())
    assert got["dropped"] == 1
    assert all(abs(v) < 1e300 for v in got["xs"] + (got["ys"] or []))
    assert out.stat().st_size > 0 and out.with_suffix(".html").is_file()


def test_every_axis_value_non_finite_is_one_line(tmp_path, refused):
    folder = _dataset(tmp_path / "ds")
    for part in folder.glob("part-*.parquet"):
        table = pq.read_table(part)
        nan = pa.array([float("nan")] * table.num_rows)
        pq.write_table(table.set_column(table.schema.get_field_index(R), R, nan), part)
    refused(["plot", folder, *CURVE], "DIR", tmp_path, "finite")


def test_plot_never_writes_through_a_link_planted_in_the_dataset(tmp_path, refused):
    folder = _dataset(tmp_path / "ds")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (folder / "_plots").symlink_to(elsewhere, target_is_directory=True)
    refused(["plot", folder, *CURVE], "DIR", tmp_path, "_plots", "symbolic link")
    assert list(elsewhere.iterdir()) == []

    (folder / "_plots").unlink()
    (folder / "_plots").mkdir()
    target = tmp_path / "target.txt"
    target.write_text("PRECIOUS\n")
    planted = folder / "_plots" / f"min_distance_over_{R}.json"
    planted.symlink_to(target)
    for force in ([], ["--force"]):  # not even told to replace: a link is removed by its owner
        refused(["plot", folder, *CURVE, *force], "DIR", tmp_path, planted.name, "symbolic link")
    assert target.read_text() == "PRECIOUS\n"
    planted.unlink()
    assert main(["plot", str(folder), *CURVE]) == 0  # then the default folder is plot's own again
    assert main(["plot", str(folder), *CURVE]) == 0  # and its own files there are replaced
    assert sorted(p.suffix for p in (folder / "_plots").iterdir()) == [".html", ".json", ".png"]
    assert target.read_text() == "PRECIOUS\n"


def test_plot_out_replaces_nothing_beside_it_without_force(tmp_path, refused):
    folder = _dataset(tmp_path / "ds")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "fig.json").write_text("my numbers\n")
    (mine / "fig.html").write_text("<p>my page</p>\n")
    line = refused(["plot", folder, *CURVE, "--out", mine / "fig.png"], "--out", tmp_path, "--force")
    assert "fig.json" in line and "fig.html" in line and "fig.png" not in line.split("already")[0]
    assert sorted(p.name for p in mine.iterdir()) == ["fig.html", "fig.json"]  # nothing written
    assert main(["plot", str(folder), *CURVE, "--out", str(mine / "fig.png"), "--force"]) == 0
    assert json.loads((mine / "fig.json").read_text())["z"] == "min_distance"
    assert sorted(p.name for p in mine.iterdir()) == ["fig.html", "fig.json", "fig.png"]  # no temporary left
    refused(["plot", folder, *CURVE, "--out", mine / "fig.png"], "--out", tmp_path, "fig.png", "--force")

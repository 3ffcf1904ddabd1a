"""Every CSV file swarmfield writes shows its cells as text in a spreadsheet: no cell taken from the
user's input (an override, a name) starts with a formula character (OWASP's CSV injection rule)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest

from swarmfield.cli import main
from swarmfield.studies import compare, degrade
from swarmfield.studies.rows import Row
from swarmfield.view.escape import csv_cell

FORMULA = ("=", "+", "-", "@", "\t", "\r")
HOSTILE = ['=HYPERLINK("http://x")', "+1+1", "-2+3", "@SUM(A1)", "\t=1", "\r=1", "--set dt=0.01"]


def _cells(path: Path) -> list[str]:
    with path.open(newline="", encoding="utf-8") as fh:
        return [cell for row in csv.reader(fh) for cell in row]


def _number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _assert_no_formula(cells: list[str]) -> None:
    bad = [c for c in cells if c.startswith(FORMULA) and not _number(c)]
    assert not bad, bad


@pytest.mark.parametrize("text", HOSTILE)
def test_a_cell_that_would_be_a_formula_is_quoted_and_keeps_its_text(text):
    assert csv_cell(text) == "'" + text
    assert csv_cell("case1") == "case1" and csv_cell(-0.5) == "-0.5" and csv_cell(None) == ""


@pytest.mark.parametrize("writer", [compare._csv, degrade._csv], ids=["comparison.csv", "degrade.csv"])
def test_every_table_writer_quotes_user_text(writer, tmp_path):
    row = Row(scenario=HOSTILE[0], law=HOSTILE[1], safety=HOSTILE[3], factor="=x", level=-0.1, overrides=HOSTILE[6])
    path = tmp_path / "t.csv"
    path.write_text(writer([row, Row(**{k: HOSTILE[2] for k in row.to_dict()})]), encoding="utf-8")
    cells = _cells(path)
    _assert_no_formula(cells)
    assert "-0.1" in cells  # a negative number stays a number
    assert "'" + HOSTILE[6] in cells  # the text itself is kept, after the quote


def test_degrade_csv_overrides_cell_is_not_a_formula(tmp_path, capsys):
    """The real command: its ``overrides`` column starts with ``--set`` for every row."""
    scn = tmp_path / "=cmd.yaml"  # a scenario named like a formula too
    scn.write_text(Path(degrade.__file__).parents[1].joinpath("scenario", "builtin", "case1.yaml").read_text())
    out = tmp_path / "dg"
    argv = ["degrade", str(scn), "--laws", "thesis", "--position-noise", "0.1", "--velocity-noise", "none"]
    argv += ["--latency", "none", "--loss", "none", "--set", "duration=0.3", "--quiet", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    cells = _cells(out / "degrade.csv")
    assert any(c.startswith("'--set ") for c in cells), cells
    _assert_no_formula(cells)


def test_no_module_writes_csv_but_through_the_one_writer():
    """A new CSV writer that bypasses :func:`~swarmfield.view.escape.csv_table` fails here."""
    src = Path(compare.__file__).parents[1]
    writers = re.compile(r"\bimport csv\b|\bto_csv\(|\bwrite_csv\(|csv\.writer\(|csv\.DictWriter\(")
    users = sorted(str(p.relative_to(src)) for p in src.rglob("*.py") if writers.search(p.read_text()))
    assert users == ["view/escape.py"], users


def test_numpy_numbers_are_numbers_in_a_cell():
    """A row's values often come as numpy scalars: a negative one is a number, never quoted."""
    import numpy as np

    from swarmfield.view.escape import csv_cell

    assert [csv_cell(v) for v in (np.int64(-3), np.float64(-0.5), np.bool_(True))] == ["-3", "-0.5", "True"]
    assert csv_cell(np.str_("-x")) == "'-x"

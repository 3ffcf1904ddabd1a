"""The studies package stays in modules a reader takes in whole: at most 600 lines each."""

from __future__ import annotations

from pathlib import Path

import swarmfield.studies

MAX_LINES = 600


def test_every_studies_module_is_at_most_600_lines():
    folder = Path(swarmfield.studies.__file__).parent
    long = {p.name: n for p in folder.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"split by role: {long}"

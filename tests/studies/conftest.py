"""Fixtures of the studies' hostile-input tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from helpers import snapshot
from swarmfield.cli import main


@pytest.fixture
def refused(capsys):
    """Run the CLI on ``argv``: exit 2, one line on stderr naming ``field`` (and holding ``words``),
    no traceback, and ``folder`` (the test's own) byte for byte as before. Returns the line."""

    def check(argv, field, folder: Path, *words):
        before = snapshot(folder)
        rc = main([str(a) for a in argv])
        err = capsys.readouterr().err
        assert rc == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarmfield: error: ") and field in lines[0], err
        assert "Traceback" not in err
        for word in words:
            assert word in lines[0], lines[0]
        assert snapshot(folder) == before
        return lines[0]

    return check

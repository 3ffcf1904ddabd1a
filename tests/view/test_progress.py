"""Progress bars: drawn on a terminal (a pseudo-terminal here), never in piped or --json output."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from helpers import under_a_terminal

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
COMMANDS = {
    "run": ["run", "case1", "--set", "duration=1"],
    "rmin": ["rmin", "case1", "--radii", "7:8:0.5", "--set", "duration=1"],
    "compare": ["compare", "--laws", "thesis:gradient", "--scenarios", "case1_r8", "--safety", "none"],
    "degrade": [
        "degrade",
        "case1",
        "--position-noise",
        "0.1",
        "--velocity-noise",
        "none",
        "--latency",
        "none",
        "--loss",
        "none",
    ],
}
#: What each command's bar says as it goes (rich's text, after the colour codes are removed).
BAR_TEXT = {
    "run": "s simulated",
    "rmin": "of 3 runs",
    "compare": "of 1 runs",
    "degrade": "of 2 runs",
}


def in_pty(argv: list[str], cwd) -> str:
    """Everything the command writes to a terminal, colour codes removed."""
    return ANSI.sub("", under_a_terminal(argv, cwd))


def piped(argv: list[str], cwd) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "swarmfield", *argv], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def extra(name: str, tmp_path) -> list[str]:
    return [] if name in ("run", "rmin") else ["--out", str(tmp_path / name)]


@pytest.mark.heavy
@pytest.mark.parametrize("name", list(COMMANDS))
def test_bar_on_a_terminal_only(name, tmp_path):
    argv = COMMANDS[name] + (["--set", "duration=1"] if name == "degrade" else [])
    shown = in_pty(argv + extra(name, tmp_path), tmp_path)
    assert BAR_TEXT[name] in shown, shown[-1500:]
    assert re.search(r"\d+%", shown)
    # piped: no bar; the output is what --quiet gives on the same pipe
    got = piped(argv + extra(name, tmp_path), tmp_path)  # compare and degrade replace their own folder
    assert got.returncode == 0, got.stderr
    assert BAR_TEXT[name] not in got.stdout + got.stderr
    if name == "run":
        quiet = piped(argv + ["--quiet"], tmp_path)
        assert quiet.stdout == got.stdout


@pytest.mark.heavy
def test_json_on_a_terminal_is_one_object_and_no_bar(tmp_path):
    shown = in_pty(COMMANDS["run"] + ["--json"], tmp_path)
    assert "simulated" not in shown
    assert "convergence_time" in json.loads(shown)
    shown = in_pty(COMMANDS["rmin"] + ["--json"], tmp_path)
    assert "r_min" in json.loads(shown)


def test_quiet_on_a_terminal_draws_nothing(tmp_path):
    shown = in_pty(COMMANDS["run"] + ["--quiet"], tmp_path)
    assert "simulated" not in shown and "convergence_time" in shown

"""``swarmfield compare`` on a small matrix: the shape of what it writes."""

from __future__ import annotations

import csv

import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import study_columns, summary
from swarmfield.registry import METRICS
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.compare import headline
from swarmfield.studies.rows import Row


@pytest.mark.heavy
def test_compare_writes_table_csv_and_figures(tmp_path, capsys, request):
    out = tmp_path / "cmp"
    rc = main(["compare", "--laws", "thesis:sinusoidal,olfati_saber", "--scenarios", "case1_r8", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    from swarmfield.studies.compare import OWN
    from swarmfield.view.manifest import foreign_files

    assert foreign_files(out, OWN) == []  # all its own: a second compare replaces it without --force
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    assert [(r["law"], r["safety"]) for r in rows] == [
        ("thesis:sinusoidal", "none"),
        ("thesis:sinusoidal", "cbf"),
        ("olfati_saber", "none"),
        ("olfati_saber", "cbf"),
    ]
    # the identity, every registered metric's columns, the cost
    columns = study_columns(summary(simulate(load_scenario("case1", ["duration=0.1"]))))
    assert list(rows[0]) == ["scenario", "law", "safety", "agents", *columns, "wall_s", "overrides", "complete"]
    assert {r["complete"] for r in rows} == {"True"}  # a whole matrix (an interrupted one says False)
    assert {"violating_pairs", "infeasible_samples", "control_effort_mean", "saturated_time_mean"} <= set(columns)
    assert len(METRICS.names()) >= 13
    # the thesis's own Case I run at 8 m, measured by #2: t_c 2.202 s, minimum distance 0.669 m
    assert abs(float(rows[0]["convergence_time"]) - 2.202) < 1e-9
    assert abs(float(rows[0]["min_distance"]) - 0.669) < 1e-3 and int(rows[0]["violating_pairs"]) == 1
    # the filter removes that violation
    assert int(rows[1]["violating_pairs"]) == 0 and float(rows[1]["min_distance"]) >= 1.0
    md = (out / "comparison.md").read_text()
    assert "## Headline" in md and "## case1_r8" in md
    assert md.count("| thesis:sinusoidal |") == 2 + 2  # headline rows and scenario rows
    assert (out / "figures" / "case1_r8.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # last, as it skips where no browser is installed: report.html in a real Chromium
    from browser import check_compare_report

    check_compare_report(request.getfixturevalue("browser"), out, traces=4)


def test_headline_r_min_is_taken_on_the_grid():
    def row(scenario, pairs):
        return Row(
            scenario=scenario,
            law="x",
            safety="none",
            agents=5,
            violating_pairs=pairs,
            obstacle_violation=False,
            infeasible_samples=0,
        )

    rows = [row("case1_r5", 1), row("case1_r6", 0), row("case1_r7", 2), row("case1_r8", 0)]
    (h,) = headline(rows)
    assert h["case1_r_min_on_grid"] == 8.0  # 6 is safe but 7 is not: not assumed monotone
    assert h["with_violations"] == 2


def test_a_compare_killed_with_sigkill_keeps_its_finished_cells_and_the_rerun_takes_them(tmp_path, capsys):
    """SIGKILL: every cell finished before it is kept whole (its row and its trajectory for the
    figure), and the same command run again runs only the others and says so."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from swarmfield.studies.row_journal import RowJournal

    out = tmp_path / "cmp"
    argv = ["compare", "--laws", "thesis:sinusoidal,olfati_saber,reynolds", "--scenarios", "case1_r8,case1_r7"]
    argv += ["--safety", "none", "--out", str(out)]
    journal = RowJournal(out)
    proc = subprocess.Popen([sys.executable, "-m", "swarmfield", *argv], stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while len(journal) < 1 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the compare finished before it was killed: give it more cells"
    kept = len(journal)
    assert 1 <= kept < 6 and not out.exists()
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert f"resuming: {kept} of 6 cells" in said, said
    assert said.count("d_min=") == 6 - kept  # only the others ran
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    assert len(rows) == 6 and {r["complete"] for r in rows} == {"True"}
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["case1_r7.png", "case1_r8.png"]
    assert not journal.folder.exists()

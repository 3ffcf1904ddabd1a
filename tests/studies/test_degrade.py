"""``swarmfield degrade``: the sweep's output shape, its baseline, and bad input."""

from __future__ import annotations

import csv

import pytest

from swarmfield.studies.degrade import degrade

SHORT = ["duration=1.0", "dt=0.01"]


def test_degrade_writes_one_row_per_law_factor_and_level(tmp_path, request):
    out = tmp_path / "dg"
    rows = degrade(
        "case1",
        laws=["thesis", "reynolds"],
        levels={"position_noise": (0.1,), "latency": (2, 4), "loss": ()},
        base_overrides=SHORT,
        out=out,
    )
    # per law: the perfect baseline, one position-noise level, two latencies; loss left out
    assert [(r.law, r.factor, r.level) for r in rows] == [
        (law, f, lv)
        for law in ("thesis", "reynolds")
        for f, lv in (("none", 0.0), ("position_noise", 0.1), ("latency", 2.0), ("latency", 4.0))
    ]
    with open(out / "degrade.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(rows) and table[0]["factor"] == "none"
    text = (out / "degrade.md").read_text()
    assert "## latency (samples)" in text and "## loss" not in text
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "convergence_time.png",
        "min_distance.png",
        "violating_pairs.png",
    ]
    # the printed overrides re-run a row by hand: the same numbers
    from swarmfield.engine.run import simulate
    from swarmfield.metrics.summary import summary
    from swarmfield.scenario.load import load_scenario

    r = rows[2]
    overrides = [o.strip("'") for o in r.overrides.split("--set ") if o.strip()]
    s = summary(simulate(load_scenario("case1", [o.strip().strip("'") for o in overrides])))
    assert s.min_distance == r.min_distance and len(s.violating_pairs) == r.violating_pairs
    # last, as it skips where no browser is installed: report.html in a real Chromium
    from browser import check_degrade_report

    check_degrade_report(request.getfixturevalue("browser"), out, laws=2, factors=2)


def test_longer_latency_brings_the_failsafe_in(tmp_path):
    rows = degrade("case1", levels={"latency": (1, 5)}, base_overrides=SHORT, timeout=0.03, out=tmp_path / "dg")
    by = {(r.factor, r.level): r for r in rows}
    assert by[("latency", 1.0)].failsafe_samples == 0  # 0.01 s old: within the timeout
    # 0.05 s old once 5 samples exist; the frame shows the start before that, so its age passes
    # 0.03 s at the fourth sample (0.04 s): 5 agents x 96 samples
    assert by[("latency", 5.0)].failsafe_samples == 5 * (100 - 4)


def test_declared_levels_reach_the_robust_filter_and_beyond_draws_more(tmp_path):
    over = [*SHORT, "controller.safety=cbf"]
    lv = {"position_noise": (0.1,), "latency": (2,), "loss": (0.5,)}
    rows = degrade("case1", levels=lv, base_overrides=over, out=tmp_path / "a", noise="uniform", declare=True)
    twice = degrade(
        "case1", levels=lv, base_overrides=over, out=tmp_path / "b", noise="uniform", declare=True, beyond=2.0
    )
    by = {r.factor: r for r in rows}
    # the printed overrides carry the whole sensing block: bounds, noise model, levels
    assert "bounds: {position: 0.1}" in by["position_noise"].overrides
    assert "noise: uniform" in by["position_noise"].overrides
    assert "bounds: {latency: 0.02}" in by["latency"].overrides  # 2 samples of 0.01 s
    assert "bounds" not in by["loss"].overrides and "bounds" not in by["none"].overrides
    far = {r.factor: r for r in twice}
    assert "position_noise: 0.2" in far["position_noise"].overrides
    assert "latency: 4" in far["latency"].overrides  # stale beyond the 0.02 s bound: the failsafe brakes
    assert far["latency"].failsafe_samples > 0 and by["latency"].failsafe_samples == 0
    assert "loss: 0.5" in far["loss"].overrides  # a loss declares nothing: drawn as it is
    text = (tmp_path / "b" / "degrade.md").read_text()
    assert "2 times the declared ones" in text and "| liveness | jam time" in text


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--loss", "1.0"], "--loss"),
        (["--latency", "1.5"], "--latency"),
        (["--position-noise", "-0.1"], "--position-noise"),
        (["--velocity-noise", "a,b"], "--velocity-noise"),
        (["--timeout", "0"], "--timeout"),
        (["--laws", "boids"], "--laws"),
        (["--set", "dt=-1"], "dt"),
        (["--noise", "laplace"], "--noise"),
        (["--beyond", "2"], "--beyond"),
        (["--declare", "--beyond", "0.5"], "--beyond"),
    ],
)
def test_bad_degrade_input_is_one_line_and_exit_2(one_line_error, argv, field):
    one_line_error(["degrade", "case1", *argv], field)


#: The smallest degrade the CLI runs: one law, one level, 0.3 s.
TINY = ["--laws", "thesis", "--position-noise", "0.1", "--velocity-noise", "none", "--latency", "none"]
TINY += ["--loss", "none", "--set", "duration=0.3", "--quiet"]


def test_degrade_never_removes_files_it_did_not_write_without_force(tmp_path, capsys):
    """A folder of the user's notes that happens to hold a degrade.md is refused, naming the files,
    and left as it was; an earlier degrade's own output is replaced; --force replaces any folder."""
    from swarmfield.cli import main

    notes = tmp_path / "notes"
    (notes / "sub").mkdir(parents=True)
    mine = {"degrade.md": "my notes\n", "todo.txt": "keep me\n", "sub/data.csv": "a,b\n"}
    for name, text in mine.items():
        (notes / name).write_text(text)
    assert main(["degrade", "case1", *TINY, "--out", str(notes)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "todo.txt" in err[0] and "sub" in err[0], err
    assert {str(p.relative_to(notes)) for p in notes.rglob("*") if p.is_file()} == set(mine)
    assert all((notes / name).read_text() == text for name, text in mine.items())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes"]  # no staging left beside it

    out = tmp_path / "dg"
    assert main(["degrade", "case1", *TINY, "--out", str(out)]) == 0
    assert main(["degrade", "case1", *TINY, "--out", str(out)]) == 0  # its own earlier output: replaced
    (out / "figures" / "mine.txt").write_text("keep me\n")
    assert main(["degrade", "case1", *TINY, "--out", str(out)]) == 2
    assert "figures/mine.txt" in capsys.readouterr().err
    assert main(["degrade", "case1", *TINY, "--out", str(out), "--force"]) == 0
    assert not (out / "figures" / "mine.txt").exists() and (out / "degrade.md").is_file()


def test_a_degrade_killed_with_sigkill_keeps_its_finished_rows_and_the_rerun_takes_them(tmp_path, capsys):
    """SIGKILL, which no handler sees: every row finished before it is kept whole (one file each,
    renamed into place), and the same command run again runs only the others, says so, and leaves
    no kept rows behind once the whole output is written."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from swarmfield.cli import main
    from swarmfield.studies.row_journal import RowJournal

    out = tmp_path / "dg"
    levels = ",".join(f"{0.05 * i:.2f}" for i in range(1, 9))
    argv = ["degrade", "case1", "--laws", "thesis", "--position-noise", levels, "--velocity-noise", "none"]
    argv += ["--latency", "none", "--loss", "none", "--set", "duration=0.5", "--out", str(out)]
    journal = RowJournal(out)
    proc = subprocess.Popen([sys.executable, "-m", "swarmfield", *argv], stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while len(journal) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the degrade finished before it was killed: give it more runs"
    kept = len(journal)
    assert 2 <= kept < 9 and not out.exists()

    assert main(argv) == 0
    said = capsys.readouterr().out
    assert f"resuming: {kept} of 9 runs" in said, said
    assert said.count("d_min=") == 9 - kept  # only the others ran
    with open(out / "degrade.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [float(r["level"]) for r in table] == pytest.approx([0.0, *(0.05 * i for i in range(1, 9))], abs=1e-12)
    assert {r["complete"] for r in table} == {"True"}
    assert not journal.folder.exists()

"""The bench command's output shape at small N (no timing is asserted)."""

from __future__ import annotations

import json

import pytest

from swarmfield.benchmarks.batch import LAW_BATCHES
from swarmfield.cli import main

KEYS = {
    "n",
    "swarmfield_s_per_step",
    "baseline_s_per_step",
    "bound_s_per_step",
    "speedup",
    "peak_bytes_per_agent",
    "agent_steps_per_s",
}


@pytest.mark.heavy
def test_bench_json_shape_with_every_section(capsys):
    argv = ["bench", "--sizes", "200", "--steps", "1", "--contention", "--laws", "--law-sizes", "600"]
    argv += ["--law-names", "thesis,reynolds"]  # the other laws' rows: the test below, in this process
    assert main([*argv, "--batch", "--runs", "8", "--workers", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"machine", "results", "contention", "laws", "batch"} <= set(report)
    assert report["machine"]["threads"] >= 1 and report["machine"]["threading_layer"] in ("omp", "workqueue", "tbb")
    assert [r["n"] for r in report["results"]] == [200]
    for r in report["results"]:
        assert KEYS <= set(r)
        assert r["swarmfield_s_per_step"] > 0 and r["bound_s_per_step"] > 0
        assert r["speedup"] is None or r["speedup"] > 0
    assert [r["n"] for r in report["contention"]] == [200]
    for r in report["contention"]:
        assert r["quiet_s_per_step"] > 0 and r["busy_s_per_step"] > 0
        assert r["slowdown"] == pytest.approx(r["busy_s_per_step"] / r["quiet_s_per_step"])
    rows = {(r["law"], r["safety"]) for r in report["laws"]}
    assert rows == {(law, s) for law in ("thesis", "reynolds") for s in ("none", "cbf")}
    for r in report["laws"]:
        assert r["n"] == 600 and r["s_per_step"] > 0 and r["vs_thesis"] > 0
        # the compiled laws where they apply: no filter
        assert ("compiled law" in r["engine"]) == (r["safety"] == "none" and r["law"] != "thesis")
    batch = report["batch"]
    assert batch["runs_per_second"] > 0 and batch["baseline_runs_per_second"] > 0 and batch["runs"] == 8
    # the other laws and the filter through the batch loop, each against its loop of simulate()
    assert [(r["law"], r["safety"]) for r in batch["laws"]] == [(law, s) for law, s, _ in LAW_BATCHES]
    for r in batch["laws"]:
        assert r["runs"] == 8 and r["runs_per_second"] > 0 and r["baseline_runs_per_second"] > 0


@pytest.mark.parametrize("law", ["gradient_apf", "olfati_saber", "formation"])
def test_every_laws_row_runs_the_engine_it_names(law):
    from swarmfield.benchmarks.laws import time_law

    for safety in ("none", "cbf"):
        row = time_law(300, law, safety, steps=1, limit_s=10.0)
        assert row["law"] == law and row["safety"] == safety and row["n"] == 300 and row["s_per_step"] > 0
        assert ("compiled law" in row["engine"]) == (safety == "none")


def test_bench_bad_sizes(capsys):
    assert main(["bench", "--sizes", "ten"]) == 2
    assert "--sizes" in capsys.readouterr().err
    assert main(["bench", "--laws", "--law-names", "thesis,flock"]) == 2
    assert "--law-names" in capsys.readouterr().err
    assert main(["bench", "--batch", "--batch-laws", "thesis,flock"]) == 2
    assert "--batch-laws: unknown law 'flock'" in capsys.readouterr().err
    assert main(["bench", "--laws", "--law-names", "orca_pyrvo", "--dim", "3"]) == 2  # pyrvo is planar
    assert "--law-names: orca_pyrvo runs in 2 dimensions, not 3" in capsys.readouterr().err
    assert main(["bench", "--dim", "4"]) == 2


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--sizes", "1e30"], "--sizes: 1e+30 agents need about"),  # once a numpy traceback
        (["--sizes", "1e12"], "--sizes: 1e+12 agents need about"),  # once a MemoryError in a worker
        (["--sizes", "10", "--laws", "--law-sizes", "1e30"], "--law-sizes: 1e+30 agents"),
        (["--sizes", "10", "--steps", "100000000000"], "--steps: must be 1 to 10,000"),  # once ran until killed
        (["--sizes", "10", "--steps", "0"], "--steps"),
    ],
)
def test_bench_refuses_what_cannot_fit_or_end_before_it_starts(capsys, args, field):
    assert main(["bench", *args, "--no-baseline"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err

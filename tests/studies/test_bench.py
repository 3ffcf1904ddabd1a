"""The bench command's output shape at small N (no timing is asserted)."""

from __future__ import annotations

import json

import pytest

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
def test_bench_json_shape(capsys):
    assert main(["bench", "--sizes", "50,200", "--steps", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"machine", "results"} <= set(report)
    assert [r["n"] for r in report["results"]] == [50, 200]
    for r in report["results"]:
        assert KEYS <= set(r)
        assert r["swarmfield_s_per_step"] > 0 and r["bound_s_per_step"] > 0
        assert r["speedup"] is None or r["speedup"] > 0


def test_bench_bad_sizes(capsys):
    assert main(["bench", "--sizes", "ten"]) == 2
    assert "--sizes" in capsys.readouterr().err
    assert main(["bench", "--dim", "4"]) == 2

"""Recording a period and a subset, streaming to Parquet, and metrics seen at every step."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.metrics.summary import summary
from swarmfield.record.result import read_result, read_trajectory
from swarmfield.scenario.load import load_scenario


def _close(a, b, rel=1e-12):
    if a is None or b is None or isinstance(a, bool):
        assert a == b
    elif isinstance(a, list):
        np.testing.assert_allclose(np.array(a, dtype=float), np.array(b, dtype=float), rtol=rel, atol=1e-300)
    else:
        assert a == pytest.approx(b, rel=rel)


@pytest.mark.parametrize(
    "name,extra",
    [
        ("case2", []),
        ("obstacles", []),
        ("case1", ["controller.repulsive.type=gradient"]),
        ("case1", ["swarm.sensing_range=2.0"]),
        *[
            (
                "case1",
                [
                    f"faults=[{{agents: [1], kind: {kind}, at: 0.5{more}}}]",
                    "swarm.formation.ring.radius=6",
                    "duration=1.5",
                ],
            )
            for kind, more in (
                ("vanish", ""),
                ("freeze", ""),
                ("stuck", ", acceleration: [3, 0, 0]"),
                ("bias", ", position_bias: [0.5, 0, 0]"),
            )
        ],
    ],
)
def test_online_metrics_equal_the_offline_ones(name, extra):
    """Every registered metric, on the fly (partial record) and over the whole record: the same
    accumulators, so the same numbers (violating pairs included), with every fault kind."""
    full = simulate(load_scenario(name, extra))
    n = full.n_agents
    part = simulate(load_scenario(name, [*extra, f"recording.agents={list(range(n))}", "recording.every=7"]))
    assert full.complete and not part.complete and part.online is not None
    a, b = summary(full).to_dict(), summary(part).to_dict()
    assert list(a) == list(b)
    for key in a:
        if key in ("fault_response", "command_response"):
            for ca, cb in zip(a[key], b[key], strict=True):
                assert ca.keys() == cb.keys()
                for sub in ca:
                    if isinstance(ca[sub], (str, list)):
                        assert cb[sub] == ca[sub], (key, sub)
                    else:
                        _close(cb[sub], ca[sub], rel=1e-9)
        elif key == "violating_pairs":
            assert b[key] == a[key]
        else:
            _close(b[key], a[key])


def test_period_and_subset_keep_the_right_samples():
    full = simulate(load_scenario("case1"))
    part = simulate(load_scenario("case1", ["recording.every=10", "recording.agents=[3, 1]"]))
    steps = np.arange(0, 5001, 10)
    np.testing.assert_array_equal(part.t, full.t[steps])
    np.testing.assert_array_equal(part.positions, full.positions[steps][:, [3, 1]])
    np.testing.assert_array_equal(part.neighbour, full.neighbour[steps][:, [3, 1]])
    assert part.positions.shape == (501, 2, 3)


def test_last_step_is_always_kept():
    part = simulate(load_scenario("case1", ["duration=1.0", "recording.every=300"]))
    assert part.t.tolist() == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.0])


def test_stream_round_trip(tmp_path):
    path = tmp_path / "traj.parquet"
    scn = load_scenario("case2", ["recording.every=5", "recording.agents=[0, 2, 4]", "recording.chunk_samples=100"])
    res = simulate(scn, stream_to=str(path))
    assert res.positions is None and res.trajectory_file == str(path)
    mem = simulate(scn)
    table, scenario_yaml, versions = read_trajectory(path)
    assert table.num_rows == len(mem.t) * 3
    assert pq.ParquetFile(path).num_row_groups == int(np.ceil(len(mem.t) / 100))
    back = read_result(path)
    np.testing.assert_array_equal(back.positions, mem.positions)
    np.testing.assert_array_equal(back.agents, [0, 2, 4])
    assert back.record_every == 5
    assert summary(res) == summary(mem)


@pytest.mark.heavy
def test_large_swarm_through_the_simulator_with_a_subset():
    """1,500 agents (cell-list path, state kept permuted): the recorded agents match the reference engine."""
    f = "{random: {count: 1500, size: [120, 120, 120], min_separation: 1.0, velocity: [5, 0, 0], velocity_noise: 1}}"
    base = [f"swarm.formation={f}", "duration=0.06", "recording.agents=[0, 7, 1499]", "recording.every=3"]
    fast = simulate(load_scenario("case1", base))
    ref = simulate(load_scenario("case1", [*base, "controller.engine=reference"]))
    np.testing.assert_array_equal(fast.neighbour, ref.neighbour)
    assert np.abs(fast.positions - ref.positions).max() <= 1e-12 * np.abs(ref.positions).max()
    _close(summary(fast).min_distance, summary(ref).min_distance)


def test_cli_out_streams_and_draws(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                "case1",
                "--json",
                "--out",
                str(out),
                "--set",
                "recording.every=20",
                "--set",
                "recording.agents=[0, 1]",
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.parquet", "metrics.json", "scenario.yaml", "trajectories.png"} <= names
    assert json.loads((out / "metrics.json").read_text()) == {"complete": True, **d}


@pytest.mark.parametrize(
    "value,expected",
    [
        ("[]", "must not be empty"),
        ("[9]", "agent 9 does not exist"),
        ("[1, 1]", "lists an agent twice"),
        ("[-1]", "recording.agents[0]"),
    ],
)
def test_bad_recording(value, expected, capsys):
    assert main(["validate", "case1", "--set", f"recording.agents={value}"]) == 2
    assert expected in capsys.readouterr().err
    assert main(["validate", "case1", "--set", "recording.every=0"]) == 2

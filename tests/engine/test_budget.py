"""Work that cannot fit is refused before it starts; validate makes the run's own checks."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from swarmfield.cli import main
from swarmfield.engine.budget import MAX_STEPS, check_budget, estimate
from swarmfield.engine.recording import Recorder
from swarmfield.engine.run import simulate
from swarmfield.errors import ScenarioError
from swarmfield.scenario.load import load_scenario


@pytest.mark.parametrize(
    "over, field",
    [
        (["duration=1e300"], "duration"),
        (["dt=1e-300"], "duration"),
        ([f"duration={MAX_STEPS * 0.001 * 1.5}"], "duration"),
        (["swarm.formation.ring.count=1000000000000"], "swarm"),
        (["swarm.formation.ring.count=2000000", "duration=10"], "recording"),
    ],
)
def test_validate_and_run_refuse_what_cannot_fit_in_one_line(capsys, over, field):
    sets = [a for o in over for a in ("--set", o)]
    for command in ("validate", "run"):
        assert main([command, "case1", *sets]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and err.startswith(f"swarmfield: error: {field}:"), err


def test_the_estimate_counts_the_kept_samples_and_the_fix_is_named():
    scn = load_scenario("case1", ["duration=1000"])
    est = estimate(scn)
    assert est.steps == 10**6 and est.kept_samples == 10**6 + 1
    assert est.record_bytes > 10**6 * 5 * 8 * 12  # vectors and scalars for five agents
    with pytest.raises(ScenarioError, match="recording.every"):
        check_budget(scn, memory=est.work_bytes + est.record_bytes // 2)
    assert check_budget(scn, streamed=True, memory=est.work_bytes * 2).record_bytes == 0
    thin = load_scenario("case1", ["duration=1000", "recording.every=1000"])
    assert estimate(thin).kept_samples == 1001


@pytest.mark.parametrize(
    "over",
    [
        ["controller.engine=fused", "controller.law=olfati_saber"],
        [
            "swarm.vehicle={type: fixed_wing, min_airspeed: 10, max_airspeed: 20}",
            "swarm.velocities=[[0,0,0],[0,0,0]]",
            "swarm.positions=[[0,0,0],[9,0,0]]",
            "swarm.formation=null",
        ],
    ],
)
def test_validate_fails_where_run_fails(capsys, over):
    sets = [a for o in over for a in ("--set", o)]
    assert main(["run", "case1", *sets, "--set", "duration=0.01"]) == 2
    run_err = capsys.readouterr().err
    assert main(["validate", "case1", *sets]) == 2
    assert capsys.readouterr().err == run_err


def test_the_recorder_holds_constant_memory_in_the_number_of_steps():
    sizes = []
    for steps in (10**5, 10**6):
        tracemalloc.start()
        rec = Recorder(steps, 1, 2, ("positions",), every=steps)
        assert rec.wants(0) and rec.wants(steps) and not rec.wants(1)
        np.testing.assert_array_equal(rec.times, [0, steps])
        sizes.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert sizes[1] < sizes[0] * 1.5 + 10_000  # it was 71 MB at 10^6 steps (a list and a set of them)


def test_an_uneven_period_keeps_the_last_sample():
    rec = Recorder(10, 1, 2, ("positions",), every=4)
    assert rec.n_kept == 4
    np.testing.assert_array_equal(rec.times, [0, 4, 8, 10])


def test_the_written_scenario_says_what_ran():
    res = simulate(load_scenario("case1", ["swarm.formation.ring.count=1200", "duration=0.002"]))
    assert res.scenario.controller.engine == "fused"
    assert res.scenario.controller.neighbour_search == "cell_list"
    small = simulate(load_scenario("case1", ["duration=0.002"]))
    assert small.scenario.controller.neighbour_search == "brute_force"


def test_a_partial_run_holds_bounded_memory_in_the_number_of_steps():
    """The on-the-fly metrics held up to 2^16 samples of a 2-agent run (320 MB) before passing them on."""
    over = [
        "swarm.formation=null",
        "swarm.positions=[[0, 0, 0], [50, 0, 0]]",
        "swarm.velocities=[[0, 0, 0], [0, 0, 0]]",
        "recording.every=1000",
        "recording.agents=[0, 1]",
    ]
    simulate(load_scenario("case1", [*over, "duration=0.5"]))  # compile first
    peaks = []
    for duration in (3, 12):
        tracemalloc.start()
        simulate(load_scenario("case1", [*over, f"duration={duration}"]))
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < peaks[0] + 1_000_000  # four times the steps, not a megabyte more

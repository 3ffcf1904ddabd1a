"""The thread governor picks the faster thread count, and the count never changes the numbers."""

from __future__ import annotations

import numba
import numpy as np
import pytest

import swarmfield.engine.governor as governor
from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario

needs_two = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="one thread: nothing to choose")


@pytest.fixture(autouse=True)
def _every_thread(all_threads):
    """Each test starts with the whole pool, as a run outside the test suite does."""


class _Clock:
    """A fake perf_counter: each step lasts what ``cost(threads)`` says for the thread count in force."""

    def __init__(self, cost):
        self.t = 0.0
        self.cost = cost
        self.started = False

    def __call__(self) -> float:
        if self.started:  # end of a step
            self.t += self.cost(numba.get_num_threads())
        self.started = not self.started
        return self.t


@needs_two
def test_it_moves_to_one_thread_when_that_is_faster_and_back_when_the_machine_is_quiet(monkeypatch):
    most = numba.get_num_threads()
    busy = {"on": True}
    # busy: a parallel step 13 ms, a serial one 6 ms; quiet: 4 ms and 6 ms (the measured shape)
    clock = _Clock(lambda n: (0.013 if n > 1 else 0.006) if busy["on"] else (0.004 if n > 1 else 0.006))
    monkeypatch.setattr(governor.time, "perf_counter", clock)
    gov = governor.ThreadGovernor(enabled=True)
    seen = []
    try:
        for k in range(200):
            if k == 100:
                busy["on"] = False
                assert gov.switches == 1 and gov.current == 1  # switched at the first probe, and stayed
            gov.begin()
            seen.append(numba.get_num_threads())
            gov.end()
        settled = seen[governor.FIRST_PROBE + governor.PROBE : 100]
        # one thread but for the probes of every thread, PROBE steps in every PERIOD
        assert seen[0] == most and settled.count(most) <= governor.PROBE * (len(settled) // governor.PERIOD + 1)
        assert seen[-1] == most and gov.switches == 2 and gov.current == most  # and back once quiet
    finally:
        gov.close()
    assert numba.get_num_threads() == most


@needs_two
def test_it_keeps_every_thread_when_the_probe_is_not_clearly_faster(monkeypatch):
    clock = _Clock(lambda n: 0.010 if n > 1 else 0.0095)  # within the margin: not worth a switch
    monkeypatch.setattr(governor.time, "perf_counter", clock)
    gov = governor.ThreadGovernor(enabled=True)
    for _ in range(120):
        gov.begin()
        gov.end()
    assert gov.switches == 0 and numba.get_num_threads() == gov.most
    gov.close()


def test_small_runs_are_not_governed():
    assert not governor.ThreadGovernor.for_run(governor.GOVERN_FROM - 1).enabled


@needs_two
def test_the_thread_count_never_changes_the_numbers():
    scn = load_scenario(
        "case1",
        ["swarm.formation.ring.count=3000", "swarm.formation.ring.radius=1000", "duration=0.05",
         "controller.repulsive.type=sinusoidal"],
    )  # fmt: skip
    before = numba.get_num_threads()
    runs = []
    try:
        for n in (1, before):
            numba.set_num_threads(n)
            runs.append(simulate(scn))
    finally:
        numba.set_num_threads(before)
    for field in ("positions", "velocities", "acceleration", "neighbour"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field), err_msg=field)

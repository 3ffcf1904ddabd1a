"""Shared helpers for the tests."""

from __future__ import annotations

import os
import subprocess
import sys
import time

# figures to files only, as the command line does (the library never picks a backend)
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from browser import browser  # noqa: E402, F401 - the headless Chromium fixture (tests/browser.py)
from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario

if os.environ.get("PYTEST_XDIST_WORKER") and int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    # Workers share the cores: a worker's parallel kernels would only wait on the other worker's
    # (the contention of docs/benchmarks.md, with every worker its neighbour's). Each worker runs
    # the kernels on one thread, and so do the commands the tests start; the tests of threads
    # themselves take the whole pool (the ``all_threads`` fixture).
    import numba

    numba.set_num_threads(1)
    os.environ.setdefault("SWARMFIELD_THREADS", "1")


@pytest.fixture
def all_threads():
    """The compiled kernels on every thread of the pool for the test, as outside the test run."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    yield numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(before)


# The kernels most tests, and the commands they start, load: compiled once, before the workers start.
# Numba compiles a kernel on first use in each process that finds it missing from the cache; on a
# fresh install every worker and every command a test starts would compile the same kernels at once
# (a cold `swarmfield run case1` is about 50 s of compiling, against 4 s warm). Two processes, so
# that both cores work. A kernel both need is compiled by the first to reach it, and the other then
# finds it in the cache: so the first compiles the compiled laws and the k nearest first, while the
# second compiles the filters on the reference engine, which needs neither, and only then the
# in-place filter on the compiled laws. The batch loop of the sensed loop (engine.batch_kernels, which
# runs a small swarm's compiled law, and any law behind the filter) is the first's first kernel.
_WARM = (
    # the compiled laws in blocks (the batch loop) and the k nearest; the thesis law: fused all-pairs
    # blocks, the sampled loop; the metrics
    """
from swarmfield import load_scenario, simulate
from swarmfield.metrics.summary import summary
for sets in (["duration=0.05", "controller.law=olfati_saber"], ["duration=0.05", "controller.law=reynolds"],
             ["duration=0.003", "controller.law=gradient_apf", "swarm.formation.ring.count=1500",
              "swarm.formation.ring.radius=300"],
             ["duration=0.05"], ["duration=0.05", "controller.sample_period=0.01"]):
    summary(simulate(load_scenario("case1", sets)))
""",
    # the filters on the reference engine (numpy laws), the thesis law's cell list at scale, then
    # the filter in place on the compiled laws step by step (a large swarm; a small one whose command
    # is held over several steps), sensing, vehicles; last the filter in blocks (by then the first
    # process has compiled the batch loop, and this one finds it in the cache)
    """
from swarmfield import load_scenario, simulate
from swarmfield.metrics.summary import summary
cbf = ["duration=0.05", "controller.safety=cbf"]
ref = ["controller.engine=reference"]
held = ["controller.sample_period=0.002"]
for sets in (cbf + ref, cbf + ref + ["controller.cbf.form=braking"], cbf + ref + ["controller.cbf.form=exponential"],
             cbf + ["sensing={position_noise: 0.05}"],
             ["duration=0.003", "swarm.formation.ring.count=3000", "swarm.formation.ring.radius=1000"],
             cbf + ["swarm.formation.ring.count=600", "swarm.formation.ring.radius=60", "duration=0.002"],
             cbf + held, cbf + held + ["controller.law=olfati_saber", "controller.cbf.form=braking"],
             ["duration=0.05", "swarm.vehicle=multirotor"], ["duration=0.05", "sensing={latency: 2}"],
             cbf, cbf + ["controller.law=olfati_saber", "controller.cbf.form=braking"]):
    summary(simulate(load_scenario("case1", sets)))
""",
)


def pytest_sessionstart(session):
    """With xdist workers, warm the kernel cache first (see ``_WARM``); a failure here fails nothing."""
    if os.environ.get("PYTEST_XDIST_WORKER") or not getattr(session.config.option, "numprocesses", None):
        return
    start = time.monotonic()
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL) for code in _WARM]
    codes = []
    for proc in procs:
        try:
            codes.append(proc.wait(timeout=900))
        except subprocess.TimeoutExpired:
            proc.kill()
            codes.append("timed out")
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    line = f"kernel cache warmed in {time.monotonic() - start:.0f} s (exit codes {codes})"
    if reporter is not None:
        reporter.write_line(line)


def pytest_collection_modifyitems(config, items):
    """The tests marked ``heavy`` first: with ``-n`` workers no long test is left to run alone at the end."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)  # stable: otherwise in file order


@pytest.fixture(scope="session")
def case1_runs():
    """Case I at r = 8 m for the three potentials, RK4, dt = 1 ms (shared: they are slow-ish)."""
    return {
        pot: simulate(load_scenario("case1", [f"controller.repulsive.type={pot}"]))
        for pot in ("gradient", "gaussian", "sinusoidal")
    }


@pytest.fixture
def one_line_error(tmp_path, capsys):
    """Run the CLI on ``argv`` with ``--out`` in a fresh folder; check the bad-input contract
    (exit 2, one line on stderr naming ``field``, no traceback, nothing written) and return the line."""
    from swarmfield.cli import main

    def check(argv, field):
        rc = main([*argv, "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert rc == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and field in lines[0], err
        assert "Traceback" not in err
        assert list(tmp_path.iterdir()) == []
        return lines[0]

    return check

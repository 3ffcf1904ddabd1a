"""Shared helpers for the tests."""

from __future__ import annotations

import os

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

"""The thread wait policy and the kernel cache are set before numba loads, never over a user's choice."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from swarmfield import runtime


def test_a_short_spin_is_set_unless_the_user_chose():
    env: dict[str, str] = {}
    runtime.configure(env)
    assert env["GOMP_SPINCOUNT"] == str(runtime.SPIN_COUNT)
    for mine in ({"OMP_WAIT_POLICY": "active"}, {"GOMP_SPINCOUNT": "0"}):
        env = dict(mine)
        runtime.configure(env)
        assert not ({"OMP_WAIT_POLICY", "GOMP_SPINCOUNT"} - set(mine)) & set(env) and {k: env[k] for k in mine} == mine


def test_the_threading_layer_is_chosen_and_the_thread_count_read_unless_the_user_chose():
    env: dict[str, str] = {"SWARMFIELD_THREADS": "1"}
    runtime.configure(env)
    assert env["NUMBA_THREADING_LAYER_PRIORITY"].split()[0] == "omp" and env["NUMBA_NUM_THREADS"] == "1"
    for mine in ({"NUMBA_THREADING_LAYER": "workqueue"}, {"NUMBA_THREADING_LAYER_PRIORITY": "tbb omp workqueue"}):
        env = dict(mine)
        runtime.configure(env)
        assert "NUMBA_THREADING_LAYER_PRIORITY" not in set(env) - set(mine) and {k: env[k] for k in mine} == mine
    env = {"SWARMFIELD_THREADS": "4", "NUMBA_NUM_THREADS": "2"}
    runtime.configure(env)
    assert env["NUMBA_NUM_THREADS"] == "2"  # numba's own setting wins
    for bad in ("zero", "0", "-1", "1.5"):
        with pytest.raises(ValueError, match="SWARMFIELD_THREADS"):
            runtime.threads_from_environment({"SWARMFIELD_THREADS": bad})


def test_threads_option_sets_the_kernels_threads_and_bad_counts_get_one_line(capsys, monkeypatch, all_threads):
    import numba

    from swarmfield.cli import main

    before = numba.get_num_threads()
    try:
        assert main(["--threads", "1", "validate", "case1"]) == 0
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(before)
    capsys.readouterr()
    most = numba.config.NUMBA_NUM_THREADS
    for bad in ("0", str(most + 1)):
        assert main(["--threads", bad, "validate", "case1"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--threads" in err[0] and f"between 1 and {most}" in err[0]
    monkeypatch.setenv("SWARMFIELD_THREADS", "many")
    assert main(["validate", "case1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SWARMFIELD_THREADS" in err[0] and "'many'" in err[0]


def test_threads_for_runs_little_work_on_one_thread(all_threads):
    import numba

    before = numba.get_num_threads()
    with runtime.threads_for(runtime.PARALLEL_FROM - 1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with runtime.threads_for(runtime.PARALLEL_FROM):
        assert numba.get_num_threads() == before


def test_the_package_set_it_in_this_process():
    assert "GOMP_SPINCOUNT" in os.environ or "OMP_WAIT_POLICY" in os.environ


def test_no_writable_cache_place_falls_back_to_a_temporary_directory(monkeypatch):
    unwritable = Path("/dev/null/nowhere")  # below a file: nothing can be made there
    assert runtime.cache_directory_needed(unwritable, unwritable)
    assert not runtime.cache_directory_needed(Path(runtime.__file__).parent, unwritable)
    monkeypatch.setattr(runtime, "cache_directory_needed", lambda package, user: True)
    env: dict[str, str] = {}
    runtime.configure(env)
    assert Path(env["NUMBA_CACHE_DIR"]).parent == Path(tempfile.gettempdir())
    assert Path(env["NUMBA_CACHE_DIR"]).name.startswith("swarmfield-numba-")
    mine = {"NUMBA_CACHE_DIR": "/somewhere/mine"}
    runtime.configure(mine)
    assert mine["NUMBA_CACHE_DIR"] == "/somewhere/mine"


def test_a_command_runs_with_an_unwritable_home_and_the_fallback_cache(tmp_path):
    """The reproducer: RuntimeError 'cannot cache function' for every command; here a run completes."""
    env = {**os.environ, "HOME": "/dev/null/nohome", "XDG_CACHE_HOME": "/dev/null/nocache"}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")  # what configure picks when nothing else is writable
    r = subprocess.run(
        # the reference engine: fewer kernels to compile into the cold cache than the fused loop
        [
            sys.executable,
            "-m",
            "swarmfield.cli",
            "run",
            "case1",
            "--json",
            "--set",
            "duration=0.01",
            "--set",
            "controller.engine=reference",
        ],  # fmt: skip
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    assert any((tmp_path / "cache").rglob("*.nbi"))  # the kernels were cached there


def test_kernel_arrays_are_contiguous_and_writable_and_copied_only_when_they_must_be():
    """One array type per kernel argument (numba types the read-only flag): a broadcast view or a
    read-only input comes back a writable copy, a writable contiguous input of the shape as it is."""
    import numpy as np

    from swarmfield.runtime import kernel_array

    own = np.zeros((2, 3))
    assert kernel_array(own, np.float64, (2, 3)) is own  # nothing to do: no copy
    view = np.broadcast_to(np.arange(3.0), (2, 3))
    assert not view.flags.writeable
    got = kernel_array(view)
    assert got.flags.writeable and got.flags.c_contiguous and got.tolist() == view.tolist()
    spread = kernel_array(np.arange(3.0), np.float64, (2, 3))
    assert spread.shape == (2, 3) and spread.flags.writeable
    strided = kernel_array(np.zeros((3, 4))[:, ::2], np.int64)
    assert strided.dtype == np.int64 and strided.flags.c_contiguous and strided.flags.writeable


def test_pid_alive_is_true_for_a_running_process_and_false_for_a_finished_one():
    pid_alive = runtime.pid_alive
    assert pid_alive(os.getpid())
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert not pid_alive(child.pid)
    assert not pid_alive(2**31 - 1) and not pid_alive(2**70)
    assert not pid_alive(0) and not pid_alive(-1)  # a group or every process, never one process
    assert pid_alive(1)  # init: another user's process counts as running


def test_a_fork_after_the_openmp_kernels_ran_warns_how_to_start_workers(monkeypatch):
    import numba

    monkeypatch.setattr(runtime, "_fork_warned", False)
    monkeypatch.setattr(numba, "threading_layer", lambda: "omp")
    with pytest.warns(RuntimeWarning, match="'spawn' or 'forkserver'"):
        runtime._before_fork()
    monkeypatch.setattr(runtime, "_fork_warned", False)
    monkeypatch.setattr(numba, "threading_layer", lambda: "workqueue")
    assert runtime._fork_warning() is None

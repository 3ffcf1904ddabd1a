"""The thread wait policy and the kernel cache are set before numba loads, never over a user's choice."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from swarmfield import runtime


def test_a_short_spin_is_set_unless_the_user_chose():
    env: dict[str, str] = {}
    runtime.configure(env)
    assert env["GOMP_SPINCOUNT"] == str(runtime.SPIN_COUNT)
    for mine in ({"OMP_WAIT_POLICY": "active"}, {"GOMP_SPINCOUNT": "0"}):
        env = dict(mine)
        runtime.configure(env)
        assert env == mine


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
        [sys.executable, "-m", "swarmfield.cli", "run", "case1", "--json", "--set", "duration=0.01"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    assert any((tmp_path / "cache").rglob("*.nbi"))  # the kernels were cached there

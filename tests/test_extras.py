"""A missing optional extra is one line with its install command (wheel and clone), exit code 2,
for every command and module that needs one; nothing is written."""

from __future__ import annotations

import subprocess
import sys

import pytest

from swarmfield.extras import EXTRAS, MissingExtra, install_hint, missing_extra, require


def _one_line(capsys, code: int, extra: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("swarmfield: error:"), err
    assert f'pip install "swarmfield[{extra}]"' in err[0] and f'pip install ".[{extra}]"' in err[0], err
    return err[0]


@pytest.mark.parametrize(
    "blocked, args, extra, what",
    [
        (["zenoh"], ["agents", "case1"], "zenoh", "agents needs eclipse-zenoh"),
        (
            ["pymavlink"],
            [
                "fly",
                "case1",
                "--link",
                "udpout:127.0.0.1:9",
                "--sysid",
                "1,2,3,4,5",
                "--set",
                "swarm.vehicle=multirotor",
            ],
            "mavlink",
            "fly needs pymavlink",
        ),  # fmt: skip
        (
            ["pymavlink"],
            ["sim-vehicle", "case1", "--set", "swarm.vehicle=multirotor"],
            "mavlink",
            "sim-vehicle needs pymavlink",
        ),  # fmt: skip
        (["rerun"], ["run", "case1", "--view", "--set", "duration=0.1"], "view", "--view needs rerun-sdk"),
        (["pyrvo"], ["run", "case1", "--set", "controller.law=orca_pyrvo", "--set", "duration=0.1"], "orca", "pyrvo"),
        (["optuna"], ["tune", "case1-tune", "--trials", "2"], "studies", "tune needs optuna"),
        (["cma"], ["falsify", "case1-falsify", "--budget", "2"], "studies", "falsify needs cma"),
        (["dask", "distributed"], ["sweep", "case1-tune", "--workers", "2"], "studies", "--workers"),
    ],
)
def test_a_command_without_its_extra_is_one_line_exit_2(tmp_path, capsys, monkeypatch, blocked, args, extra, what):
    from swarmfield.cli import main

    monkeypatch.chdir(tmp_path)
    for name in blocked:
        monkeypatch.setitem(sys.modules, name, None)  # import raises ModuleNotFoundError, as uninstalled
    line = _one_line(capsys, main(args), extra)
    assert what in line and "Traceback" not in line
    assert list(tmp_path.iterdir()) == []


def test_falsify_with_stl_without_rtamt_is_one_line(monkeypatch):
    from swarmfield.studies import stl

    monkeypatch.setitem(sys.modules, "rtamt", None)
    with pytest.raises(MissingExtra) as info:
        stl.parse_stl("always (r_min >= 0.2)")
    assert 'pip install "swarmfield[studies]"' in str(info.value) and "rtamt" in str(info.value)


def test_the_envs_and_the_frames_without_their_extras_say_how_to_install_them(monkeypatch):
    import swarmfield.envs
    from swarmfield.record.result import SimulationResult

    monkeypatch.setitem(sys.modules, "gymnasium", None)
    monkeypatch.delitem(sys.modules, "swarmfield.envs.gym", raising=False)
    with pytest.raises(ModuleNotFoundError) as info:  # a MissingExtra is one, for code that falls back
        swarmfield.envs.SwarmGymEnv  # noqa: B018
    assert isinstance(info.value, MissingExtra) and info.value.name == "gymnasium"
    assert str(info.value).startswith("swarmfield.envs.SwarmGymEnv needs gymnasium, from the rl extra")
    for module, method in (("pandas", "to_pandas"), ("xarray", "to_xarray")):
        monkeypatch.setitem(sys.modules, module, None)
        with pytest.raises(MissingExtra, match=r'frames extra: pip install "swarmfield\[frames\]"'):
            getattr(SimulationResult, method)(None)  # the import is the first thing each does


def test_the_hint_and_the_mapping():
    assert install_hint("studies") == 'pip install "swarmfield[studies]" (in a clone\'s root: pip install ".[studies]")'
    assert set(EXTRAS.values()) <= {"zenoh", "mavlink", "view", "rl", "orca", "studies", "frames", "rotorpy"}
    # another module's absence is not an extra's: it is left to propagate
    assert missing_extra(ModuleNotFoundError("no", name="numpy")) is None
    assert missing_extra(ValueError("zenoh")) is None
    assert missing_extra(ModuleNotFoundError("x", name="zenoh.ext")).extra == "zenoh"
    assert require("json", "a test").dumps([]) == "[]"


def test_the_installed_command_without_zenoh_is_one_line():
    """The entry point itself, in a fresh interpreter where zenoh cannot be imported."""
    code = "import sys; sys.modules['zenoh'] = None; from swarmfield.cli import main; sys.exit(main(sys.argv[1:]))"
    got = subprocess.run([sys.executable, "-c", code, "agents", "case1"], capture_output=True, text=True, timeout=120)
    assert got.returncode == 2 and got.stdout == ""
    assert got.stderr.strip().splitlines() == [
        f"swarmfield: error: agents needs eclipse-zenoh, from the zenoh extra: {install_hint('zenoh')}"
    ]

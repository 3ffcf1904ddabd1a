"""Every command that writes an output folder takes the same lock (``view/output.py``'s
``output_lock``): any writer is refused while another holds the folder, the refusal naming the
holder's command, and a ``run --force`` never deletes a running sweep's folder."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from swarmfield.cli import main

SRC = str(Path(__file__).resolve().parents[2] / "src")

STUDY = """\
scenario: case1
seed: 7
set: {duration: 0.2}
axes:
  swarm.formation.ring.radius: {values: [5.0, 6.0]}
"""


@pytest.fixture
def hold(tmp_path):
    """``hold(command)``: another process holds ``tmp_path / 'o'``'s output lock as ``command``."""
    procs = []

    def start(command: str) -> Path:
        code = (
            "import sys, time\n"
            "from swarmfield.view.output import output_lock\n"
            "with output_lock(sys.argv[1], sys.argv[2]):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(120)\n"
        )
        dest = tmp_path / "o"
        proc = subprocess.Popen(
            [sys.executable, "-c", code, str(dest), command],
            stdout=subprocess.PIPE,
            text=True,
            env={"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin"},
        )
        procs.append(proc)
        assert proc.stdout.readline().strip() == "held"
        return dest

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()


DEGRADE = ["degrade", "case1", "--set", "duration=0.2", "--position-noise", "0.1", "--latency", "", "--loss", ""]
DEGRADE += ["--velocity-noise", "", "--quiet"]
COMPARE = ["compare", "--laws", "thesis:sinusoidal", "--scenarios", "case1_r8", "--safety", "none,cbf", "--quiet"]


@pytest.mark.parametrize(
    ("holder", "argv"),
    [
        ("sweep", ["run", "case1", "--set", "duration=0.2", "--force", "--quiet"]),
        ("sweep", COMPARE),
        ("sweep", DEGRADE),
        ("degrade", ["sweep", "STUDY", "--workers", "0", "--quiet"]),
        ("compare", ["sweep", "STUDY", "--workers", "0", "--quiet", "--force"]),
        ("degrade", COMPARE),
        ("tune", ["falsify", "STUDY", "--workers", "0"]),
    ],
    ids=[
        "run-force-vs-sweep",
        "compare-vs-sweep",
        "degrade-vs-sweep",
        "sweep-vs-degrade",
        "sweep-vs-compare",
        "compare-vs-degrade",
        "falsify-vs-tune",
    ],
)
def test_any_writer_is_refused_while_another_command_holds_the_folder(hold, tmp_path, capsys, holder, argv):
    study = tmp_path / "s.yaml"
    study.write_text(STUDY)
    dest = hold(holder)
    dest.mkdir()
    (dest / "part-keep.parquet").write_text("a running writer's file\n")
    argv = [str(study) if a == "STUDY" else a for a in argv]
    assert main([*argv, "--out", str(dest)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert "--out" in err[0] and f"being written by a {holder} (pid " in err[0], err[0]
    assert (dest / "part-keep.parquet").read_text() == "a running writer's file\n"  # nothing removed


@pytest.mark.parametrize("kind", ["sweep", "tune"])
def test_sweep_and_tune_write_under_the_folders_one_lock(tmp_path, monkeypatch, kind):
    """The lock they hold is the one beside the folder that run/compare/degrade take, recording them."""
    from swarmfield.studies import sweep as sweep_mod
    from swarmfield.studies import tune as tune_mod

    out = tmp_path / "o"
    seen = []

    def peek(*a, **k):
        seen.append((tmp_path / ".o.swarmfield-lock").read_text())
        raise RuntimeError("stop here")

    study = tmp_path / "s.yaml"
    if kind == "sweep":
        study.write_text(STUDY)
        monkeypatch.setattr(sweep_mod, "_sweep_locked", peek)
        with pytest.raises(RuntimeError):
            sweep_mod.sweep(study, out, workers=0)
    else:
        pytest.importorskip("optuna")
        study.write_text(
            STUDY.split("axes:")[0]
            + "tune:\n  parameters: {controller.k: {range: [1.0, 9.0]}}\n  objective: {metric: min_distance, direction: maximize}\n  trials: 2\n"
        )
        monkeypatch.setattr(tune_mod, "_start", peek)
        with pytest.raises(RuntimeError):
            tune_mod.tune(study, out, workers=0)
    assert seen and seen[0].split()[0] == "pid" and seen[0].split()[2] == kind, seen
    assert not (out / "_lock").exists()

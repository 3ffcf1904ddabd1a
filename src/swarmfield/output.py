"""Writing a run's files: all into a staging folder, then moved into place.

Nothing half-written is ever left at the destination: a failure while
writing removes the staging folder and leaves the destination as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import ScenarioError

__all__ = ["staged_directory", "write_run", "run_to_directory", "json_dumps"]

#: Above this many recorded rows (samples x agents) ``--out`` draws no figures.
FIGURE_ROWS = 2_000_000


def json_dumps(obj) -> str:
    """JSON with NaN/inf refused (they are not JSON); indented unless it holds long per-agent lists."""
    long = isinstance(obj, dict) and any(isinstance(v, list) and len(v) > 1000 for v in obj.values())
    return json.dumps(obj, indent=None if long else 2, allow_nan=False)


@contextmanager
def staged_directory(dest: str | Path):
    """Yield a fresh folder; on success its files replace those of ``dest``.

    ``dest`` may exist (its other files are kept) or not (it is created).
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise ScenarioError("--out", f"{str(dest)!r} exists and is not a directory")
    parent = dest.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=parent))
    except OSError as exc:
        raise ScenarioError("--out", f"cannot write to {str(parent)!r}: {exc.strerror}") from None
    try:
        yield stage
        if not dest.exists():
            os.rename(stage, dest)
            return
        for item in stage.iterdir():
            target = dest / item.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(item, target)
        stage.rmdir()
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def run_to_directory(scn, dest: str | Path):
    """Simulate ``scn`` and write its files to ``dest`` (see :func:`write_run`).

    When ``scn.recording`` keeps only part of the run, the trajectory is
    streamed to ``trajectory.parquet`` while the run goes, and the figures
    are drawn from what was kept. Returns (result, summary, names written).
    """
    from . import plots
    from .metrics import summary as summarize
    from .result import read_result
    from .scenario import scenario_to_yaml
    from .simulator import simulate

    rc = scn.recording
    if rc.every == 1 and rc.agents is None:
        result = simulate(scn)
        metrics = summarize(result)
        return result, metrics, write_run(result, metrics, dest)
    with staged_directory(dest) as stage:
        path = stage / "trajectory.parquet"
        result = simulate(scn, stream_to=str(path))
        metrics = summarize(result)
        (stage / "metrics.json").write_text(json_dumps(metrics.to_dict()) + "\n")
        (stage / "scenario.yaml").write_text(scenario_to_yaml(scn))
        n_sel = scn.n_agents if rc.agents is None else len(rc.agents)
        if len(result.t) * n_sel <= FIGURE_ROWS:
            kept = read_result(path)
            drawn = ("trajectories", "velocities", "control") + (("potential",) if scn.controller.law == "thesis" else ())
            for name in drawn:
                fig = getattr(plots, {"trajectories": "trajectories", "velocities": "velocity_components",
                                      "control": "control_effort", "potential": "lyapunov"}[name])(kept)  # fmt: skip
                plots.save(fig, stage / f"{name}.png")
        names = sorted(p.name for p in stage.iterdir())
    return result, metrics, names


def write_run(result, summary, dest: str | Path) -> list[str]:
    """Write ``trajectory.parquet``, ``metrics.json``, ``scenario.yaml`` and figures to ``dest``.

    Returns the names written.
    """
    from . import plots
    from .scenario import scenario_to_yaml

    with staged_directory(dest) as stage:
        result.write_parquet(stage / "trajectory.parquet")
        (stage / "metrics.json").write_text(json_dumps(summary.to_dict()) + "\n")
        (stage / "scenario.yaml").write_text(scenario_to_yaml(result.scenario))
        for name, fig in plots.standard_figures(result, result.scenario.name).items():
            plots.save(fig, stage / f"{name}.png")
        names = sorted(p.name for p in stage.iterdir())
    return names

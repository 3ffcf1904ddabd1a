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

from swarmfield.errors import ScenarioError
from swarmfield.results import plots
from swarmfield.scenario.load import scenario_to_yaml

__all__ = ["staged_directory", "write_run", "json_dumps", "FIGURE_ROWS"]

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


def write_run(result, summary, dest: str | Path) -> list[str]:
    """Write ``trajectory.parquet``, ``metrics.json``, ``scenario.yaml`` and figures to ``dest``.

    Returns the names written.
    """

    with staged_directory(dest) as stage:
        result.write_parquet(stage / "trajectory.parquet")
        (stage / "metrics.json").write_text(json_dumps(summary.to_dict()) + "\n")
        (stage / "scenario.yaml").write_text(scenario_to_yaml(result.scenario))
        for name, fig in plots.standard_figures(result, result.scenario.name).items():
            plots.save(fig, stage / f"{name}.png")
        names = sorted(p.name for p in stage.iterdir())
    return names

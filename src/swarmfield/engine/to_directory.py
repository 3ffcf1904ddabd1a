"""``run --out``: simulate a scenario and write its folder (trajectory, metrics, scenario, figures)."""

from __future__ import annotations

from pathlib import Path

from swarmfield.engine.run import simulate
from swarmfield.errors import Interrupted
from swarmfield.metrics.summary import summary as summarize
from swarmfield.results import plots
from swarmfield.results.output import (
    FIGURE_ROWS,
    check_destination,
    json_dumps,
    staged_directory,
    write_metrics,
    write_run,
)
from swarmfield.results.result import read_result
from swarmfield.scenario.load import scenario_to_yaml

__all__ = ["run_to_directory"]


def run_to_directory(scn, dest: str | Path, force: bool = False):
    """Simulate ``scn`` and write its files to ``dest`` (see :func:`write_run`).

    When ``scn.recording`` keeps only part of the run, the trajectory is
    streamed to ``trajectory.parquet`` while the run goes, and the figures
    are drawn from what was kept. Returns (result, summary, names written).

    ``dest`` must be new or empty unless ``force`` (then it is replaced whole). An interrupted stream
    (:class:`~swarmfield.errors.Interrupted`) keeps the rows written, a valid Parquet file, in
    ``dest`` with a ``metrics.json`` of ``"complete": false`` and the time reached.
    """

    rc = scn.recording
    check_destination(dest, force)  # before the run, not after it
    if rc.every == 1 and rc.agents is None:
        result = simulate(scn)
        metrics = summarize(result)
        return result, metrics, write_run(result, metrics, dest, force)
    with staged_directory(dest, force) as stage:
        path = stage / "trajectory.parquet"
        try:
            result = simulate(scn, stream_to=str(path))
        except Interrupted as exc:  # keep the rows written, marked partial (staged_directory moves them in)
            (stage / "metrics.json").write_text(
                json_dumps({"complete": False, "t_reached": exc.t_reached, "duration": scn.duration}) + "\n"
            )
            (stage / "scenario.yaml").write_text(scenario_to_yaml(scn))
            (stage / ".partial").touch()
            exc.kept = str(dest)
            raise
        metrics = summarize(result)
        write_metrics(stage, metrics.to_dict())
        (stage / "scenario.yaml").write_text(scenario_to_yaml(result.scenario))  # as it ran (auto resolved)
        n_sel = scn.n_agents if rc.agents is None else len(rc.agents)
        if len(result.t) * n_sel <= FIGURE_ROWS:
            kept = read_result(path)
            drawn = ("trajectories", "velocities", "control") + (
                ("potential",) if scn.controller.law == "thesis" else ()
            )
            for name in drawn:
                fig = getattr(
                    plots,
                    {
                        "trajectories": "trajectories",
                        "velocities": "velocity_components",
                        "control": "control_effort",
                        "potential": "lyapunov",
                    }[name],
                )(kept)
                plots.save(fig, stage / f"{name}.png")
        names = sorted(p.name for p in stage.iterdir() if not p.name.startswith("."))
    return result, metrics, names

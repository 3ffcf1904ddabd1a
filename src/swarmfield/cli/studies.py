"""``swarmfield sweep``, ``tune``, ``falsify`` and ``plot``: study files and their folders."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from swarmfield.cli.app import JsonOption, QuietOption, WorkersOption, _command, _fmt
from swarmfield.errors import one_line

OutStudy = Annotated[Path | None, typer.Option("--out", help="The study's folder (default: STUDY's name + -sweep).")]


SchedulerOption = Annotated[
    str | None, typer.Option("--scheduler", help="Address of a running Dask scheduler, e.g. tcp://HOST:8786.")
]


def _with_progress(label: str, quiet: bool, fn):
    """``fn(progress)`` with a progress bar on a terminal (none with --quiet, --json or a pipe)."""
    from swarmfield.studies.progress import progress_for  # lazy

    bar = progress_for(label, quiet)
    try:
        return fn(bar)
    finally:
        if bar is not None:
            bar.stop()


def _study_report(label: str, quiet: bool, json_: bool, fn):
    """A study command's report: ``fn(progress)`` under a bar; with --json printed whole (returns None)."""
    from swarmfield.view.output import json_dumps  # lazy

    report = _with_progress(label, quiet or json_, fn)
    if json_:
        print(json_dumps(report.to_dict()))
        return None
    return report


def _study_folder(study: str, out: Path | None, kind: str) -> Path:
    """``--out``, or the study's name with ``-sweep``, ``-tune`` or ``-falsify``."""
    return out if out is not None else Path(f"{Path(study).stem}-{kind}")


@_command()
def sweep(
    study: Annotated[str, typer.Argument(help="A study file (docs/studies.md).")],
    out: OutStudy = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    force: Annotated[bool, typer.Option("--force", help="Start over in a folder that holds something else.")] = False,
    dashboard: Annotated[
        bool, typer.Option("--dashboard", help="Serve the local cluster's Dask dashboard (:8787).")
    ] = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run every run of a study to a Parquet dataset (resumes where it stopped)."""
    from swarmfield.studies.sweep import sweep as run_sweep  # lazy

    folder = _study_folder(study, out, "sweep")
    report = _with_progress(
        "sweep", quiet or json_, lambda bar: run_sweep(study, folder, workers, scheduler, force, dashboard, bar)
    )
    if json_:
        from swarmfield.view.output import json_dumps  # lazy

        print(json_dumps(report.to_dict()))
    else:
        rate = report.to_dict()["runs_per_s"]
        print(
            f"{report.total} runs: {report.skipped} already done, {report.ok} ok, {report.errors} failed now, "
            f"in {report.wall_s:.1f} s"
            + (f" ({rate:.1f} runs/s)" if rate and report.ok + report.errors else "")
            + f" on {report.executor}; dataset in {report.out}"
        )
    if report.errors:  # the dataset is written, rows and all, but not every run ran: not a success
        print(
            f"swarmfield: error: sweep: {report.errors} of {report.total} runs failed (their rows say status "
            f"error and why, in {report.out})",
            file=sys.stderr,
        )
        return 1
    return None


@_command()
def tune(
    study: Annotated[str, typer.Argument(help="A study file with a tune section (docs/studies.md).")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for the results (default: STUDY's name + -tune).")
    ] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    trials: Annotated[
        int | None, typer.Option("--trials", help="Trials in all (default: the file's tune.trials).")
    ] = None,
    storage: Annotated[
        str | None, typer.Option("--storage", help="An optuna storage URL (default: sqlite in --out).")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Start over in a folder that holds something else.")] = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Tune parameters for an objective under constraints with optuna (resumes from its storage)."""
    from swarmfield.studies.tune import tune as run_tune  # lazy

    folder = _study_folder(study, out, "tune")
    report = _with_progress(
        "tune", quiet or json_, lambda bar: run_tune(study, folder, workers, scheduler, trials, storage, force, bar)
    )
    if json_:
        from swarmfield.view.output import json_dumps  # lazy

        print(json_dumps(report.to_dict()))
    else:
        _print_tune(report)
    if report.best is None:  # nothing to use (a Pareto front has a best too): not a success
        why = "no trial completed" if report.complete == 0 else "no trial was feasible"
        print(
            f"swarmfield: error: tune: {why} ({report.complete} of {report.trials} complete, {report.feasible} "
            f"feasible); nothing written to best.yaml, the trials are kept in {report.out}",
            file=sys.stderr,
        )
        return 1
    return None


def _print_tune(report) -> None:
    """A tune's report for the terminal."""
    base = report.baseline
    print(f"{report.complete} of {report.trials} trials complete, {report.feasible} feasible ({report.wall_s:.1f} s)")
    if report.complete == 0 and report.first_failure:
        print(f"no trial completed: {one_line(report.first_failure, 300)}")
    if "values" in base:
        print(
            f"the study's own scenario: {_fmt(base['values'])}, constraints {'hold' if base['feasible'] else 'violated'}"
        )
    if report.best is None:
        print("no feasible trial yet: nothing written to best.yaml")
    else:
        b = report.best
        print(f"best feasible trial {b['number']}: {_fmt(b['values'])} with {_fmt(b['params'])}")
        print(f"wrote {Path(report.out) / 'best.yaml'}, trials.parquet and history.png to {report.out}")
    for t in report.pareto:
        print(f"  Pareto: trial {t['number']}: {_fmt(t['values'])} with {_fmt(t['params'])}")


@_command()
def falsify(
    study: Annotated[str, typer.Argument(help="A study file with a falsify section (docs/studies.md).")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for the results (default: STUDY's name + -falsify).")
    ] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    budget: Annotated[int | None, typer.Option("--budget", help="Runs for the search (default: the file's).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace a non-empty --out folder.")] = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Search for the worst start (and gains, errors, wind) by CMA-ES, beside random sampling."""
    from swarmfield.studies.falsify import falsify as run_falsify  # lazy

    folder = _study_folder(study, out, "falsify")
    report = _study_report(
        "falsify", quiet, json_, lambda bar: run_falsify(study, folder, workers, scheduler, budget, force, bar)
    )
    if report is None:
        return
    print(f"robustness: {report.robustness}; the study's own point: {_fmt(report.nominal_margin)}")
    for name, got in (("CMA-ES", report.cmaes), ("random sampling", report.random)):
        if got is None:
            continue
        if got["worst_margin"] is None:  # not one run measured: no claim either way
            why = got.get("first_failure") or "no robustness"
            print(f"{name}: all {got['evaluations']} runs failed ({why}); no verdict")
            continue
        found = "a violation found" if got["violation_found"] else "no violation found"
        failed = f", {got['failed']} failed" if got.get("failed") else ""
        own = " (the study's own point)" if got.get("worst_is_start") else ""
        print(f"{name}: worst margin {_fmt(got['worst_margin'])}{own} in {got['evaluations']} runs{failed}; {found}")
        if got.get("violations"):  # the search's own violating runs (a violating start is said above)
            inside, outside = got["violations_inside_assumptions"], got["violations_outside_assumptions"]
            print(
                f"  {got['violations']} violating runs: {inside} from a start inside the safety filter's stated "
                f"assumptions (a real break), {outside} from outside them"
            )
        start = got.get("worst_start")
        if start is not None:
            where = "inside" if start["inside_assumptions"] else "outside"
            why = "; ".join(start["outside_because"])
            print(f"  its start: {where} the safety filter's stated assumptions" + (f" ({why})" if why else ""))
    if report.counterexample:
        print(f"counterexample: {report.counterexample} (swarmfield run on it reproduces the margin)")


@_command()
def plot(
    folder: Annotated[Path, typer.Argument(help="A study's folder (from swarmfield sweep).")],
    x: Annotated[str, typer.Option("--x", help="The axis along x (a study axis's key).")],
    z: Annotated[str, typer.Option("--z", help="The metric drawn (a scalar key of run --json).")],
    y: Annotated[str | None, typer.Option("--y", help="A second axis: a heat map instead of a curve.")] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="The figure (.png, .svg, .pdf); default DIR/_plots/.")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an --out figure, or its .json or .html beside it, already there.")
    ] = False,
    json_: JsonOption = False,
) -> None:
    """Draw a metric of a study over one axis (a curve) or two (a heat map), with r_min over a radius axis."""

    from swarmfield.studies.maps import write_map  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    path, m = write_map(folder, x, z, y, out, force)
    if json_:
        print(json_dumps({"figure": str(path), **m.to_dict()}))
        return
    if m.dropped:
        print(f"left out {m.dropped} row{'s' * (m.dropped != 1)} whose axis value is not a finite number")
    if m.partial:
        shown = len(m.missing_points())
        print(
            f"partial dataset: {m.rows} of {m.runs} runs"
            + (f"; {shown} point{'s' * (shown != 1)} not run yet, marked x in the figure" if shown else "")
            + "; run the same sweep again to finish it"
        )
    if m.r_min is not None:
        partial = m.partial_r_min or {}

        def entry(k, v) -> str:
            n = partial.get(k, 0)
            mark = f" (partial: {n} {'radius' if n == 1 else 'radii'} not run yet)" if n else ""
            if not mark and k is None and m.partial:  # every radius has a row, not every row is there
                mark = " (from a partial dataset)"
            return (f"{k:g}: " if k is not None else "") + _fmt(v) + mark

        items = {**m.r_min, **{k: None for k in partial if k not in m.r_min}}
        shown = ", ".join(
            entry(k, v) if k in m.r_min else f"{k:g}: not run yet"
            for k, v in sorted(items.items(), key=lambda kv: -np.inf if kv[0] is None else kv[0])
        )
        print(f"r_min (m){'' if None in m.r_min else ' by ' + (m.y if m.x.endswith('ring.radius') else m.x)}: {shown}")
    print(f"wrote {path}")

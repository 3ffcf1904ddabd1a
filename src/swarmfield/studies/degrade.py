"""``swarmfield degrade``: one scenario across sensing noise, latency and message loss.

One factor at a time: for each law, the scenario is run at every level of
each factor with the others perfect (``sensing`` of :mod:`swarmfield.sensing.perception`),
plus once with perfect sensing (the shared baseline, level 0 of every
factor). Each run reports minimum distance, violating pairs, t_c, the
failsafe count and control effort. The runs are seeded by the scenario's
seed, so a row can be re-run by hand with ``swarmfield run`` and the
overrides the report prints.

Factors (units): ``position_noise`` (m) and ``velocity_noise`` (m/s), the
standard deviations (``noise: gaussian``) or half-widths (``noise: uniform``) of what
agents sense of their neighbours; ``latency`` (samples); ``loss`` (probability a frame is
lost).

With ``declare`` each level is also declared to the robust safety filter
(``sensing.bounds``, :mod:`swarmfield.safety.robust`): a position or velocity noise as its
bound, a latency of n samples as an age bound of n sample periods (older information makes
the agent brake); a loss level declares nothing (the filter's margin grows with the age of
what it holds). ``beyond`` multiplies the errors actually drawn, and the latency, by that
factor while the bounds stay as declared (a loss level as it is): what happens outside the
assumptions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from swarmfield.engine.progress import SILENT
from swarmfield.engine.run import simulate
from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import summary
from swarmfield.scenario.load import load_scenario, scenario_data
from swarmfield.scenario.overrides import as_set_option, set_option
from swarmfield.studies.compare import law_values
from swarmfield.studies.row_journal import RowJournal
from swarmfield.studies.rows import Row
from swarmfield.view.escape import csv_table, md_code, md_text
from swarmfield.view.html import study_report
from swarmfield.view.output import check_destination, keep_partial, locked_output, staged_directory
from swarmfield.view.plots import save
from swarmfield.view.study_figures import degrade_figure
from swarmfield.view.units import quantity

__all__ = ["FACTORS", "DEFAULT_LEVELS", "degrade", "report_page"]

#: What this study writes, first the file that marks a folder as its earlier output: such a
#: folder holding nothing else is replaced without --force (view.output.check_destination).
OWN = ("degrade.md", "degrade.csv", "report.html", "figures", "figures/*.png")

FACTORS = ("position_noise", "velocity_noise", "latency", "loss")
DEFAULT_LEVELS = {
    "position_noise": (0.05, 0.1, 0.2, 0.5),
    "velocity_noise": (0.1, 0.2, 0.5, 1.0),
    "latency": (1, 2, 5, 10),
    "loss": (0.1, 0.3, 0.5, 0.8),
}


def _check_levels(factor: str, levels) -> list[float]:
    out = []
    for v in levels:
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ScenarioError(f"--{factor.replace('_', '-')}", f"levels must be finite and >= 0, got {v!r}")
        if factor == "latency" and float(v) != int(v):
            raise ScenarioError("--latency", f"levels are whole numbers of samples, got {v!r}")
        if factor == "loss" and v >= 1:
            raise ScenarioError("--loss", f"levels must be below 1, got {v!r}")
        out.append(int(v) if factor == "latency" else float(v))
    return out


@locked_output("degrade")
def degrade(
    scenario: str,
    laws=None,
    levels: dict | None = None,
    base_overrides=(),
    timeout: float | None = None,
    out: str | Path = "degrade",
    log: Callable[[str], None] = lambda m: None,
    predict: bool = False,
    noise: str = "gaussian",
    declare: bool = False,
    beyond: float = 1.0,
    progress=SILENT,
    force: bool = False,
) -> list[Row]:
    """Run the sweep and write ``degrade.md``, ``degrade.csv``, ``figures/<metric>.png`` and
    ``report.html`` (the same tables, interactive figures) into ``out``.

    Parameters
    ----------
    scenario : a scenario file or built-in name.
    laws : law names as ``swarmfield compare`` takes them, any law in
        :data:`~swarmfield.registry.LAWS` (default: the scenario's own); the scenario's own law by
        its bare name keeps the scenario as it is, and a bare name of a law with potentials and no
        default family (``thesis``) keeps the scenario's potentials.
    levels : factor -> levels (default :data:`DEFAULT_LEVELS`; an empty
        tuple leaves a factor out).
    base_overrides : ``--set`` overrides applied to every run.
    timeout : the sensing failsafe's timeout, s (default: none).
    predict : agents dead-reckon their neighbours over the information's age (``sensing.predict``).
    noise : ``gaussian`` or ``uniform`` (``sensing.noise``).
    declare : declare each level to the robust filter as a bound (module docstring).
    beyond : the errors drawn are this many times the declared ones (>= 1; needs ``declare``).
    progress : a bar advanced by runs (:mod:`swarmfield.engine.progress`).
    force : replace ``out`` whole even where it holds files this study did not write.
    """
    check_destination(out, force, own=OWN)  # before the work, not after it

    levels = dict(DEFAULT_LEVELS if levels is None else levels)
    for f in levels:
        if f not in FACTORS:
            raise ScenarioError("--factor", f"unknown factor {f!r} (known: {', '.join(FACTORS)})")
    levels = {f: _check_levels(f, v) for f, v in levels.items()}
    base = load_scenario(scenario, list(base_overrides))  # validates the scenario and the overrides first
    laws = [base.controller.law] if laws is None else list(laws)
    if not laws:
        raise ScenarioError("--laws", "needs at least one name")
    has_obstacles = bool(base.obstacles)
    # a bare name of a law with potentials and no default family keeps the scenario's own (``thesis``)
    law_sets = {law: law_values(law, has_obstacles, own_law=base.controller.law) for law in laws}
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise ScenarioError("--timeout", f"must be a positive number of seconds, got {timeout!r}")
    if noise not in ("gaussian", "uniform"):
        raise ScenarioError("--noise", f"must be gaussian or uniform, got {noise!r}")
    if not (math.isfinite(beyond) and beyond >= 1):
        raise ScenarioError("--beyond", f"must be a number >= 1, got {beyond!r}")
    if beyond != 1 and not declare:
        raise ScenarioError("--beyond", "multiplies the declared bounds: give --declare too")
    period = base.controller.sample_period or base.dt

    runs = []
    for law in laws:
        runs.append((law, "none", 0.0, {}))
        for f, vals in levels.items():
            for v in vals:
                runs.append((law, f, v, {f: v}))
    planned = []  # every run's scenario, checked before the first runs (a bad level is refused up front)
    for law, factor, level, sensing in runs:
        spec = _drawn(sensing, beyond)
        declared = _declared(factor, level, period) if declare else {}
        if declared:
            spec["bounds"] = declared
        if timeout is not None:
            spec["timeout"] = timeout
        if predict:
            spec["predict"] = True
        if noise != "gaussian":
            spec["noise"] = noise
        values = {**law_sets[law], "sensing": spec}
        planned.append((law, factor, level, values, load_scenario(scenario, list(base_overrides), values)))
    rows = []
    progress.section(str(scenario), len(runs))
    journal = RowJournal(out)  # each finished row kept at once: a killed degrade (even -9) keeps them
    keys = [
        journal.key(
            {
                "kind": "degrade",
                "run": [law, factor, level],
                "overrides": list(base_overrides),
                "scenario": scenario_data(scn),
            }
        )
        for law, factor, level, _values, scn in planned
    ]
    earlier = sum(journal.get(k) is not None for k in keys)
    if earlier:
        log(f"resuming: {earlier} of {len(runs)} runs finished by an earlier degrade are taken from {journal.folder}")
    try:
        for key, (law, factor, level, values, scn) in zip(keys, planned):
            row = journal.get(key)
            if row is None:
                row = _run_one(law, factor, level, values, scn, base_overrides, log)
                journal.put(key, row)
            rows.append(row)
            progress.advance(1)
    except KeyboardInterrupt as exc:  # the finished runs are kept, marked partial

        def write(target, note):
            _write(target, force, scenario, rows, period, predict, noise, declare, beyond, levels, base, note)

        stop = keep_partial(exc, out, len(rows), len(runs), "runs", "all of them", "degrade.md", write)
        if rows:
            stop.resume += " (its finished runs are not run again)"
        raise stop from None
    _write(out, force, scenario, rows, period, predict, noise, declare, beyond, levels, base)
    journal.clear()  # the whole output holds every row now
    return rows


def _run_one(law, factor, level, values, scn, base_overrides, log) -> Row:
    """One run of the sweep, as its row."""
    t0 = time.perf_counter()
    s = summary(simulate(scn))
    wall = time.perf_counter() - t0
    row = Row.of_run(
        {"law": law, "factor": factor, "level": float(level)},
        s,
        wall_s=wall,
        overrides=" ".join(
            [
                *(set_option(o) for o in base_overrides),
                *(as_set_option(p, v) for p, v in values.items()),
            ]
        ),
    )
    log(
        f"{law:18s} {factor:15s} {level:<6g} d_min={_num(row.min_distance)} pairs={row.violating_pairs} "
        f"t_c={_num(row.convergence_time)} ({wall:.1f} s)"
    )
    return row


def _write(out, force, scenario, rows, period, predict, noise, declare, beyond, levels, base, note=None) -> None:
    """Every file of a degradation sweep (``note``: a partial one's first paragraph), all at once."""
    with staged_directory(out, force, own=OWN, partial=note is not None) as stage:
        markdown = _markdown(scenario, rows, period, predict, noise, declare, beyond)
        if note is not None:
            head, _, rest = markdown.partition("\n")
            markdown = f"{head}\n\n{note}\n{rest}"
        (stage / "degrade.md").write_text(markdown, encoding="utf-8")
        factors = [f for f in FACTORS if levels.get(f)]
        (stage / "report.html").write_text(report_page(scenario, markdown, rows, factors), encoding="utf-8")
        (stage / "degrade.csv").write_text(_csv(rows, complete=note is None), encoding="utf-8")
        (stage / "figures").mkdir()
        for metric in ("min_distance", "violating_pairs", "convergence_time"):
            save(_figure(rows, levels, metric, base.swarm.security_distance), stage / "figures" / f"{metric}.png")


def report_page(scenario: str, markdown: str, rows: list, factors: list) -> str:
    """``report.html``: ``degrade.md`` as HTML and the interactive figures of ``rows``."""
    figures = {m: degrade_figure(rows, factors, UNITS, m) for m in ("min_distance", "convergence_time")}
    return study_report(f"swarmfield degrade {scenario}", markdown, figures)


def _drawn(sensing: dict, beyond: float) -> dict:
    """The errors drawn: the level, times ``beyond`` (a latency rounded to whole samples); a loss,
    which declares nothing, as it is."""
    out = {f: v * beyond for f, v in sensing.items() if f != "loss"}
    if "latency" in out:
        out["latency"] = int(round(out["latency"]))
    return {**sensing, **out}


def _declared(factor: str, level: float, period: float) -> dict:
    """``sensing.bounds`` for one factor's level (module docstring)."""
    if factor == "position_noise":
        return {"position": level}
    if factor == "velocity_noise":
        return {"velocity": level}
    if factor == "latency":
        return {"latency": level * period}
    return {}


def _num(x, digits=3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


UNITS = {"position_noise": "m", "velocity_noise": "m/s", "latency": "samples", "loss": "probability"}


def _markdown(scenario, rows, period, predict=False, noise="gaussian", declare=False, beyond=1.0) -> str:
    said = f" Noise: {noise}."
    if declare:
        said += " Each level is declared to the robust filter as its bound (`sensing.bounds`)" + (
            f"; the errors drawn are {beyond:g} times the declared ones." if beyond != 1 else "."
        )
    lines = [
        f"# Degradation of {md_code(scenario)} under imperfect sensing",
        "",
        "Made by `swarmfield degrade`; every number was measured by that run. One factor at a time, the "
        f"others perfect; the controller is sampled every {period:g} s (a latency of n samples is "
        f"{period:g} n s). Level 0 (`none`) is perfect sensing. t_c: '-' if the swarm did not converge."
        + (" Agents dead-reckon their neighbours over the information's age (`sensing.predict`)." if predict else "")
        + said,
        "",
    ]
    for factor in ("none", *FACTORS):
        mine = [r for r in rows if r.factor == factor]
        if not mine:
            continue
        title = "perfect sensing" if factor == "none" else f"{factor} ({UNITS[factor]})"
        lines += [
            f"## {title}",
            "",
            "| law | level | min distance (m) | violating pairs | t_c (s) | liveness | jam time (agent-s) | "
            "failsafe agent-samples | effort (m/s) | wall (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in mine:
            lines.append(
                f"| {md_text(r.law)} | {r.level:g} | {_num(r.min_distance)} | {r.violating_pairs} | "
                f"{_num(r.convergence_time)} | {_num(r.liveness)} | {_num(r.jam_time, 1)} | "
                f"{r.failsafe_samples} | {_num(r.control_effort_mean, 2)} | "
                f"{r.wall_s:.1f} |"
            )
        lines.append("")
    return "\n".join(lines)


def _csv(rows, complete: bool = True) -> str:
    """One row per run; every row's last column, ``complete``, is false in an interrupted study's
    table (its rows are whole runs, not all of them), so that a reader of the CSV alone sees it."""
    fields = [*(list(rows[0].to_dict()) if rows else ["law", "factor", "level"]), "complete"]
    return csv_table(fields, [{**r.to_dict(), "complete": complete} for r in rows])


def metric_label(metric: str) -> str:
    """The y-axis label of a figure's metric, with its unit as the metric declares it."""
    name, unit = quantity(metric)
    return f"{name} ({unit or 'unit not known'})"


def _figure(rows, levels, metric, security=None):
    factors = [f for f in FACTORS if levels.get(f)]
    fig, axes = plt.subplots(1, max(len(factors), 1), figsize=(3.4 * max(len(factors), 1), 3.0), squeeze=False)
    laws = list(dict.fromkeys(r.law for r in rows))
    for ax, f in zip(axes[0], factors):
        for law in laws:
            base = [r for r in rows if r.law == law and r.factor == "none"]
            pts = base + [r for r in rows if r.law == law and r.factor == f]
            xs = [0.0 if r.factor == "none" else r.level for r in pts]
            ys = [np.nan if getattr(r, metric) is None else getattr(r, metric) for r in pts]
            ax.plot(xs, ys, "o-", label=law, ms=3)
        if metric == "min_distance":  # the security distance, and a scale that shows it
            c = float(np.min(security)) if security is not None else 1.0
            ax.axhline(c, color="r", ls="--", lw=1, label=f"security distance {c:g} m")
            ys_all = [getattr(r, metric) for r in rows if getattr(r, metric) is not None]
            ax.set_ylim(0.0, max([c, *ys_all]) * 1.15)
        ax.set_xlabel(f"{f} ({UNITS[f]})", fontsize=8)
        ax.set_ylabel(metric_label(metric), fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{metric_label(metric)} against each sensing error", fontsize=9)
    fig.tight_layout()
    return fig

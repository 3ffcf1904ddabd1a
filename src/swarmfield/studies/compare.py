"""``swarmfield compare``: a matrix of laws, with and without the safety filter, by scenarios.

Every cell is one run of a built-in scenario with the law (and filter)
swapped in by value (``load_scenario(name, values=...)``); the report prints
the same changes as ``--set`` options, so that a cell can be re-run by hand
with ``swarmfield run``. The columns are every registered metric's
(:func:`swarmfield.metrics.summary.study_columns`): t_c, minimum distance,
violations, infeasibility, control effort, time saturated, ...

Law names: any law in :data:`swarmfield.registry.LAWS`, plugins included. A law that declares
``potentials`` (:class:`swarmfield.laws.base.Law`) takes ``<law>:<family>`` with a registered
potential family (``thesis:sinusoidal``, Eq. 2.46 with that potential); a bare name selects its
``default_potential`` (``gradient_apf``: gradient), and one without a default (``thesis``) must
name a family. A law that cannot run here (``unavailable()``: ``orca_pyrvo`` without ``pyrvo``) is
skipped, and said so.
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
from swarmfield.registry import LAWS, POTENTIALS
from swarmfield.scenario.load import load_scenario
from swarmfield.scenario.overrides import as_set_option
from swarmfield.studies.row_journal import RowJournal
from swarmfield.studies.rows import Row
from swarmfield.view.escape import csv_table, md_code, md_text
from swarmfield.view.html import study_report
from swarmfield.view.output import check_destination, keep_partial, locked_output, staged_directory
from swarmfield.view.plots import save
from swarmfield.view.study_figures import compare_figure

__all__ = ["SCENARIOS", "DEFAULT_SCENARIOS", "DEFAULT_LAWS", "Row", "run_matrix", "compare", "law_values", "headline"]

#: What this study writes, first the file that marks a folder as its earlier output: such a
#: folder holding nothing else is replaced without --force (view.output.check_destination).
OWN = ("comparison.md", "comparison.csv", "report.html", "figures", "figures/*.png")

#: name -> (built-in scenario, its changes as path -> value, what it is)
SCENARIOS: dict[str, tuple[str, dict, str]] = {
    **{
        f"case1_r{r}": ("case1", {"swarm.formation.ring.radius": r}, f"thesis Case I at r = {r} m")
        for r in (5, 6, 7, 8)
    },
    "case2": ("case2", {}, "thesis Case II (target switch)"),
    **{
        f"obstacles_v{v}": (
            "obstacles",
            {"swarm.velocities": [[v, 0, 0], [-v, 0, 0]]},
            f"thesis obstacle case, head-on at {v} m/s",
        )
        for v in (5, 10, 15)
    },
    "head_on": ("head_on", {}, "two groups of 100 crossing head-on"),
    "lattices_90": ("lattices_90", {}, "two 10,000-agent lattices crossing at 90 degrees"),
    "dense_random": ("dense_random", {}, "200 agents from a dense random start"),
}

#: What ``compare`` runs when no scenario is named: the thesis's own cases (minutes on 2 cores).
#: The large ones (hundreds to 20,000 agents) run when named, or with ``--scenarios all``.
DEFAULT_SCENARIOS = tuple(name for name in SCENARIOS if name.startswith(("case", "obstacles")))

DEFAULT_LAWS = (
    "thesis:gradient",
    "thesis:gaussian",
    "thesis:sinusoidal",
    "gradient_apf",
    "olfati_saber",
    "reynolds",
    "orca",
)
SAFETY = ("none", "cbf")
#: Agents recorded for the figure of a large scenario (the metrics still see all of them).
FIGURE_AGENTS = 400


def _families() -> list[str]:
    return [f for f in POTENTIALS.names() if f != "none"]


def law_values(law: str, has_obstacles: bool, own_law: str | None = None) -> dict:
    """The scenario changes (path -> value) that select ``law`` (see the module docstring).

    ``own_law``: the law of the scenario the study changes (``degrade``): its own name, bare, keeps
    the scenario as it is, and a bare name of a ``potentials`` law without a ``default_potential``
    keeps the scenario's families instead of being refused (``compare``, whose scenarios are not
    the law's own)."""
    name, colon, family = law.partition(":")
    if name not in LAWS:
        known = ", ".join(f"{n}[:<family>]" if LAWS.get(n).potentials else n for n in LAWS.names())
        raise ScenarioError("--laws", f"unknown law {law!r} (known: {known})")
    if own_law == name and not colon:
        return {}
    cls = LAWS.get(name)
    if not cls.potentials:
        if colon:
            raise ScenarioError("--laws", f"{law!r}: {name} takes no potential family (give {name} alone)")
        return {"controller.law": name}
    family = family or cls.default_potential or ""
    if not family and own_law is not None:
        return {"controller.law": name}
    if family not in _families():
        raise ScenarioError("--laws", f"{law!r}: {name} needs a family, one of {', '.join(_families())}")
    out = {"controller.law": name, "controller.repulsive.type": family}
    if has_obstacles:
        out["controller.obstacle.type"] = family
    return out


def _unavailable(law: str) -> str | None:
    """Why ``law`` (as ``--laws`` names it) cannot run here, or None."""
    return LAWS.get(law.partition(":")[0]).unavailable()


def _cell(scenario: str, law: str, safety: str):
    """The scenario of one cell, and its changes to the built-in (path -> value)."""
    base, extra, _ = SCENARIOS[scenario]
    values = {**extra, **law_values(law, bool(load_scenario(base).obstacles)), "controller.safety": safety}
    return load_scenario(base, values=values), values


def _run_cell(scenario: str, law: str, safety: str):
    scn, values = _cell(scenario, law, safety)
    n = scn.n_agents
    if n > FIGURE_AGENTS * 5:
        step = n // FIGURE_AGENTS
        scn = scn.model_copy(update={"recording": scn.recording.model_copy(update={"agents": list(range(0, n, step))})})
    t0 = time.perf_counter()
    result = simulate(scn)
    wall = time.perf_counter() - t0
    row = Row.of_run(
        {"scenario": scenario, "law": law, "safety": safety, "agents": n},
        summary(result),
        wall_s=wall,
        overrides=" ".join(as_set_option(p, v) for p, v in values.items()),
    )
    return row, result


def run_matrix(
    laws, scenarios, safety=SAFETY, log: Callable[[str], None] = lambda m: None, progress=SILENT, into=None,
    journal=None,
):  # fmt: skip
    """Run every (scenario, law, safety) cell. Returns rows, trajectories for figures, skipped notes.

    ``into``: the three containers to fill (so that a caller keeps the cells finished before an
    interruption). ``journal``: a :class:`~swarmfield.studies.row_journal.RowJournal` each finished
    cell is kept in at once, and a cell it already holds is taken from (a killed compare's)."""

    rows, trajectories, skipped = into if into is not None else ([], {}, [])
    progress.section("every law, filter and scenario", len(scenarios) * len(laws) * len(safety))
    for scenario in scenarios:
        for law in laws:
            why = _unavailable(law)
            if why is not None:
                if scenario == scenarios[0]:
                    skipped.append(f"{law}: skipped, {why}")
                progress.advance(len(safety))
                continue
            for saf in safety:
                key = None if journal is None else _cell_key(journal, scenario, law, saf)
                row = None if key is None else journal.get(key)
                positions = None if row is None else journal.get_array(key)
                if row is None or positions is None:
                    row, result = _run_cell(scenario, law, saf)
                    positions = result.positions
                    if journal is not None:
                        journal.put(key, row, positions)
                    log(
                        f"{scenario:14s} {law:18s} {saf:5s} t_c={_num(row.convergence_time)} "
                        f"d_min={_num(row.min_distance)} pairs={row.violating_pairs} ({row.wall_s:.1f} s)"
                    )
                rows.append(row)
                trajectories[(scenario, law, saf)] = (positions, row)
                progress.advance(1)
    return rows, trajectories, skipped


def _cell_key(journal, scenario: str, law: str, safety: str) -> str:
    """The name of a cell's kept row: its identity and its scenario's definition (:data:`SCENARIOS`)."""
    return journal.key({"kind": "compare", "cell": [scenario, law, safety], "scenario": SCENARIOS[scenario]})


def _num(x, digits=3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def headline(rows: list[Row]) -> list[dict]:
    """One line per (law, safety): scenarios with violations, Case I r_min on the grid, total infeasibility."""
    out = []
    keys = list(dict.fromkeys((r.law, r.safety) for r in rows))
    for law, saf in keys:
        mine = [r for r in rows if r.law == law and r.safety == saf]
        case1 = sorted(
            (float(r.scenario.split("_r")[1]), r.violating_pairs > 0) for r in mine if r.scenario.startswith("case1_r")
        )
        r_min = None
        if case1 and not case1[-1][1]:
            bad = [i for i, (_, v) in enumerate(case1) if v]
            r_min = case1[0][0] if not bad else case1[bad[-1] + 1][0]
        unsafe = [r.scenario for r in mine if r.violating_pairs > 0 or r.obstacle_violation]
        out.append(
            {
                "law": law,
                "safety": saf,
                "scenarios": len(mine),
                "with_violations": len(unsafe),
                "case1_r_min_on_grid": r_min if case1 else None,
                "case1_grid": [r for r, _ in case1],
                "infeasible_samples": sum(r.infeasible_samples for r in mine),
                "unsafe": unsafe,
            }
        )
    return out


def _markdown(rows: list[Row], skipped: list[str]) -> str:
    lines = [
        "# Comparison of control laws",
        "",
        "Made by `swarmfield compare`; every number below was measured by that run. Violations: pairs "
        "that came closer than their security distance (obstacle: clearance broken). Infeasible: agent-samples "
        "at which the safety filter found itself outside its safe set (its fallback then acts: by default "
        "the `backup` form takes the least violating of braking and its blends, the pairwise forms brake). "
        "The filter runs with its defaults (`controller.cbf`: form backup, fallback least, 16 neighbours "
        "always guarded and every neighbour within reach). Effort: mean over agents of the integral of |u|/m; saturated: mean time "
        "with the bound active.",
        "",
    ]
    lines += [
        "## Headline",
        "",
        "| law | safety | scenarios with violations | Case I r_min on the grid (m) | infeasible agent-samples |",
        "|---|---|---|---|---|",
    ]
    for h in headline(rows):
        grid = h["case1_grid"]
        rmin = (
            "-"
            if not grid
            else (f"{h['case1_r_min_on_grid']:g}" if h["case1_r_min_on_grid"] is not None else f"> {max(grid):g}")
        )
        lines.append(
            f"| {md_text(h['law'])} | {md_text(h['safety'])} | {h['with_violations']} / {h['scenarios']} | {rmin} | "
            f"{h['infeasible_samples']} |"
        )
    lines += ["", *[f"- {s}" for s in skipped], ""] if skipped else [""]
    for scenario in dict.fromkeys(r.scenario for r in rows):
        base, extra, what = SCENARIOS[scenario]
        mine = [r for r in rows if r.scenario == scenario]
        lines += [
            f"## {md_text(scenario)}: {what}",
            "",
            f"Built-in {md_code(base)} {md_code(' '.join(as_set_option(p, v) for p, v in extra.items()))}; "
            f"{mine[0].agents} agents. ![trajectories](figures/{scenario}.png)",
            "",
            "| law | safety | t_c (s) | min distance (m) | violating pairs | first violation (s) | "
            "min obstacle distance (m) | infeasible (agent-samples / agents) | effort (m/s) | saturated (s) | "
            "wall (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in mine:
            obst = _num(r.min_obstacle_distance) + (" (broken)" if r.obstacle_violation else "")
            lines.append(
                f"| {md_text(r.law)} | {md_text(r.safety)} | {_num(r.convergence_time)} | {_num(r.min_distance)} | "
                f"{r.violating_pairs} | {_num(r.first_violation_time)} | {obst} | "
                f"{r.infeasible_samples} / {r.infeasible_agents} | {_num(r.control_effort_mean, 2)} | "
                f"{_num(r.saturated_time_mean)} | {r.wall_s:.1f} |"
            )
        lines.append("")
    return "\n".join(lines)


def _csv(rows: list[Row], complete: bool = True) -> str:
    """One row per run; every row's last column, ``complete``, is false in an interrupted study's
    table (its rows are whole runs, not all of them), so that a reader of the CSV alone sees it."""
    fields = [*(list(rows[0].to_dict()) if rows else ["scenario", "law", "safety", "agents"]), "complete"]
    return csv_table(fields, [{**r.to_dict(), "complete": complete} for r in rows])


def _figure(scenario: str, cells: dict, laws, safety):
    cols = [law for law in laws if any((scenario, law, s) in cells for s in safety)]
    fig, axes = plt.subplots(len(safety), len(cols), figsize=(3.2 * len(cols), 3.2 * len(safety)), squeeze=False)
    for a, saf in enumerate(safety):
        for b, law in enumerate(cols):
            ax = axes[a][b]
            if (scenario, law, saf) not in cells:
                ax.axis("off")
                continue
            x, row = cells[(scenario, law, saf)]
            n = x.shape[1]
            colors = plt.cm.viridis(np.linspace(0, 1, n))
            for i in range(n):
                ax.plot(x[:, i, 0], x[:, i, 1], lw=0.5 if n > 50 else 1.0, color=colors[i])
            ax.set_title(f"{law}, {saf}\n{row.violating_pairs} violating pairs", fontsize=8)
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=6)
            ax.set_xlabel("x (m)", fontsize=7)
            ax.set_ylabel("y (m)", fontsize=7)
    fig.suptitle(f"{scenario}: {SCENARIOS[scenario][2]}\npaths seen from above", fontsize=10)
    fig.tight_layout()
    return fig


@locked_output("compare")
def compare(
    laws=DEFAULT_LAWS,
    scenarios=DEFAULT_SCENARIOS,
    safety=SAFETY,
    out: str | Path = "comparison",
    log: Callable[[str], None] = lambda m: None,
    progress=SILENT,
    force: bool = False,
) -> list[Row]:
    """Run the matrix and write ``comparison.md``, ``comparison.csv``, ``figures/<scenario>.png`` and
    ``report.html`` (the same tables, and every run in one interactive figure) into ``out``.

    Nothing is written until every run has finished; then all files at once
    (:func:`swarmfield.view.output.staged_directory`). ``force``: replace ``out`` whole even
    where it holds files this study did not write.
    """
    check_destination(out, force, own=OWN)  # before the work, not after it
    laws, scenarios, safety = list(laws), list(scenarios), list(safety)
    for name, values, known in (
        ("--laws", laws, None),
        ("--scenarios", scenarios, SCENARIOS),
        ("--safety", safety, SAFETY),
    ):
        if not values:
            raise ScenarioError(name, "needs at least one name")
        if known is not None:
            for v in values:
                if v not in known:
                    raise ScenarioError(name, f"unknown name {v!r} (known: {', '.join(known)})")
    for law in laws:
        law_values(law, True)  # validates the name before anything runs
    missing = [_unavailable(law) for law in laws]
    if all(missing):  # nothing would run: refused, not an empty table
        raise ScenarioError("--laws", f"{', '.join(laws)}: cannot run here: {'; '.join(dict.fromkeys(missing))}")
    for law in (law for law, why in zip(laws, missing, strict=True) if why is None):
        for scenario in scenarios:  # a law that does not suit a scenario is refused before the first run
            for saf in safety:
                _cell(scenario, law, saf)
    rows, cells, skipped = [], {}, []
    journal = RowJournal(out)  # each finished cell kept at once: a killed compare (even -9) keeps them
    earlier = sum(
        journal.get(_cell_key(journal, sc, law, saf)) is not None for sc in scenarios for law in laws for saf in safety
    ) if len(journal) else 0  # fmt: skip
    if earlier:
        total = len(scenarios) * len(laws) * len(safety)
        log(f"resuming: {earlier} of {total} cells finished by an earlier compare are taken from {journal.folder}")
    try:
        run_matrix(laws, scenarios, safety, log, progress, into=(rows, cells, skipped), journal=journal)
    except KeyboardInterrupt as exc:  # the finished cells are kept, marked partial
        total = len(scenarios) * len(laws) * len(safety)

        def write(target, note):
            _write(target, force, rows, cells, skipped, scenarios, laws, safety, note)

        stop = keep_partial(exc, out, len(rows), total, "cells", "the whole matrix", "comparison.md", write)
        if rows:
            stop.resume += " (its finished cells are not run again)"
        raise stop from None
    _write(out, force, rows, cells, skipped, scenarios, laws, safety)
    journal.clear()  # the whole output holds every cell now
    return rows


def _write(out, force, rows, cells, skipped, scenarios, laws, safety, note: str | None = None) -> None:
    """Every file of a comparison (``note``: a partial one's first paragraph), all at once."""
    with staged_directory(out, force, own=OWN, partial=note is not None) as stage:
        markdown = _markdown(rows, skipped)
        if note is not None:
            head, _, rest = markdown.partition("\n")
            markdown = f"{head}\n\n{note}\n{rest}"
        (stage / "comparison.md").write_text(markdown, encoding="utf-8")
        page = study_report("swarmfield compare", markdown, {"runs": compare_figure(rows)})
        (stage / "report.html").write_text(page, encoding="utf-8")
        (stage / "comparison.csv").write_text(_csv(rows, complete=note is None), encoding="utf-8")
        (stage / "figures").mkdir()
        for scenario in scenarios:
            if any(k[0] == scenario for k in cells):
                save(_figure(scenario, cells, laws, safety), stage / "figures" / f"{scenario}.png")

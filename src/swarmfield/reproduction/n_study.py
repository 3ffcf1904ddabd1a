"""How the thesis's law scales with the number of agents (stated in Sec. 2.5.1, not reported there).

Ring swarms of N agents built as in Case I; part of ``swarmfield reproduce``.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from swarmfield.engine.run import simulate
from swarmfield.errors import ScenarioError
from swarmfield.reproduction.chapter2 import POTENTIAL_NAMES, Plan, case1_scenario, fmt
from swarmfield.studies.execute import run_here
from swarmfield.studies.plan import plan_over
from swarmfield.studies.rmin import RADIUS, parse_radii, r_min_from_curve
from swarmfield.view.plots import family_colour
from swarmfield.view.study_figures import start_spacing_radius

COUNT = "swarm.formation.ring.count"

__all__ = ["n_study", "n_study_section", "n_study_figure"]


def n_study(plan: Plan, log, progress=None) -> dict:
    """Case I rings of N agents for each potential: t_c and the minimum distance at 8 m, r_min on a grid.

    Two studies per potential (:func:`~swarmfield.studies.plan.plan_over`, run in this process):
    over N at 8 m, and over N x the radius grid for r_min (computed from each N's rows as ``rmin``
    computes it). A run that does not converge is run once more whole, for what the report says of it.
    """
    out: dict = {}
    grid = [float(r) for r in parse_radii(plan.n_radii)]
    counts = [int(n) for n in plan.n_values]
    for pot in POTENTIAL_NAMES:
        base = case1_scenario(pot)
        at8 = run_here(
            plan_over(base, {COUNT: counts}),
            metrics=("convergence_time", "min_distance", "security_violation", "run"),
            progress=progress,
        )
        over = run_here(
            plan_over(base, {COUNT: counts, RADIUS: grid}),
            metrics=("min_distance", "security_violation"),
            progress=progress,
        )
        rows = []
        for n, row in zip(counts, at8):
            if row["status"] != "ok":
                raise ScenarioError(COUNT, f"the run with N = {n} failed: {row['message']}")
            mine = [r for r in over if r[COUNT] == n]
            viol = np.array([bool(r["security_violation"]) for r in mine])
            entry = {
                "n": n,
                "t_c": row["convergence_time"],
                "min_distance": row["min_distance"],
                "violation": bool(row["security_violation"]),
                "r_min": r_min_from_curve(np.array([r[RADIUS] for r in mine]), viol),
                "duration": row["duration"],
            }
            if entry["t_c"] is None:  # what the report says of a run that never converged needs its end state
                res = simulate(case1_scenario(pot, {COUNT: n}))
                err = res.velocities[-1] - res.target_velocity[-1]
                entry["final_error"] = float(np.max(np.linalg.norm(err, axis=-1)))
                entry["final_saturated"] = int(res.saturated[-1].sum())
            rows.append(entry)
        log(f"  {pot}: done")
        out[pot] = rows
    return out


def n_study_section(md: list[str], study: dict, plan: Plan) -> None:
    """The report's section: the table, the runs that did not converge, the figure."""
    md += [
        "## How the three laws scale with the number of agents (stated in Sec. 2.5.1, not reported there)",
        "",
        "Ring swarms of N agents built as in Case I (radius 8 m for t_c and the minimum distance; r_min on",
        f"the grid {plan.n_radii} m). Everything else as Case I.",
        "",
        "| N | " + " | ".join(f"{p} t_c (s) | {p} min dist at 8 m (m) | {p} r_min (m)" for p in POTENTIAL_NAMES) + " |",
        "|---|" + "---|---|---|" * len(POTENTIAL_NAMES),
    ]
    for k, n in enumerate(plan.n_values):
        cells = []
        for pot in POTENTIAL_NAMES:
            row = study[pot][k]
            flag = " (violation)" if row["violation"] else ""
            cells += [fmt(row["t_c"], 3), fmt(row["min_distance"], 3) + flag, fmt(row["r_min"], 2)]
        md.append(f"| {n} | " + " | ".join(cells) + " |")
    gaps = [(pot, row) for pot in POTENTIAL_NAMES for row in study[pot] if row["t_c"] is None]
    if gaps:
        md += [
            "",
            "Where t_c is `none` the run did not converge (Eq. 2.42 never held to its end), and the figure has a gap:",
            "",
        ]
        for pot, row in gaps:
            md.append(
                f"- {pot}, N = {row['n']}: at the end of the run (t = {row['duration']:g} s) the largest |v_i - v*| is "
                f"{row['final_error']:.3g} m/s, with {row['final_saturated']} of {row['n']} agents at the bound and the"
                f" closest pair {fmt(row['min_distance'], 3)} m apart at its closest; the law has not brought every agent"
                " to v* within the run, so there is no convergence time to report (a longer run would say whether it does)."
            )
    md += ["", "![N study](n_study.png)", ""]


#: Marker and line style per family: where two families give the same values, both stay visible.
STYLES = {"gradient": ("o", "-"), "gaussian": ("s", "--"), "sinusoidal": ("^", ":")}


def n_study_figure(study: dict):
    """t_c and r_min against N, one line per potential (its colour the same as in every other
    figure of the report: :data:`~swarmfield.view.plots.FAMILY_COLOURS`)."""

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for k, (pot, rows) in enumerate(study.items()):
        n = [r["n"] for r in rows]
        marker, ls = STYLES.get(pot, ("o", "-"))
        style = {"color": family_colour(pot, k), "marker": marker, "ls": ls, "ms": 5, "mfc": "none", "label": pot}
        axes[0].plot(n, [np.nan if r["t_c"] is None else r["t_c"] for r in rows], **style)
        axes[1].plot(n, [np.nan if r["r_min"] is None else r["r_min"] for r in rows], **style)
    n_all = np.array([r["n"] for r in next(iter(study.values()))], dtype=float)
    # Neighbours on a ring of radius r are 2 r sin(pi/N) apart: the radius at
    # which the *start* is already at the security distance.
    axes[1].plot(n_all, start_spacing_radius(n_all), "k:", label="start spacing = c")
    axes[0].set_ylabel("t_c at r = 8 m (s)")
    axes[1].set_ylabel("r_min (m)")
    for ax in axes:
        ax.set_xlabel("N (agents)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

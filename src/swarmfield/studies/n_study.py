"""How the thesis's law scales with the number of agents (stated in Sec. 2.5.1, not reported there).

Ring swarms of N agents built as in Case I; part of ``swarmfield reproduce``.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from swarmfield.engine.run import simulate
from swarmfield.metrics.distances import min_distance, security_violation
from swarmfield.metrics.motion import convergence_time
from swarmfield.studies.chapter2 import POTENTIAL_NAMES, Plan, case1_scenario, fmt
from swarmfield.studies.rmin import parse_radii, rmin

__all__ = ["n_study", "n_study_section", "n_study_figure"]


def n_study(plan: Plan, log) -> dict:
    """Case I rings of N agents for each potential: t_c and the minimum distance at 8 m, r_min on a grid."""
    out: dict = {}
    grid = parse_radii(plan.n_radii)
    for pot in POTENTIAL_NAMES:
        rows = []
        for n in plan.n_values:
            scn = case1_scenario(pot, {"swarm.formation.ring.count": n})
            res = simulate(scn)
            cur = rmin(scn, grid)
            err = res.velocities[-1] - res.target_velocity[-1]
            rows.append(
                {
                    "n": n,
                    "duration": float(res.t[-1]),
                    "final_error": float(np.max(np.linalg.norm(err, axis=-1))),
                    "final_saturated": int(res.saturated[-1].sum()),
                    "t_c": convergence_time(res),
                    "min_distance": min_distance(res).distance,
                    "violation": security_violation(res).violated,
                    "r_min": cur.r_min,
                }
            )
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


def n_study_figure(study: dict):
    """t_c and r_min against N, one line per potential."""

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for pot, rows in study.items():
        n = [r["n"] for r in rows]
        axes[0].plot(n, [np.nan if r["t_c"] is None else r["t_c"] for r in rows], "o-", label=pot)
        axes[1].plot(n, [np.nan if r["r_min"] is None else r["r_min"] for r in rows], "o-", label=pot)
    n_all = np.array([r["n"] for r in next(iter(study.values()))], dtype=float)
    # Neighbours on a ring of radius r are 2 r sin(pi/N) apart: the radius at
    # which the *start* is already at the security distance.
    axes[1].plot(n_all, 1.0 / (2 * np.sin(np.pi / np.maximum(n_all, 2))), "k:", label="start spacing = c")
    axes[0].set_ylabel("t_c at r = 8 m (s)")
    axes[1].set_ylabel("r_min (m)")
    for ax in axes:
        ax.set_xlabel("N")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

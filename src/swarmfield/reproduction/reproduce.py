"""``swarmfield reproduce``: the thesis's Chapter 2 results, recomputed, in one report.

Every number in the report is computed by this run; the thesis's numbers
are quoted beside them, never used to choose a parameter. See
``docs/reproduction.md`` for what each section shows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from swarmfield.engine.progress import SILENT
from swarmfield.engine.run import simulate
from swarmfield.errors import Interrupted
from swarmfield.metrics.distances import (
    min_distance,
    min_obstacle_distance,
    obstacle_violation,
    security_violation,
)
from swarmfield.metrics.motion import convergence_time
from swarmfield.record.result import package_versions
from swarmfield.reproduction.chapter2 import (
    FULL,
    POTENTIAL_NAMES,
    QUICK,
    READINGS,
    THESIS_TABLE_2_1,
    THESIS_TEXT_2_5,
    Plan,
    case1_scenario,
    fmt,
    pair_label,
)
from swarmfield.reproduction.n_study import n_study, n_study_figure, n_study_section
from swarmfield.scenario.load import load_scenario
from swarmfield.studies.rmin import RminResult, parse_radii, r_min_from_curve, rmin
from swarmfield.view import plots, study_figures
from swarmfield.view.escape import md_text
from swarmfield.view.html import run_figure, study_report
from swarmfield.view.output import check_destination, locked_output, staged_directory

__all__ = ["reproduce"]

#: What the reproduction writes, first the file that marks a folder as its earlier output: such a
#: folder holding nothing else is replaced without --force (view.output.check_destination).
OWN = (
    "report.md",
    "report.html",
    "fig2_*.png",
    "rmin_case1.png",
    "case1_*_distances.png",
    "obstacles_distances.png",
    "n_study.png",
)


@locked_output("reproduce")
def reproduce(
    out: str | Path = "reproduction",
    quick: bool = False,
    log: Callable[[str], None] = print,
    progress=SILENT,
    force: bool = False,
) -> Path:
    """Run the whole reproduction and write ``report.md``, ``report.html`` and PNG figures into ``out``.

    Parameters
    ----------
    out : destination folder (created; its files are replaced only at the end).
    quick : coarser grids and fewer runs, for tests; the report says so.
    log : called with a line of progress per stage.
    progress : one bar per section, in runs (an r_min grid of R radii is R runs).
    force : replace ``out`` whole even where it holds files the reproduction did not write.

    Returns
    -------
    Path of ``report.md``.
    """
    check_destination(out, force, own=OWN)  # before the work, not after it
    plan = QUICK if quick else FULL
    started = time.perf_counter()
    with staged_directory(out, force, own=OWN) as stage:
        md: list[str] = []
        figs: dict[str, object] = {}
        done = {"kept": 0, "section": None}  # the report's lines of the sections finished, the one running

        def section(label: str, runs: int) -> None:
            done["kept"], done["section"] = len(md), label
            _stage(log, progress, label, runs)

        try:
            _header(md, plan, quick)

            run = _counted(progress)
            pots, grid = len(POTENTIAL_NAMES), len(parse_radii(plan.rmin_radii))
            section("Case I: three potentials", pots)
            case1 = {pot: run(case1_scenario(pot)) for pot in POTENTIAL_NAMES}
            section("Case I: r_min grids", pots * grid)
            curves = {pot: rmin(case1_scenario(pot), parse_radii(plan.rmin_radii), progress) for pot in POTENTIAL_NAMES}
            _section_case1(md, case1, curves, plan)
            figs["fig2_01_potentials"] = plots.potential_shapes()
            sin = case1["sinusoidal"]
            figs["fig2_02_initial"] = plots.initial_configuration(sin, "Case I: start (Fig. 2.2)")
            figs["fig2_03_trajectories"] = plots.trajectories(sin, "Case I, sinusoidal: trajectories (Fig. 2.3)")
            figs["fig2_04_distances"] = plots.relative_distances(
                sin, "Case I, sinusoidal: relative distances (Fig. 2.4)", every_pair=True
            )
            figs["fig2_05_velocities"] = plots.velocity_components(sin, "Case I, sinusoidal: velocities (Fig. 2.5)")
            figs["fig2_06_control"] = plots.control_effort(sin, "Case I, sinusoidal: control u_i/m_i (Fig. 2.6)")
            figs["fig2_07_potential"] = plots.lyapunov(sin, "Case I, sinusoidal: V_i(t) (Fig. 2.7)")
            figs["rmin_case1"] = plots.rmin_curve(
                curves, title="Case I: least distance against start radius", thesis=THESIS_TABLE_2_1
            )
            for pot in ("gradient", "gaussian"):
                figs[f"case1_{pot}_distances"] = plots.relative_distances(
                    case1[pot], f"Case I, {pot}: relative distances"
                )

            section("Case I: step-size convergence", pots * (len(plan.dts) + len(plan.euler_dts) + grid))
            euler_shift = _section_convergence(md, plan, curves, case1, run, progress)

            per = 1 + len(parse_radii(plan.readings_radii))
            section("Case I: other readings of the text", pots * len(READINGS) * per)
            readings = _section_readings(md, plan, case1, curves, run, progress)

            section("Case II", 1)
            case2 = run(load_scenario("case2"))
            _section_case2(md, case2)
            figs["fig2_08_case2_trajectories"] = plots.trajectories(case2, "Case II: trajectories (Fig. 2.8)")
            figs["fig2_09_case2_velocities"] = plots.velocity_components(case2, "Case II: velocities (Fig. 2.9)")
            figs["fig2_10_case2_control"] = plots.control_effort(case2, "Case II: control u_i/m_i (Fig. 2.10)")

            section("Obstacles", pots)
            obst = {
                pot: run(
                    load_scenario(
                        "obstacles", values={"controller.repulsive.type": pot, "controller.obstacle.type": pot}
                    )
                )
                for pot in POTENTIAL_NAMES
            }
            _section_obstacles(md, obst)
            figs["fig2_11_obstacles_initial"] = plots.initial_configuration(
                obst["sinusoidal"], "Obstacles: initial configuration (Fig. 2.11)"
            )
            figs["fig2_12_obstacles_trajectories"] = plots.trajectories(
                obst["sinusoidal"], "Obstacles, sinusoidal: trajectories (Fig. 2.12)"
            )
            figs["obstacles_distances"] = plots.relative_distances(
                obst["sinusoidal"], "Obstacles, sinusoidal: inter-agent distance"
            )

            counts, n_grid = len(plan.n_values), len(parse_radii(plan.n_radii))
            section(f"Ring swarms of N = {plan.n_values[0]}..{plan.n_values[-1]}", pots * counts * (1 + n_grid))
            study = n_study(plan, log, progress)
            n_study_section(md, study, plan)
            figs["n_study"] = n_study_figure(study)

            section("Discussion", 1)
            _discussion(md, case1, curves, study, readings, euler_shift, max(plan.euler_dts), run)
            md.append(
                f"\n---\nRun time: {time.perf_counter() - started:.0f} s. Versions: "
                + ", ".join(f"{k} {v}" for k, v in package_versions().items())
                + ".\n"
            )
            section("figures and report", len(figs) + 1)
            for name, fig in figs.items():
                plots.save(fig, stage / f"{name}.png")
                progress.advance(1)
            markdown = "\n".join(md)
            (stage / "report.md").write_text(markdown, encoding="utf-8")
            interactive = {
                "table_2_1_rmin": study_figures.rmin_figure(curves, THESIS_TABLE_2_1),
                "case1_sinusoidal": run_figure(sin, "Case I, sinusoidal (Figs. 2.3-2.7)"),
                "case2": run_figure(case2, "Case II (Figs. 2.8-2.10)"),
                "obstacles_sinusoidal": run_figure(obst["sinusoidal"], "Obstacles, sinusoidal (Figs. 2.11-2.12)"),
                "n_study": study_figures.n_study_figure(study),
            }
            page = study_report("swarmfield: reproduction of Chapter 2", markdown, interactive)
            (stage / "report.html").write_text(page, encoding="utf-8")
            progress.advance(1)

        except KeyboardInterrupt as exc:  # the sections finished are kept, marked partial
            stop = Interrupted(getattr(exc, "signum", 2), kept=str(out))
            _write_partial(stage, md[: done["kept"]], figs, done["section"])
            stop.resume = (
                f"the sections before {done['section']!r} are kept in {out} (report.md says partial); "
                "run the same command again for the whole report"
            )
            raise stop from None
    return Path(out) / "report.md"


def _write_partial(stage: Path, md: list[str], figs: dict, section: str | None) -> None:
    """What an interrupted reproduction finished: the report's complete sections and the figures made,
    with a note under the title; the folder marked to be kept (:func:`staged_directory`)."""
    for name, fig in figs.items():
        plots.save(fig, stage / f"{name}.png")
    note = (
        f"**Partial: interrupted during {md_text(str(section))}; the sections above it are complete.** "
        "Run the same command again for the whole report (it writes the whole one to its --out)."
    )
    lines = [*md[:1], "", note, *md[1:]] if md else ["# Reproduction (partial)", "", note]
    (stage / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (stage / ".partial").write_text("")


def _stage(log, progress, label: str, runs: int) -> None:
    """A section begins: its line in the log and its bar."""
    log(label)
    progress.section(label, runs)


def _counted(progress):
    """``simulate``, advancing ``progress`` by one run each time."""

    def run(scn):
        res = simulate(scn)
        progress.advance(1)
        return res

    return run


# --------------------------------------------------------------------- sections
def _header(md: list[str], plan: Plan, quick: bool) -> None:
    md += [
        "# Reproduction of Chapter 2: decentralized control by artificial potentials",
        "",
        "Made by `swarmfield reproduce`"
        + (" --quick (coarse grids: numbers are indicative only)" if quick else "")
        + ".",
        "Every number below was computed by this run. The thesis's values are quoted beside ours and were",
        "never used to choose a parameter. Integration: fixed-step RK4 with the control law re-evaluated at",
        "every stage (the closed loop in continuous time) unless a row says otherwise. Readings of the",
        "ambiguous places of the text follow the readings of docs/method.md (exact chain rule for dD/dt, Eq. 2.40",
        "saturation of the whole vector, k = 6 for the text's k_s, and the rest).",
        "",
        "Settings of Case I: N = 5 on a regular pentagon of radius 8 m, all at 10 m/s toward the centre,",
        "v* = (-5, -1, 0) m/s, c = 1 m, u_max/m = 10 m/s^2, k = 5, k_r = 1, p = 1, eps = 0.05 m^2/s^2,",
        "duration 5 s, dt = 1 ms. Agent numbers in the text are 1-based (agent 1 is at angle 72 degrees, as",
        "in Fig. 2.2); pairs in tables are 1-based too.",
        "",
    ]


def _section_case1(md, case1, curves: dict[str, RminResult], plan: Plan) -> None:
    md += [
        "## Case I (Sec. 2.5, Table 2.1)",
        "",
        "| potential | t_c ours (s) | t_c Table 2.1 (s) | t_c Sec. 2.5 text (s) | r_min ours (m) | r_min Table 2.1 (m) "
        "| min distance at r = 8 m (m) | pair | violation at r = 8 m | time saturated (mean) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for pot, res in case1.items():
        md_ = min_distance(res)
        sv = security_violation(res)
        md.append(
            f"| {pot} | {fmt(convergence_time(res), 3)} | {THESIS_TABLE_2_1[pot]['t_c']} | {THESIS_TEXT_2_5[pot]} "
            f"| {fmt(curves[pot].r_min, 2)} | {THESIS_TABLE_2_1[pot]['r_min']} | {fmt(md_.distance, 4)} "
            f"| {pair_label(md_.pair)} | {fmt(sv.violated)} | {res.saturated[:-1].mean():.3f} |"
        )
    md += [
        "",
        f"r_min is searched on the grid {plan.rmin_radii} m (start:stop:step) and is the smallest radius from",
        "which every larger grid radius is violation-free (reading R6, docs/method.md). The whole curve is in",
        "`rmin_case1.png`. Radii on the grid where a violation occurs, per potential:",
        "",
    ]
    for pot, cur in curves.items():
        bad = cur.radii[cur.violation]
        shown = ", ".join(f"{r:g}" for r in bad) if len(bad) else "none"
        md.append(f"- {pot}: {shown}")
    md += [
        "",
        "Figures: `fig2_01_potentials.png` (Fig. 2.1), `fig2_02_initial.png` (Fig. 2.2), and for the",
        "sinusoidal potential `fig2_03_trajectories.png` ... `fig2_07_potential.png` (Figs. 2.3-2.7);",
        "`case1_gradient_distances.png` and `case1_gaussian_distances.png` for the other two.",
        "",
        "![trajectories](fig2_03_trajectories.png)",
        "![distances](fig2_04_distances.png)",
        "![r_min](rmin_case1.png)",
        "",
    ]


def _section_convergence(md, plan: Plan, curves, case1, run=simulate, progress=None) -> dict:
    """The step-size tables; returns, per potential, how far Euler at the coarsest step moves t_c
    from RK4 at 1 ms (None where either does not converge)."""
    md += [
        "## Are these numbers converged in the step size?",
        "",
        "Case I at r = 8 m with RK4 at several steps, then explicit Euler (the thesis names no method and",
        "no step; a coarse Euler step is one plausible source of its numbers).",
        "",
        "| potential | integrator | dt (s) | t_c (s) | min distance (m) | violation |",
        "|---|---|---|---|---|---|",
    ]
    shifts: dict = {}
    coarse = max(plan.euler_dts)
    for pot in POTENTIAL_NAMES:
        rows = [("rk4", dt) for dt in plan.dts] + [("euler", dt) for dt in plan.euler_dts]
        for method, dt in rows:
            res = run(case1_scenario(pot, {"dt": dt, "integrator": method}))
            if (method, dt) == ("euler", coarse):
                t_e, t_r = convergence_time(res), convergence_time(case1[pot])
                shifts[pot] = None if t_e is None or t_r is None else t_e - t_r
            md_ = min_distance(res)
            md.append(
                f"| {pot} | {method} | {dt:g} | {fmt(convergence_time(res), 4)} | {fmt(md_.distance, 6)} "
                f"| {fmt(security_violation(res).violated)} |"
            )
    md += [
        "",
        f"r_min with RK4 at dt = 1 ms against dt = {plan.rmin_dt_check * 1e3:g} ms on the same grid:",
        "",
        "| potential | r_min, dt = 1 ms (m) | r_min, halved step (m) | largest change of min distance over the grid (m) |",
        "|---|---|---|---|",
    ]
    for pot in POTENTIAL_NAMES:
        fine = rmin(case1_scenario(pot, {"dt": plan.rmin_dt_check}), curves[pot].radii, progress)
        change = float(np.max(np.abs(fine.min_distance - curves[pot].min_distance)))
        md.append(f"| {pot} | {fmt(curves[pot].r_min, 2)} | {fmt(fine.r_min, 2)} | {change:.2e} |")
    md.append("")
    return shifts


def _section_readings(md, plan: Plan, case1, curves, run=simulate, progress=None) -> dict:
    md += [
        "## Other readings of the text: do they explain the difference?",
        "",
        "The thesis is ambiguous in two places that bear on Case I (readings R1 and R4, docs/method.md). Our results use",
        "the exact chain rule and Eq. 2.40; here each other reading is run alone, everything else unchanged, to",
        f"see how far it moves t_c, the minimum distance at r = 8 m and r_min (grid {plan.readings_radii} m;",
        "these runs use the compiled path too, which the tests hold to the numpy reference to 1e-12).",
        "",
        "| potential | reading | t_c (s) | min distance at r = 8 m (m) | violation | r_min (m) |",
        "|---|---|---|---|---|---|",
    ]
    grid = parse_radii(plan.readings_radii)
    found: dict = {}
    for pot in POTENTIAL_NAMES:
        ours = case1[pot]
        on_grid = np.isin(np.round(curves[pot].radii, 9), np.round(grid, 9))
        r_ours = r_min_from_curve(curves[pot].radii[on_grid], curves[pot].violation[on_grid])
        md.append(
            f"| {pot} | ours (exact, Eq. 2.40) | {fmt(convergence_time(ours), 3)} "
            f"| {fmt(min_distance(ours).distance, 4)} | {fmt(security_violation(ours).violated)} "
            f"| {fmt(r_ours, 2)} |"
        )
        for label, overrides in READINGS:
            res = run(case1_scenario(pot, overrides))
            cur = rmin(case1_scenario(pot, overrides), grid, progress)
            found[(pot, label)] = (convergence_time(res), cur.r_min)
            md.append(
                f"| {pot} | {label} | {fmt(convergence_time(res), 3)} | {fmt(min_distance(res).distance, 4)} "
                f"| {fmt(security_violation(res).violated)} | {fmt(cur.r_min, 2)} |"
            )
    md += [
        "",
        f"Table 2.1 for comparison: r_min = {THESIS_TABLE_2_1['gradient']['r_min']} / "
        f"{THESIS_TABLE_2_1['gaussian']['r_min']} / {THESIS_TABLE_2_1['sinusoidal']['r_min']} m.",
        "The readings study of docs/method.md (`python benchmarks/readings_study.py` in a clone) runs the other",
        "readings too: the convergence criterion, the integrator and step, a sampled controller and the collision",
        "accounting, and measures why r_min stays near 8 m under Eq. 2.40.",
        "",
    ]
    return found


def _section_case2(md, res) -> None:
    switch = np.flatnonzero(np.diff(res.target_index))
    t_switch = float(res.t[switch[0] + 1]) if len(switch) else None
    md_ = min_distance(res)
    md += [
        "## Case II (Sec. 2.6, Figs. 2.8-2.10)",
        "",
        "Sinusoidal potential; v1* = (-5, -1, 0) m/s, then v2* = (1, 1, 0) m/s from the first sample at which",
        "the swarm has converged to v1* (reading R8, docs/method.md). The thesis reports no numbers for this case.",
        "",
        "| switch to v2* at (s) | t_c to v2* (s) | min distance (m) | pair | violation |",
        "|---|---|---|---|---|",
        f"| {fmt(t_switch, 3)} | {fmt(convergence_time(res), 3)} | {fmt(md_.distance, 4)} | {pair_label(md_.pair)} "
        f"| {fmt(security_violation(res).violated)} |",
        "",
        "![case II](fig2_08_case2_trajectories.png)",
        "",
    ]


def _section_obstacles(md, results) -> None:
    md += [
        "## Obstacles (Sec. 2.7.1, Figs. 2.11-2.12)",
        "",
        "Two agents at (-7, 0) and (7, 0) flying head-on at 10 m/s, obstacles at (-1, 1) and (1, 1),",
        "v* = (0, 2, 0) m/s, k = 6, k_r = 4, k_o = 2, p = 1, s = 2, b = c = 1 m, u_max/m = 10 m/s^2.",
        "The thesis shows the sinusoidal run (Fig. 2.12) and states that no collision occurs.",
        "",
        "| potential (both terms) | t_c (s) | min inter-agent distance (m) | agent violation | min obstacle distance (m) | obstacle violation |",
        "|---|---|---|---|---|---|",
    ]
    for pot, res in results.items():
        md.append(
            f"| {pot} | {fmt(convergence_time(res), 3)} | {fmt(min_distance(res).distance, 4)} "
            f"| {fmt(security_violation(res).violated)} | {fmt(min_obstacle_distance(res), 4)} "
            f"| {fmt(obstacle_violation(res).violated)} |"
        )
    agent_hit = [p for p, r in results.items() if security_violation(r).violated]
    obstacle_hit = [p for p, r in results.items() if obstacle_violation(r).violated]
    closest = min(results, key=lambda p: min_distance(results[p]).distance)
    md += [
        "",
        'What these numbers say, against the thesis\'s "no collision occurs":',
        "",
        f"- Obstacle clearance: violated with {_listing(obstacle_hit)} of the three potentials"
        + (
            ". The obstacles stand 1 m from the straight head-on line (y = 0), exactly the clearance b = 1 m, so"
            " an agent that keeps its line touches the clearance; the obstacle term must push it out first."
            if obstacle_hit
            else "."
        ),
        f"- Between the agents: a security violation with {_listing(agent_hit)}; the closest approach is "
        f"{fmt(min_distance(results[closest]).distance, 4)} m ({closest}).",
        "- The thesis shows the sinusoidal run only (Fig. 2.12) and reports no distances, so we cannot tell whether"
        ' its run kept the clearance or whether its "collision" means contact (distance 0) rather than our'
        " criterion (closer than b or c, reading R6, docs/method.md). By our criterion the claim does not hold"
        + (" for any of the three potentials." if len(obstacle_hit) == len(results) else " for every potential."),
        "",
        "![obstacles](fig2_12_obstacles_trajectories.png)",
        "",
    ]


def _listing(names: list[str]) -> str:
    """``all``, ``none``, or the names, for a sentence."""
    if not names:
        return "none"
    if len(names) == len(POTENTIAL_NAMES):
        return "all"
    return " and ".join(names)


def _order(values: dict) -> str:
    items = sorted(values.items(), key=lambda kv: np.inf if kv[1] is None else kv[1])
    out = f"{items[0][0]} ({fmt(items[0][1], 2)})"
    for (_, prev), (name, val) in zip(items, items[1:]):
        out += (" = " if prev == val else " < ") + f"{name} ({fmt(val, 2)})"
    return out


def _nearest_thesis_value(ours: float | None, pot: str) -> str:
    if ours is None:
        return "not converged"
    table, text = THESIS_TABLE_2_1[pot]["t_c"], THESIS_TEXT_2_5[pot]
    which = "Table 2.1" if abs(ours - table) < abs(ours - text) else "the text of Sec. 2.5"
    return f"{ours:.3f} s, {ours - table:+.3f} s from Table 2.1 and {ours - text:+.3f} s from the text (nearer {which})"


def _readings_line(readings) -> str:
    per = "; ".join(
        f"{label.split(' (')[0]}: " + " / ".join(fmt(readings[(p, label)][1], 2) for p in POTENTIAL_NAMES) + " m"
        for label, _ in READINGS
    )
    above = all(
        (readings[(p, label)][1] or np.inf) > THESIS_TABLE_2_1[p]["r_min"]
        for p in POTENTIAL_NAMES
        for label, _ in READINGS
    )
    verdict = "none comes down to Table 2.1's values" if above else "some reach Table 2.1's values or go below"
    return f"- The other readings of the text (section above) give r_min = {per} (gradient / gaussian / sinusoidal): {verdict}."


def _discussion(md, case1, curves, study, readings, euler_shift, euler_dt, run=simulate) -> None:
    sin = case1["sinusoidal"]
    sv = security_violation(sin)
    base = run(case1_scenario("none"))
    md_sin = min_distance(sin)
    i, j = md_sin.pair
    d = np.linalg.norm(sin.positions[:, i] - sin.positions[:, j], axis=1)
    closing = (d[-1] - d[-101]) / (sin.t[-1] - sin.t[-101])
    grad_margin = min_distance(case1["gradient"]).distance - 1.0
    monotone = {pot: bool(np.all(np.diff(c.min_distance) >= 0)) for pot, c in curves.items()}
    md += [
        "## Discussion: where our numbers differ from the thesis, and why",
        "",
        "Measured in this run:",
        "",
    ]
    for pot in POTENTIAL_NAMES:
        md.append(
            f"- {pot}: t_c = {_nearest_thesis_value(convergence_time(case1[pot]), pot)}; "
            f"r_min = {fmt(curves[pot].r_min, 2)} m against {THESIS_TABLE_2_1[pot]['r_min']} m in Table 2.1."
        )
    md += [
        f"- Without repulsion (Q-guidance, Eq. 2.17) Case I at r = 8 m gives t_c = {fmt(convergence_time(base), 3)} s"
        f" and a minimum distance of {fmt(min_distance(base).distance, 4)} m (pair {pair_label(min_distance(base).pair)}).",
        f"- With the sinusoidal potential the closest pair is {pair_label(md_sin.pair)} (the thesis's critical pair in",
        f"  Fig. 2.4 is i_2-i_3), at {fmt(md_sin.distance, 4)} m"
        + (f", first inside the security distance at t = {fmt(sv.first_time, 3)} s" if sv.violated else "")
        + f"; at the end of the run the pair is still closing at {abs(closing):.2e} m/s.",
        f"- The gradient run at r = 8 m stays {grad_margin:.1e} m outside the security distance at its closest.",
        "- Minimum distance against start radius is "
        + ", ".join(f"{'monotone' if monotone[p] else 'not monotone'} for {p}" for p in POTENTIAL_NAMES)
        + " on this grid.",
        "",
        "Interpretation:",
        "",
        "- The law of Eq. 2.16 only scales the command along (v_i - v*) (reading R9, docs/method.md). While an agent",
        "  is saturated (the first phase of Case I; see the saturated fractions), the scale has no effect at all:",
        "  Eq. 2.40 keeps the direction and sets the length to u_max. After saturation ends, a positive V_r in",
        "  the denominator of Eq. 2.16 *lowers* the gain unless dV_r/dt is large and positive, so two agents",
        "  that are still closing re-align more slowly than without repulsion, and inside the security sphere",
        "  the exact dV_r/dt changes sign and lowers it further. This is how the gaussian and sinusoidal runs",
        "  can come closer than Q-guidance alone, as measured above.",
        "- The two sets of convergence times in the thesis disagree with each other (reading R5, docs/method.md). Our",
        "  values change by at most a few steps between dt = 2 ms and 0.25 ms (the step-size table), so the",
        "  differences are not integration error of ours. The thesis states neither its integrator, nor its",
        "  step, nor its run length, nor how it sampled t_c. Explicit Euler at "
        + f"{euler_dt * 1e3:g} ms (in the table) moves t_c from RK4 at 1 ms by "
        + ", ".join(
            f"{'n/a (not converged)' if euler_shift[p] is None else f'{euler_shift[p]:+.3f} s'} ({p})"
            for p in POTENTIAL_NAMES
        )
        + "; set these against each family's distance from Table 2.1 and from the text, listed above.",
        _readings_line(readings),
        "- Ordered by r_min, ours give "
        + _order({p: curves[p].r_min for p in POTENTIAL_NAMES})
        + " and Table 2.1 gives "
        + _order({p: THESIS_TABLE_2_1[p]["r_min"] for p in POTENTIAL_NAMES})
        + ".",
        "  We do not know the thesis's grid or its collision criterion (reading R6, docs/method.md); with ours, every",
        "  radius we call safe is safe for every larger radius of the grid as well.",
        "- The gradient potential's barrier is infinite but the command is bounded: where it works it holds",
        "  the pair at the sphere to within the margin above, and below r_min the saturated agents cross it.",
        "",
        "Nothing here was tuned: the scenarios are the built-ins `case1`, `case2` and `obstacles`",
        "(`swarmfield show NAME`), with only the potential type, radius, count, step or integrator changed",
        "where a table says so.",
    ]

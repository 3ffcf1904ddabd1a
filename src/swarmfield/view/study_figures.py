"""The interactive figures of the study reports (plotly), each built from the rows the study wrote.

Every point's hover names its run: the scenario, law, safety filter or sensing level, and the
``--set`` options that make ``swarmfield run`` give the same run. Every name and key drawn is
escaped for plotly's own markup (:func:`~swarmfield.view.escape.plot_text`): a figure shows it, never
follows it.
"""

from __future__ import annotations

import math

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from swarmfield.view.escape import plot_text
from swarmfield.view.plots import family_colour
from swarmfield.view.units import quantity_label

__all__ = ["rmin_figure", "n_study_figure", "start_spacing_radius", "compare_figure", "degrade_figure", "map_figure"]


def _num(x):
    return np.nan if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def rmin_figure(curves: dict, thesis: dict, security_distance: float = 1.0):
    """Minimum distance against start radius, one line per potential, with the security distance,
    our r_min (dotted) and the thesis's Table 2.1 r_min (dashed) of each potential."""
    fig = go.Figure()
    for k, (pot, res) in enumerate(curves.items()):
        colour = family_colour(pot, k)
        text = [
            f"{pot}, r = {r:g} m<br>d_min = {d:.4f} m<br>{'violation' if v else 'safe'}<br>"
            f"--set controller.repulsive.type={pot} --set swarm.formation.ring.radius={r:g}"
            for r, d, v in zip(res.radii, res.min_distance, res.violation)
        ]
        fig.add_trace(
            go.Scatter(
                x=res.radii,
                y=res.min_distance,
                mode="lines+markers",
                name=f"{pot} (r_min {res.r_min} m)",
                text=text,
                hovertemplate="%{text}<extra></extra>",
                line={"color": colour},
                marker={"size": 5},
            )
        )
        if res.r_min is not None:
            fig.add_vline(x=res.r_min, line_dash="dot", line_color=colour)
        if pot in thesis:
            fig.add_vline(x=thesis[pot]["r_min"], line_dash="dash", line_color=colour, opacity=0.6)
    fig.add_hline(y=security_distance, line_dash="dash", line_color="red")
    fig.update_layout(
        title="Case I: least pairwise distance against start radius (dotted: our r_min; dashed: Table 2.1's)",
        xaxis_title="start radius r (m)",
        yaxis_title="least pairwise distance (m)",
        height=480,
    )
    return fig


def start_spacing_radius(n) -> np.ndarray:
    """The ring radius (m) at which neighbours start 1 m apart (the security distance): 2 r sin(pi/N) = 1."""
    return 1.0 / (2 * np.sin(np.pi / np.maximum(np.asarray(n, dtype=float), 2)))


def n_study_figure(study: dict):
    """t_c (r = 8 m) and r_min against N, one line per potential: each family one colour in both
    panels, the colour of ``n_study.png`` (:data:`~swarmfield.view.plots.FAMILY_COLOURS`), and one
    legend entry that shows and hides it in both; the radius at which the start spacing is the
    security distance, dotted, as in ``n_study.png``."""
    fig = make_subplots(rows=1, cols=2, subplot_titles=("t_c at r = 8 m", "r_min"))
    dashes = {"gradient": "solid", "gaussian": "dash", "sinusoidal": "dot"}
    symbols = {"gradient": "circle-open", "gaussian": "square-open", "sinusoidal": "triangle-up-open"}
    for k, (pot, rows) in enumerate(study.items()):
        n = [r["n"] for r in rows]
        colour = family_colour(pot, k)
        for col, key, unit in ((1, "t_c", "s"), (2, "r_min", "m")):
            fig.add_trace(
                go.Scatter(
                    x=n,
                    y=[_num(r[key]) for r in rows],
                    mode="lines+markers",
                    name=pot,
                    legendgroup=pot,
                    showlegend=col == 1,
                    line={"color": colour, "dash": dashes.get(pot, "solid")},
                    marker={"color": colour, "symbol": symbols.get(pot, "circle-open"), "size": 8},
                    text=[f"{pot}, N = {r['n']}: {key} = {r[key]} {unit}" for r in rows],
                    hovertemplate="%{text}<extra></extra>",
                ),
                row=1,
                col=col,
            )
    if study:
        n_all = np.array([r["n"] for r in next(iter(study.values()))], dtype=float)
        fig.add_trace(
            go.Scatter(
                x=n_all,
                y=start_spacing_radius(n_all),
                mode="lines",
                name="start spacing = c",
                line={"color": "black", "dash": "dot"},
                hovertemplate="N = %{x}: neighbours start 1 m apart at r = %{y:.3f} m<extra></extra>",
            ),
            row=1,
            col=2,
        )
    fig.update_xaxes(title_text="N (agents)", dtick=1 if study and len(n_all) <= 20 else None)
    fig.update_yaxes(title_text="t_c at r = 8 m (s)", row=1, col=1)
    fig.update_yaxes(title_text="r_min (m)", row=1, col=2)
    fig.update_layout(height=420, title="Ring swarms of N agents")
    return fig


def _hover(row, keys) -> str:
    d = row.to_dict()
    parts = [f"{k}: {plot_text(d[k])}" for k in keys if k in d]
    parts += [f"d_min {_fmt(d.get('min_distance'))} m", f"t_c {_fmt(d.get('convergence_time'))} s"]
    parts.append(f"violating pairs {d.get('violating_pairs')}")
    if d.get("overrides"):
        parts.append(plot_text(d["overrides"]))
    return "<br>".join(parts)


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.4g}"


def compare_figure(rows: list):
    """Each run's least pairwise distance (x) and convergence time (y), one trace per law and
    filter; a run that never converged is drawn at the top edge, hollow."""
    fig = go.Figure()
    top = max([r.convergence_time for r in rows if r.convergence_time is not None] + [1.0]) * 1.1
    for law, saf in dict.fromkeys((r.law, r.safety) for r in rows):
        mine = [r for r in rows if r.law == law and r.safety == saf]
        fig.add_trace(
            go.Scatter(
                x=[_num(r.min_distance) for r in mine],
                y=[top if r.convergence_time is None else r.convergence_time for r in mine],
                mode="markers",
                name=plot_text(f"{law}, {saf}"),
                marker={
                    "size": 9,
                    "symbol": ["circle-open" if r.convergence_time is None else "circle" for r in mine],
                },
                text=[_hover(r, ("scenario", "law", "safety", "agents")) for r in mine],
                hovertemplate="%{text}<extra></extra>",
            )
        )
    fig.add_vline(x=1.0, line_dash="dash", line_color="red")
    fig.update_xaxes(type="log", title_text="least pairwise distance (m; red: the security distance, 1 m)")
    fig.update_yaxes(title_text="convergence time t_c (s; hollow at the top: never converged)")
    fig.update_layout(height=520, title="Every run of the comparison")
    return fig


def degrade_figure(rows: list, factors: list, units: dict, metric: str = "min_distance"):
    """``metric`` against each sensing factor's level (one panel each), one line per law; the
    level-0 point is the perfect-sensing run."""
    factors = factors or ["none"]
    fig = make_subplots(rows=1, cols=len(factors), subplot_titles=[plot_text(f) for f in factors])
    laws = list(dict.fromkeys(r.law for r in rows))
    for col, f in enumerate(factors, start=1):
        for k, law in enumerate(laws):
            pts = [r for r in rows if r.law == law and r.factor == "none"]
            pts += [r for r in rows if r.law == law and r.factor == f]
            fig.add_trace(
                go.Scatter(
                    x=[0.0 if r.factor == "none" else r.level for r in pts],
                    y=[_num(getattr(r, metric)) for r in pts],
                    mode="lines+markers",
                    name=plot_text(law),
                    legendgroup=plot_text(law),
                    showlegend=col == 1,
                    line={"color": f"hsl({(k * 67) % 360}, 65%, 45%)"},
                    text=[_hover(r, ("law", "factor", "level")) for r in pts],
                    hovertemplate="%{text}<extra></extra>",
                ),
                row=1,
                col=col,
            )
        fig.update_xaxes(title_text=plot_text(f"{f} ({units.get(f, '')})"), row=1, col=col)
    fig.update_yaxes(title_text=metric.replace("_", " ") + (" (m)" if "distance" in metric else ""), row=1, col=1)
    if metric == "min_distance":
        fig.add_hline(y=1.0, line_dash="dash", line_color="red")
    fig.update_layout(height=420, title=f"{metric.replace('_', ' ')} against each sensing error")
    return fig


def map_figure(m, title: str = ""):
    """A study map (:class:`~swarmfield.studies.maps.StudyMap`): the curve with its min-max band and
    the security line, or the heat map with r_min; hover gives each point's axes, value and rows."""
    fig = go.Figure()
    x, y, z = plot_text(m.x), plot_text(m.y or ""), plot_text(m.z)
    # each axis its quantity and unit, then its key (plot_text first: the key is a user's text)
    several = bool((np.asarray(m.counts) > 1).any())

    def label(key, **kw) -> str:
        return plot_text(quantity_label(key, **kw)).replace("\n", "<br>")

    axis_x = label(m.x, scale="log" if m.x_log else "")
    axis_y = label(m.y, scale="log" if m.y_log else "") if m.y else ""
    axis_z = label(m.z, mean=several)
    clean = lambda a: [None if v is None or not np.isfinite(v) else float(v) for v in np.ravel(a)]  # noqa: E731
    if m.y is None:
        text = [f"{x} = {a:g}<br>{z} = {_fmt(v)}<br>{int(c)} rows" for a, v, c in zip(m.xs, m.values, m.counts)]
        if (m.counts > 1).any():
            fig.add_trace(
                go.Scatter(x=m.xs, y=clean(m.high), mode="lines", line={"width": 0}, showlegend=False, hoverinfo="skip")
            )
            fig.add_trace(
                go.Scatter(
                    x=m.xs,
                    y=clean(m.low),
                    mode="lines",
                    line={"width": 0},
                    fill="tonexty",
                    name="min-max",
                    hoverinfo="skip",
                )
            )
        fig.add_trace(
            go.Scatter(
                x=m.xs,
                y=clean(m.values),
                mode="lines+markers",
                name=z,
                text=text,
                hovertemplate="%{text}<extra></extra>",
            )
        )
        if m.line is not None:
            fig.add_hline(y=m.line, line_dash="dash", line_color="crimson")
        if m.r_min and m.r_min.get(None) is not None:
            fig.add_vline(x=m.r_min[None], line_dash="dot", annotation_text=f"r_min = {m.r_min[None]:g}")
        fig.update_layout(xaxis_title=axis_x, yaxis_title=axis_z)
    else:
        values = np.asarray(m.values, dtype=float)
        text = [
            [
                f"{x} = {a:g}<br>{y} = {b:g}<br>{z} = {_fmt(values[j, i])}<br>{int(m.counts[j, i])} rows"
                for i, a in enumerate(m.xs)
            ]
            for j, b in enumerate(m.ys)
        ]
        fig.add_trace(
            go.Heatmap(
                x=m.xs,
                y=m.ys,
                z=np.where(np.isfinite(values), values, None).tolist(),
                text=text,
                hovertemplate="%{text}<extra></extra>",
                colorbar={"title": {"text": axis_z}},
            )
        )
        if m.r_min:
            keys = sorted(k for k in m.r_min if m.r_min[k] is not None)
            vals = [m.r_min[k] for k in keys]
            xs, ys = (vals, keys) if m.x.endswith("ring.radius") else (keys, vals)
            fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines+markers", name="r_min", line={"color": "white"}))
        fig.update_layout(xaxis_title=axis_x, yaxis_title=axis_y)
        if m.y_log:
            fig.update_yaxes(type="log")
    if m.x_log:
        fig.update_xaxes(type="log")
    fig.update_layout(title=plot_text(title) if title else z, height=520)
    return fig

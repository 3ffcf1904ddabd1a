"""Interactive HTML reports: one self-contained file each, plotly and its JavaScript embedded.

A run's ``report.html`` (:func:`run_report`) holds the 3-D trajectories with a
time slider and a play button, and beside them the least nearest-neighbour
distance, the velocity error and V_i(t), with a cursor at the slider's time in
each (one figure: the slider moves them together; the time axes zoom
together); then the metrics table, with the values of ``metrics.json``
exactly, and the scenario. The study reports (``reproduce``, ``compare``,
``degrade``) are their Markdown rendered as HTML, the same tables with the
same numbers, and their figures as interactive plotly figures whose hover
shows each run's parameters (:func:`study_report`).

The files open offline in any browser: nothing is fetched.
"""

from __future__ import annotations

import json
import re

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio
from plotly.subplots import make_subplots

from swarmfield.metrics.summary import split_per_agent
from swarmfield.registry import LAWS
from swarmfield.scenario.load import scenario_to_yaml
from swarmfield.scenario.targets import target_velocities
from swarmfield.view.escape import html_text, local_target, plot_text
from swarmfield.view.plots import nearest_distance_band

__all__ = ["run_report", "run_figure", "study_report", "markdown_to_html", "page", "FRAMES", "AGENTS_SHOWN"]

#: Frames of the slider at most (the record is sampled evenly; the last sample is always one).
FRAMES = 120
#: Agents drawn in the 3-D view at most (evenly chosen; the metrics are over all of them).
AGENTS_SHOWN = 300
#: Points per time curve at most (a curve of the least distance keeps each block's least).
POINTS = 1500
#: Points of all the 3-D paths together at most (each path sampled evenly, its ends kept).
PATH_POINTS = 60_000
#: Tick labels on the longest axis of the 3-D view; a shorter axis gets as many in proportion.
SCENE_TICKS = 7
#: Significant digits of a number in the metrics table (the exact value is the cell's ``data-value``).
DIGITS = 4

_STYLE = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 1.5em auto; max-width: 1400px;
       padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
code { background: #f3f3f3; padding: 0 0.2em; }
.note { color: #555; font-size: 0.9em; }
"""


def page(title: str, body: str) -> str:
    """A whole HTML document around ``body``."""
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1'><title>{html_text(title)}</title>"
        f"<style>{_STYLE}</style></head><body>\n{body}\n</body></html>\n"
    )


class _Figures:
    """plotly figures as HTML divs; the first carries plotly's JavaScript (once per page)."""

    def __init__(self):
        self.first = True

    def div(self, fig, div_id: str) -> str:
        out = pio.to_html(
            fig,
            include_plotlyjs=self.first,
            full_html=False,
            div_id=div_id,
            auto_play=False,
            config={"displaylogo": False, "responsive": True},
        )
        self.first = False
        return out


def _every(S: int, most: int) -> np.ndarray:
    """Indices of at most ``most`` samples of S, evenly spaced, the last included."""
    if S <= most:
        return np.arange(S)
    return np.unique(np.r_[np.linspace(0, S - 1, most).round().astype(int), S - 1])


def _block_min(y: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The least of ``y`` over each block between consecutive indices (a thinned curve keeps its dips)."""
    edges = np.r_[0, (idx[1:] + idx[:-1]) // 2 + 1, len(y)]
    return np.array([np.min(y[a:b]) if b > a else np.nan for a, b in zip(edges[:-1], edges[1:])])


def _time_series(result):
    """(t, least nearest-neighbour distance, max |v_i - v*_i|, V or None) of a record."""
    t = result.t
    dmin = nearest_distance_band(result)[:, 0] if result.positions.shape[1] >= 2 else np.full(len(t), np.nan)
    err = None
    if result.velocities is not None:
        e = result.velocities - target_velocities(result)
        err = np.sqrt(np.nanmax(np.einsum("snk,snk->sn", e, e), axis=1))
    V = None
    if result.V is not None and np.isfinite(result.V).any():
        V = result.V
    return t, dmin, err, V


def _scene(x: np.ndarray, obstacles: np.ndarray) -> dict:
    """The 3-D scene's axes: the data's box, padded, each side at least a fifth of the longest
    (a planar swarm is not drawn as a sheet of zero thickness)."""
    pts = np.concatenate([x.reshape(-1, 3), obstacles.reshape(-1, 3)])
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = (pts.min(axis=0), pts.max(axis=0)) if len(pts) else (np.zeros(3), np.ones(3))
    span = np.maximum(hi - lo, 0.2 * max(float(np.max(hi - lo)), 1.0))
    mid = (lo + hi) / 2
    lo, hi = mid - 0.55 * span, mid + 0.55 * span
    ratio = span / span.max()
    scene = {"aspectmode": "manual", "aspectratio": dict(zip("xyz", ratio.tolist()))}
    for k, a in enumerate("xyz"):
        # ticks in proportion to the axis's drawn length: a short axis (a flat swarm's z) at plotly's
        # default count prints its labels on top of each other
        scene[f"{a}axis"] = {
            "title": {"text": f"{a} (m)"},
            "range": [float(lo[k]), float(hi[k])],
            "nticks": int(max(2, round(SCENE_TICKS * ratio[k]))),
        }
    return scene


def _planar(x: np.ndarray, obstacles: np.ndarray) -> bool:
    """Whether every agent and obstacle stays in one plane z = const (to 1e-9 m): then the view is 2-D."""
    z = np.concatenate([x[..., 2].ravel(), obstacles[:, 2]])
    z = z[np.isfinite(z)]
    return bool(len(z) == 0 or np.ptp(z) <= 1e-9)


def _plane(x: np.ndarray, obstacles: np.ndarray) -> tuple[dict, dict]:
    """The 2-D view's x and y axes: the data's box, padded, in metres, one metre as long on both."""
    pts = np.concatenate([x.reshape(-1, 3), obstacles.reshape(-1, 3)])[:, :2]
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = (pts.min(axis=0), pts.max(axis=0)) if len(pts) else (np.zeros(2), np.ones(2))
    span = np.maximum(hi - lo, 0.5 * max(float(np.max(hi - lo)), 1.0))
    mid = (lo + hi) / 2
    lo, hi = mid - 0.55 * span, mid + 0.55 * span
    xaxis = {"title": {"text": "x (m)"}, "range": [float(lo[0]), float(hi[0])], "constrain": "domain"}
    yaxis = {"title": {"text": "y (m)"}, "range": [float(lo[1]), float(hi[1])], "scaleanchor": "x", "scaleratio": 1}
    return xaxis, yaxis


def _log_dtick(values) -> str | int:
    """plotly's log-axis tick step for ``values``: 1, 2 and 5 of each decade over at most two decades,
    else every decade or every few (its default labels each digit of a short range, on top of each other)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    decades = float(np.log10(np.maximum(v.max(), 1e-12) / np.maximum(v.min(), 1e-12))) if len(v) else 0.0
    return "D2" if decades <= 2 else int(np.ceil(decades / 6))


def _view_axes(x: np.ndarray, obstacles: np.ndarray, flat: bool) -> dict:
    """The layout of the trajectory view: the 3-D scene, or the 2-D view's axes (the first subplot's)."""
    if not flat:
        return {"scene": _scene(x, obstacles)}
    xaxis, yaxis = _plane(x, obstacles)
    return {"xaxis": xaxis, "yaxis": yaxis}


def run_figure(result, title: str = ""):
    """The run's plotly figure: 3-D trajectories with a slider and play button, and the time plots
    (least nearest-neighbour distance with the least c_i, max_i |v_i - v*_i|, V_i(t) where the law
    has it) with a cursor each that the slider moves."""
    x = result.positions
    S, n = x.shape[:2]
    shown = _every(n, AGENTS_SHOWN)
    labels = [int(a) + 1 for a in (result.agents if result.agents is not None else np.arange(n))]
    t, dmin, err, V = _time_series(result)
    obstacles = np.asarray(result.obstacles).reshape(-1, 3)
    flat = _planar(x, obstacles)  # a swarm in one plane is drawn in it: a 3-D box would be mostly empty
    trace = go.Scatter if flat else go.Scatter3d

    def xyz(a: np.ndarray) -> dict:
        return {"x": a[..., 0], "y": a[..., 1]} if flat else {"x": a[..., 0], "y": a[..., 1], "z": a[..., 2]}

    rows = 3 if V is not None else 2
    fig = make_subplots(
        rows=rows,
        cols=2,
        column_widths=[0.55, 0.45],
        specs=[[{"type": "xy" if flat else "scene", "rowspan": rows}, {"type": "xy"}]]
        + [[None, {"type": "xy"}]] * (rows - 1),
        shared_xaxes=True,
        vertical_spacing=0.06,
        horizontal_spacing=0.08,
        subplot_titles=(
            f"trajectories in the plane z = {float(np.nanmin(x[..., 2])):g} m" if flat else "3-D trajectories",
            "least distance to the nearest neighbour",
            "velocity error max_i |v_i - v*_i|",
            *(("V_i(t)",) if V is not None else ()),
        ),
    )
    # trace 0: every shown agent's path, one trace (NaN between agents), at most PATH_POINTS in all
    along = _every(S, max(50, PATH_POINTS // len(shown)))
    paths = np.concatenate([np.vstack([x[along, i], np.full((1, 3), np.nan)]) for i in shown])
    fig.add_trace(
        trace(
            **xyz(paths),
            mode="lines",
            line={"width": 2, "color": "#9ab"},
            name="paths",
            hoverinfo="skip",
        ),
        row=1,
        col=1,
    )
    frames_at = _every(S, FRAMES)
    c = np.asarray(result.security_distance, dtype=float)
    hover = [f"agent {labels[i]}" for i in shown]

    def markers(s: int) -> dict:
        return xyz(x[s, shown])

    # trace 1: the agents at the slider's time
    fig.add_trace(
        trace(
            **markers(0),
            mode="markers",
            marker={"size": 7 if flat else 4, "color": "#d62728"},
            name="agents",
            text=hover,
            hovertemplate="%{text}<br>x %{x:.3f} m<br>y %{y:.3f} m"
            + ("" if flat else "<br>z %{z:.3f} m")
            + "<extra></extra>",
        ),
        row=1,
        col=1,
    )
    curves = [(dmin, "least distance (m)", "m"), (err, "max |v - v*| (m/s)", "m/s")]
    k = _every(S, POINTS)
    for r, (y, label, unit) in enumerate(curves, start=1):
        shown_y = np.full(len(k), np.nan) if y is None else (_block_min(y, k) if r == 1 else y[k])
        fig.add_trace(
            go.Scatter(
                x=t[k], y=shown_y, mode="lines", name=label, hovertemplate=f"t %{{x:.3f}} s<br>%{{y:.4g}} {unit}"
            ),
            row=r,
            col=2,
        )
        fig.update_yaxes(title_text=label, row=r, col=2)
    fig.add_hline(y=float(np.min(c)), line_dash="dash", line_color="red", row=1, col=2)
    fig.add_annotation(  # on the distance plot (row 1, col 2), whatever the trajectory view is
        text=f"least c_i = {np.min(c):g} m",
        xref="x domain",
        yref="y",
        x=1,
        y=float(np.min(c)),
        showarrow=False,
        yanchor="bottom",
        xanchor="right",
        font={"color": "red", "size": 10},
        row=1,
        col=2,
    )
    if V is not None:
        for i in shown[:12]:
            fig.add_trace(
                go.Scatter(
                    x=t[k],
                    y=np.maximum(V[k, i], 1e-12),
                    mode="lines",
                    name=f"V, agent {labels[i]}",
                    line={"width": 1},
                    showlegend=False,
                    hovertemplate=f"agent {labels[i]}<br>t %{{x:.3f}} s<br>V %{{y:.3g}} m²/s²",
                ),
                row=3,
                col=2,
            )
        fig.update_yaxes(
            type="log",
            title_text="V_i (m²/s²)",
            dtick=_log_dtick(V[k][:, shown[:12]]),
            exponentformat="power",
            row=3,
            col=2,
        )
    fig.update_xaxes(title_text="t (s)", row=rows, col=2)
    # the cursors: one vertical line per time plot, moved by the frames
    cursor_traces = []
    for r, y in enumerate([dmin, err, *([V[:, shown[:12]]] if V is not None else [])], start=1):
        finite = np.asarray(y, dtype=float)[np.isfinite(np.asarray(y, dtype=float))] if y is not None else np.array([])
        lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
        if r == 3:
            lo = max(lo, 1e-12)
        if r == 1:
            lo, hi = min(lo, float(np.min(c))), max(hi, float(np.min(c)))
        fig.add_trace(
            go.Scatter(
                x=[t[0], t[0]],
                y=[lo, hi],
                mode="lines",
                line={"color": "black", "width": 1},
                name="time",
                showlegend=False,
                hoverinfo="skip",
            ),
            row=r,
            col=2,
        )
        cursor_traces.append(len(fig.data) - 1)
    if len(obstacles):
        fig.add_trace(
            trace(
                **xyz(obstacles),
                mode="markers",
                marker={"size": 9 if flat else 6, "color": "black", "symbol": "square"},
                name="obstacles",
            ),
            row=1,
            col=1,
        )
    frames = []
    for s in frames_at:
        data = [trace(**markers(s))]
        data += [go.Scatter(x=[t[s], t[s]]) for _ in cursor_traces]
        frames.append(go.Frame(name=f"{t[s]:.4g}", data=data, traces=[1, *cursor_traces]))
    fig.frames = frames
    step_args = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    fig.update_layout(
        title={"text": plot_text(title), "x": 0.5} if title else None,
        height=640,
        margin={"l": 10, "r": 10, "t": 60, "b": 40},
        legend={"orientation": "h", "y": -0.08},
        showlegend=False,
        **_view_axes(x, obstacles, flat),
        updatemenus=[
            {
                "type": "buttons",
                "x": 0.0,
                "y": -0.02,
                "xanchor": "left",
                "showactive": False,
                "buttons": [
                    {
                        "label": "Play",
                        "method": "animate",
                        "args": [None, {**step_args, "frame": {"duration": 60, "redraw": True}, "fromcurrent": True}],
                    },
                    {"label": "Pause", "method": "animate", "args": [[None], step_args]},
                ],
            }
        ],
        sliders=[
            {
                "active": 0,
                "x": 0.08,
                "len": 0.45,
                "y": -0.02,
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "steps": [{"label": f.name, "method": "animate", "args": [[f.name], step_args]} for f in frames],
            }
        ],
    )
    return fig


def _shown(value) -> str:
    """A metric's value for a reader: a float to :data:`DIGITS` significant digits (``2.155``, not
    ``2.1550000000000002``), lists item by item, everything else as metrics.json writes it."""
    if value is None:
        return "none"
    if isinstance(value, float):
        return f"{value:.{DIGITS}g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_shown(v) for v in value) + "]"
    return json.dumps(value, allow_nan=False)


def _cell(value) -> str:
    """A metric's value (:func:`_shown`), numbers right-aligned; ``data-value`` holds it exactly,
    as metrics.json writes it (JSON), and so does the hover title."""
    exact = html_text(json.dumps(value, allow_nan=False))
    cls = " class='num'" if isinstance(value, (int, float)) and not isinstance(value, bool) else ""
    return f"<td{cls} data-value='{exact}' title='{exact}'>{html_text(_shown(value))}</td>"


def metrics_table(values: dict) -> str:
    """``<table id='metrics'>``: one row per key of ``metrics.json`` (its scalars and short lists)."""
    scalars, per_agent = split_per_agent(values)
    rows = "".join(f"<tr><th>{html_text(k)}</th>{_cell(v)}</tr>" for k, v in scalars.items())
    note = f"<p class='note'>Per-agent values ({', '.join(per_agent)}) are in agents.parquet.</p>" if per_agent else ""
    return f"<table id='metrics'><tr><th>metric</th><th>value</th></tr>{rows}</table>{note}"


def law_line(scn) -> str:
    """The law and, for a law that reads them, its potentials, in words: ``law thesis, repulsive
    sinusoidal (p = 1, gain 4)``."""
    ctl = scn.controller
    parts = [f"law {ctl.law}"]
    reads = LAWS.get(ctl.law).potentials  # a law that reads no potential is not described by one
    for what, spec in (("repulsive", ctl.repulsive), ("obstacle", ctl.obstacle)):
        if reads and spec is not None:
            parts.append(f"{what} {spec.type} (p = {spec.p}, gain {spec.gain:g})")
    if ctl.safety != "none":
        parts.append(f"safety {ctl.safety}")
    return ", ".join(parts)


def report_title(scn, overrides=()) -> str:
    """A run report's title: the scenario's name, and what ``--set`` changed in it (``PATH=VALUE``,
    as given), so that a run with another law or potential is not titled as the scenario's own."""
    changed = [str(o).strip() for o in overrides if str(o).strip()]
    return scn.name + (f" with {', '.join(changed)}" if changed else "")


def run_report(result, metrics: dict, scn, overrides=()) -> str:
    """The HTML of a run's ``report.html``. ``result``: its record (None when too large to draw);
    ``overrides``: the ``--set`` options the scenario was loaded with (:func:`report_title`)."""
    figs = _Figures()
    title = report_title(scn, overrides)
    parts = [
        f"<h1 id='title'>{html_text(title)}</h1>",
        f"<p id='law'>{html_text(law_line(scn))}"
        + (f" (changed by --set: {html_text(', '.join(map(str, overrides)))})" if overrides else "")
        + "</p>",
        f"<p>{html_text(scn.description or '')}</p>",
        f"<p class='note'>{scn.n_agents:,} agents, {scn.duration:g} s, dt = {scn.dt:g} s, seed {scn.seed}.</p>",
    ]
    if result is not None and result.positions is not None and len(result.t) >= 1:
        n = result.positions.shape[1]
        recorded = "every agent" if result.agents is None else f"the {n} recorded agents"
        parts.append(
            f"<p class='note'>Drawn: {recorded}"
            + (f" ({AGENTS_SHOWN} of them in 3-D)" if n > AGENTS_SHOWN else "")
            + "; the distance plot is over the agents drawn, the metrics below over the whole run.</p>"
        )
        parts.append(figs.div(run_figure(result), "run"))
    else:
        parts.append("<p class='note'>The record is too large to draw here: metrics only.</p>")
    parts += ["<h2>Metrics</h2>", metrics_table(metrics), "<h2>Scenario</h2>"]
    parts.append(f"<pre id='scenario'>{html_text(scenario_to_yaml(scn))}</pre>")
    return page(f"swarmfield: {title}", "\n".join(parts))


# ------------------------------------------------------------------ study reports

_TABLE_ROW = re.compile(r"^\s*\|.*\|\s*$")


#: The inline Markdown our reports write, leftmost first: a backslash escape, a code span,
#: strong text, an image, a link.
_INLINE = re.compile(
    r"\\(?P<esc>[!-/:-@\[-`{-~])"
    r"|`(?P<code>[^`]+)`"
    r"|\*\*(?P<strong>.+?)\*\*"
    r"|!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)\)"
    r"|\[(?P<label>[^\]]+)\]\((?P<href>[^)\s]+)\)"
)


def _inline(text: str) -> str:
    """One line of Markdown as HTML. Everything else is text (escaped); a link or an image whose
    target is not one of the report's own files (:func:`~swarmfield.view.escape.local_target`)
    stays text too."""
    out, at = [], 0
    for m in _INLINE.finditer(text):
        out.append(html_text(text[at : m.start()]))
        at = m.end()
        if m["esc"] is not None:
            out.append(html_text(m["esc"]))
        elif m["code"] is not None:
            out.append(f"<code>{html_text(m['code'])}</code>")
        elif m["strong"] is not None:
            out.append(f"<strong>{_inline(m['strong'])}</strong>")
        elif m["src"] is not None and local_target(m["src"]):
            out.append(f"<img alt='{html_text(m['alt'])}' src='{html_text(m['src'])}' style='max-width:100%'>")
        elif m["href"] is not None and local_target(m["href"]):
            out.append(f"<a href='{html_text(m['href'])}'>{_inline(m['label'])}</a>")
        else:
            out.append(html_text(m.group(0)))
    out.append(html_text(text[at:]))
    return "".join(out)


def _cells(line: str) -> list[str]:
    """A table row's cells: split at each ``|`` that is not backslash-escaped."""
    inner = line.strip()
    inner = inner[1:] if inner.startswith("|") else inner
    inner = inner[:-1] if inner.endswith("|") and not inner.endswith("\\|") else inner
    return [c.strip() for c in re.split(r"(?<!\\)\|", inner)]


def markdown_to_html(md: str) -> str:
    """The Markdown our reports write (headings, paragraphs, lists, tables, code blocks, rules) as HTML."""
    out: list[str] = []
    lines = md.splitlines()
    i = 0
    para: list[str] = []

    def flush():
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            out.append("<pre>" + html_text("\n".join(lines[i + 1 : j])) + "</pre>")
            i = j + 1
            continue
        if _TABLE_ROW.match(line) and i + 1 < len(lines) and re.match(r"^\s*\|[\s:|-]+\|\s*$", lines[i + 1]):
            flush()
            head = _cells(line)
            body = []
            i += 2
            while i < len(lines) and _TABLE_ROW.match(lines[i]):
                body.append(_cells(lines[i]))
                i += 1
            rows = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body)
            out.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr>" + rows + "</table>")
            continue
        m = re.match(r"^(#{1,6})\s+(.*)", line)
        if m:
            flush()
            level = len(m.group(1))
            out.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
        elif re.match(r"^\s*[-*]\s+", line):
            flush()
            items = []
            while i < len(lines) and re.match(r"^\s*[-*]\s+", lines[i]):
                items.append(re.sub(r"^\s*[-*]\s+", "", lines[i]))
                i += 1
                while i < len(lines) and lines[i].startswith("  ") and lines[i].strip():
                    items[-1] += " " + lines[i].strip()
                    i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in items) + "</ul>")
            continue
        elif line.strip() in ("---", "***"):
            flush()
            out.append("<hr>")
        elif not line.strip():
            flush()
        else:
            para.append(line.strip())
        i += 1
    flush()
    return "\n".join(out)


def study_report(title: str, markdown: str, figures: dict) -> str:
    """A study's ``report.html``: its Markdown as HTML, then its interactive figures (name -> plotly figure).

    Images the Markdown links (its PNG figures) stay links to the files beside it.
    """
    figs = _Figures()
    parts = [markdown_to_html(markdown)]
    if figures:
        parts.append("<h2>Interactive figures</h2>")
        for name, fig in figures.items():
            parts.append(figs.div(fig, re.sub(r"[^A-Za-z0-9_-]", "_", name)))
    return page(title, "\n".join(parts))

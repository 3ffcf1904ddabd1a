"""``swarmfield plot``: a metric of a study's dataset as a curve over one axis or a heat map over two.

Rows with status ``error`` are left out (and counted in the title). Where several rows fall on
one point (other axes, repetitions) the curve is their mean with the min-max band, and the map
their mean; the title says so. A distance metric gets the security-distance line or contour
(c for ``min_distance`` and ``swept_min_distance``, 0 for the margins). Over a start-radius axis
(a key ending in ``ring.radius``) the r_min curve is drawn, computed as ``rmin`` computes it
(:func:`~swarmfield.studies.rmin.r_min_from_curve`: the smallest grid radius from which every
larger one is free of violations, over ``security_violation``), one value per value of the other axis.

A dataset still being written, or whose sweep was stopped, holds fewer rows than the study plans
(``runs`` in ``_study.json``). The map is then drawn over the study's planned grid: the points that
have no row yet are marked (an x, "not run yet"), the title says how many rows of how many, and an
r_min over a radius axis with radii not run yet is flagged partial (:attr:`StudyMap.partial_r_min`).
"""

from __future__ import annotations

import copy
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import scalar_types
from swarmfield.scenario.load import load_scenario
from swarmfield.scenario.overrides import value_at
from swarmfield.studies.axes import axis_values
from swarmfield.studies.dataset import (
    STUDY_FILE,
    fragments,
    read_rows,
    read_study_file,
    record_plan,
    schema,
    value_kind,
    verify_fragments,
)
from swarmfield.studies.rmin import r_min_from_curve
from swarmfield.studies.spec import Axis
from swarmfield.view.escape import md_text
from swarmfield.view.html import study_report
from swarmfield.view.output import file_stem, new_file_beside
from swarmfield.view.plots import plain_text, save
from swarmfield.view.study_figures import map_figure
from swarmfield.view.units import is_geometric, quantity, quantity_label

__all__ = ["StudyMap", "study_map", "draw_map", "map_page", "DISTANCE_LINES"]

#: Metrics drawn with the security line: metric -> what the line is at (a key of the swarm or 0).
DISTANCE_LINES = {
    "min_distance": "security_distance",
    "swept_min_distance": "security_distance",
    "min_obstacle_distance": "obstacle_clearance",
    "security_margin": 0.0,
    "obstacle_margin": 0.0,
}


@dataclass
class StudyMap:
    """A metric over one or two axes of a study: the grid, the values, and the r_min curve."""

    x: str
    y: str | None
    z: str
    xs: np.ndarray
    ys: np.ndarray | None
    values: np.ndarray  # (X,) or (Y, X): the mean over the rows at each point, NaN where none
    low: np.ndarray
    high: np.ndarray
    counts: np.ndarray
    errors: int
    line: float | None
    r_min: dict | None  # other-axis value (or None) -> r_min (or None when the largest radius is unsafe)
    rows: int = 0  # rows in the dataset (ok and failed)
    runs: int | None = None  # runs the study plans (None: not recorded)
    missing: np.ndarray | None = None  # like values: True at a planned point with no row yet
    partial_r_min: dict | None = None  # other-axis value -> radii of its curve not run yet (only those with some)
    dropped: int = 0  # ok rows left out: an axis value that is not a finite number (None, NaN, inf)
    x_log: bool = False  # the axis's values are log-spaced (a ``log`` axis, or geometric): drawn on a log scale
    y_log: bool = False

    @property
    def no_value(self) -> np.ndarray:
        """Like values: True at a point whose rows all have no value of the metric (None: for
        ``convergence_time``, none of them converged)."""
        gone = np.zeros(np.shape(self.values), bool) if self.missing is None else self.missing
        return (np.asarray(self.counts) > 0) & ~np.isfinite(np.asarray(self.values, dtype=float)) & ~gone

    @property
    def partial(self) -> bool:
        """Whether the dataset holds fewer rows than the study plans."""
        return self.runs is not None and self.rows < self.runs

    def missing_points(self) -> list:
        """The planned points with no row yet: x values, or [x, y] pairs."""
        if self.missing is None:
            return []
        if self.y is None:
            return [float(self.xs[i]) for i in np.flatnonzero(self.missing)]
        return [[float(self.xs[i]), float(self.ys[j])] for j, i in zip(*np.nonzero(self.missing))]

    def to_dict(self) -> dict:
        def clean(a):
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(a)]

        return {
            "x": self.x,
            "y": self.y,
            "z": self.z,
            "xs": [float(v) for v in self.xs],
            "ys": None if self.ys is None else [float(v) for v in self.ys],
            "values": clean(self.values),
            "errors": self.errors,
            "line": self.line,
            "r_min": None if self.r_min is None else [[k, v] for k, v in self.r_min.items()],
            "rows": self.rows,
            "runs": self.runs,
            "partial": self.partial,
            "missing": self.missing_points(),
            "partial_r_min": None if not self.partial_r_min else [[k, v] for k, v in self.partial_r_min.items()],
            "dropped": self.dropped,
            "log_axes": [k for k, on in ((self.x, self.x_log), (self.y, self.y_log)) if on],
            "no_value": int(self.no_value.sum()),
        }


def _number(column: list, option: str, name: str) -> np.ndarray:
    try:
        return np.array([np.nan if v is None else float(v) for v in column], dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(
            option, f"{name!r} is not a column of numbers (plot draws numeric axes and metrics)"
        ) from None


def _lenient(value) -> float:
    """An axis value as a number, NaN where it is none: an axis may mix numbers with other values
    (``{values: [5, abc, -1]}``, stored as JSON text), and only its numbers have a place on a plot."""
    if value is None:
        return np.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return np.nan


def _not_number(value) -> bool:
    try:
        float(value)
    except (TypeError, ValueError):
        return True
    return False


def _axis_numbers(column: list, option: str, name: str) -> np.ndarray:
    """An axis column as numbers (NaN where a value is none); one line when none is a number."""
    got = np.array([_lenient(v) for v in column], dtype=np.float64)
    if column and all(v is None or _not_number(v) for v in column):  # NaN is a number: left out, counted
        raise ScenarioError(
            option, f"{name!r} has no numeric value (plot draws numeric axes and metrics; its values are not numbers)"
        )
    return got


def _line_at(z: str, base: dict) -> float | None:
    """Where the metric's security line is: 0 for a margin, c or b (the largest, per agent) of the
    study's base scenario for a distance, None for any other metric."""
    what = DISTANCE_LINES.get(z)
    if what is None or isinstance(what, float):
        return what
    value = value_at(load_scenario(copy.deepcopy(base)), f"swarm.{what}")
    return float(max(value)) if isinstance(value, list) else float(value)


def _planned(info: dict, keys: list[str]) -> list[tuple] | None:
    """The points of ``keys`` (one axis or two) the study plans, as value tuples; None when the
    record does not say (then only the rows' own points are drawn)."""
    try:
        study = info["study"]
        values = {}
        for key in keys:
            got = axis_values(key, Axis.model_validate(study["axes"][key]), int(study.get("seed", 0)))
            values[key] = [float(v) for v in got]
        if len(keys) == 1:
            return [(v,) for v in values[keys[0]]]
        zipped = any(set(keys) <= set(group) for group in study.get("zip", []))
        a, b = (values[k] for k in keys)
        return list(zip(a, b)) if zipped else [(u, w) for u in a for w in b]
    except Exception:  # noqa: BLE001 - a record of an older version, or a non-numeric axis: no plan to draw
        return None


def study_map(folder: str | Path, x: str, z: str, y: str | None = None) -> StudyMap:
    """Read the dataset in ``folder`` and reduce metric ``z`` over axis ``x`` (and ``y``)."""
    folder = Path(folder)
    info = read_study_file(folder, "DIR")
    if info is None:
        raise ScenarioError("DIR", f"{folder} holds no study (no _study.json); run swarmfield sweep first")
    axes = info.get("axes", [])
    for opt, key in (("--x", x), ("--y", y)):
        if key is not None and key not in axes:
            raise ScenarioError(opt, f"{key!r} is not an axis of this study (axes: {', '.join(axes) or 'none'})")
    if x == y:
        raise ScenarioError("--y", "must be another axis than --x")
    if z not in scalar_types():
        raise ScenarioError("--z", f"unknown metric {z!r} (scalar metrics: {', '.join(scalar_types())})")
    plan = record_plan(info, folder, "DIR")  # a record that does not describe its own study is refused
    expected = None
    if plan is not None:  # every row a run of this study, once, with its axis values
        verify_fragments(folder, plan, "DIR")
        expected = schema({k: value_kind([p.params[k] for p in plan.points]) for k in plan.axis_keys})
    try:
        table = read_rows(folder, "DIR", expected)
    except FileNotFoundError:
        raise ScenarioError("DIR", f"{folder} holds no rows yet") from None
    radius = x if x.endswith("ring.radius") else y if (y is not None and y.endswith("ring.radius")) else None
    _check_columns(folder, table.column_names, x, y, z, radius)
    rows = table.to_pylist()
    ok = [r for r in rows if r["status"] == "ok"]
    errors = len(rows) - len(ok)
    if not ok:
        raise ScenarioError("DIR", f"every run of {folder} failed: nothing to draw")
    keys = [x] if y is None else [x, y]
    # an axis value that is no finite number (a null, or an edited fragment's NaN or inf) has no
    # place on an axis: its rows are left out, and counted, rather than drawn at infinity
    options = dict(zip(keys, ("--x", "--y")))
    for k in keys:  # an axis none of whose values is a number cannot be drawn at all: one line
        _axis_numbers([r[k] for r in rows], options[k], k)
    finite = np.logical_and.reduce([np.isfinite(np.array([_lenient(r[k]) for r in ok], np.float64)) for k in keys])
    dropped = int((~finite).sum())
    ok = [r for r, keep in zip(ok, finite) if keep]
    if not ok:
        shown = " and ".join(keys)
        raise ScenarioError("DIR", f"no run of {folder} has a finite value of {shown}: nothing to draw")
    xv = _axis_numbers([r[x] for r in ok], "--x", x)
    zv = _number([r[z] for r in ok], "--z", z)
    planned = _planned(info, keys) if len(rows) < info.get("runs", 0) else None
    if planned is not None:
        planned = [p for p in planned if np.isfinite(p).all()]
    had = {tuple(_lenient(r[k]) for k in keys) for r in rows}  # ok or failed
    xs = np.unique(np.concatenate([xv, [p[0] for p in planned or []]]))
    if y is None:
        ys, cells = None, [np.flatnonzero(xv == a) for a in xs]
        shape = (len(xs),)
    else:
        yv = _axis_numbers([r[y] for r in ok], "--y", y)
        ys = np.unique(np.concatenate([yv, [p[1] for p in planned or []]]))
        cells = [np.flatnonzero((yv == b) & (xv == a)) for b in ys for a in xs]
        shape = (len(ys), len(xs))
    missing = None
    if planned is not None:  # a planned point without any row: not run yet
        lost = {p for p in planned if p not in had}
        at = [(a,) for a in xs] if y is None else [(a, b) for b in ys for a in xs]
        missing = np.array([p in lost for p in at]).reshape(shape)

    def reduce(fn):
        return np.array([fn(zv[c]) if len(c) and np.isfinite(zv[c]).any() else np.nan for c in cells]).reshape(shape)

    values = reduce(np.nanmean)
    low, high = reduce(np.nanmin), reduce(np.nanmax)
    counts = np.array([len(c) for c in cells]).reshape(shape)
    r_min = None
    if radius is not None:
        other = y if radius == x else x
        rv = _axis_numbers([r[radius] for r in ok], "--x" if radius == x else "--y", radius)
        viol = np.array([bool(r["security_violation"]) for r in ok])
        ov = None if other is None else _axis_numbers([r[other] for r in ok], "--y" if other == y else "--x", other)
        groups = [None] if other is None else np.unique(ov)
        r_min = {}
        for g in groups:
            sel = np.ones(len(ok), bool) if g is None else ov == g
            radii = np.unique(rv[sel])
            unsafe = np.array([viol[sel & (rv == r)].any() for r in radii])  # any repetition unsafe: unsafe
            r_min[None if g is None else float(g)] = r_min_from_curve(radii, unsafe)
    partial_r_min = _partial_r_min(missing, xs, ys, x, radius, r_min)
    try:
        line = _line_at(z, info.get("base", {}))
    except (ScenarioError, TypeError, ValueError, KeyError) as exc:  # the record's base edited: say where
        raise ScenarioError(
            "DIR",
            f"{folder / STUDY_FILE} holds a base scenario that is not one ({exc}); restore it, or run the "
            "sweep again with --force to start over",
        ) from None
    specs = (info.get("study") or {}).get("axes") or {}
    return StudyMap(
        x,
        y,
        z,
        xs,
        ys,
        values,
        low,
        high,
        counts,
        errors,
        line,
        r_min,
        len(rows),
        info.get("runs"),
        missing,
        partial_r_min,
        dropped,
        _log_axis(specs.get(x), xs),
        y is not None and _log_axis(specs.get(y), ys),
    )


def _log_axis(spec, values) -> bool:
    """Whether an axis is drawn on a log scale: the study gave it as a ``log`` range, or its values
    are evenly spaced in the logarithm (:func:`~swarmfield.view.units.is_geometric`); positive only."""
    values = np.asarray(values, dtype=np.float64)
    if not len(values) or not np.all(values > 0):
        return False
    return bool(isinstance(spec, dict) and spec.get("log") is not None) or is_geometric(values)


def _check_columns(folder: Path, columns: list[str], x: str, y: str | None, z: str, radius: str | None) -> None:
    """Refuse, naming the files, a dataset without a column that plot reads: an axis its record lists
    (the record edited, or another study's), ``status``, the metric, or ``security_violation`` for r_min."""
    have = set(columns)
    first = fragments(folder)[0].name
    for key in (x, y):
        if key is not None and key not in have:
            raise ScenarioError(
                "DIR",
                f"{Path(folder) / STUDY_FILE} lists the axis {key!r}, but the dataset's fragments ({Path(folder) / first}, ...) "
                "have no such column: restore the record, or run the sweep again with --force to start over",
            )
    for key in ("status", z, *(["security_violation"] if radius is not None else [])):
        if key not in have:
            raise ScenarioError(
                "DIR",
                f"the dataset's fragments ({Path(folder) / first}, ...) have no {key!r} column, which every "
                "sweep writes: they are not a sweep's rows; run the sweep again with --force to start over",
            )


def _partial_r_min(missing, xs, ys, x: str, radius: str | None, r_min: dict | None) -> dict | None:
    """Each r_min curve's radii not run yet (other-axis value, or None, -> count), those with some."""
    if missing is None or radius is None or not missing.any():
        return None
    if ys is None:
        return {None: int(missing.sum())}
    by_row = radius == x  # radius along x: one curve per row of the map
    others = ys if by_row else xs
    out = {float(g): int((missing[j] if by_row else missing[:, j]).sum()) for j, g in enumerate(others)}
    return {g: n for g, n in out.items() if n}


def draw_map(m: StudyMap, title: str = ""):
    """The figure of a :class:`StudyMap`: a curve with its band, or a heat map with its contour.

    Each axis says its quantity and unit, then its key (:func:`~swarmfield.view.units.quantity_label`);
    a log-spaced axis is drawn on a log scale; a point whose runs have no value of the metric
    (``convergence_time`` of runs that never converged) is marked and named in the legend, not left
    blank; the security line or contour is in the legend, which stands outside the plot."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    several = bool((m.counts > 1).any())
    # the study's name and axis keys are a user's text: drawn as it is, never parsed as mathtext
    title = plain_text(title)

    def label(key: str, **kw) -> str:  # two lines, each drawn as its text
        return "\n".join(plain_text(line) for line in quantity_label(key, **kw).split("\n"))

    x_label = label(m.x, scale="log" if m.x_log else "")
    z_label = label(m.z, mean=several)
    y_label = None if m.y is None else label(m.y, scale="log" if m.y_log else "")
    z_name = plain_text(quantity(m.z)[0])
    no_value = m.no_value
    none_means = "never converged" if m.z == "convergence_time" else f"{z_name} is none"
    fig, ax = plt.subplots(figsize=(8.0, 5.6))
    handles: list = []
    if m.y is None:
        handles += ax.plot(m.xs, m.values, "o-", ms=3, label=z_name + (" (mean)" if several else ""))
        if several:
            handles.append(
                ax.fill_between(m.xs, m.low, m.high, alpha=0.25, label="min-max over the other axes and repetitions")
            )
        if m.line is not None:
            handles.append(ax.axhline(m.line, color="crimson", ls="--", lw=1, label=_line_label(m)))
        if m.r_min and m.r_min.get(None) is not None:
            handles.append(ax.axvline(m.r_min[None], color="k", ls=":", label=f"r_min = {m.r_min[None]:g} m"))
        for mask, marker, colour, what in (
            (m.missing, "x", "grey", "not run yet"),
            (no_value, "v", "darkorange", f"no value: every run {none_means}"),
        ):
            if mask is not None and mask.any():  # on the x axis: there is no value to draw them at
                gone = m.xs[mask]
                handles += ax.plot(
                    gone,
                    np.zeros(len(gone)),
                    marker,
                    color=colour,
                    ms=7,
                    clip_on=False,
                    transform=ax.get_xaxis_transform(),
                    label=f"{what} ({len(gone)} of {len(m.xs)} points)",
                )
        ax.set_ylabel(z_label)
    else:
        data = np.ma.masked_invalid(m.values.astype(float))
        xe, ye = _edges(m.xs, m.x_log), _edges(m.ys, m.y_log)
        mesh = ax.pcolormesh(xe, ye, data, shading="flat", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=z_label)
        if no_value.any():  # grey (no colour of the map), not blank: a cell with runs whose metric is none
            grey = ListedColormap(["0.8"])
            ax.pcolormesh(xe, ye, np.ma.masked_where(~no_value, np.ones(no_value.shape)), shading="flat", cmap=grey)
            handles.append(
                Patch(
                    facecolor="0.8",
                    edgecolor="0.8",
                    label=f"no value: every run {none_means} ({int(no_value.sum())} of {no_value.size} points)",
                )
            )
        if (
            m.line is not None
            and len(m.xs) > 1
            and len(m.ys) > 1
            and np.nanmin(m.values) < m.line < np.nanmax(m.values)
        ):
            cs = ax.contour(m.xs, m.ys, data, levels=[m.line], colors="crimson", linewidths=1.5)
            ax.clabel(cs, fmt=lambda v: f"{v:g}", fontsize=8)
            handles.append(Line2D([], [], color="crimson", lw=1.5, label=_line_label(m)))
        if m.r_min:
            radius_on_x = m.x.endswith("ring.radius")
            keys = sorted(k for k in m.r_min if m.r_min[k] is not None)
            if keys:
                vals = [m.r_min[k] for k in keys]
                pts = (vals, keys) if radius_on_x else (keys, vals)
                handles += ax.plot(
                    *pts, "w.-", lw=2, mec="k", label="r_min (smallest radius from which every larger one is safe)"
                )
        if m.missing is not None and m.missing.any():
            j, i = np.nonzero(m.missing)
            handles += ax.plot(
                m.xs[i], m.ys[j], "x", color="grey", ms=6, label=f"not run yet ({len(i)} of {m.missing.size} points)"
            )
        ax.set_ylabel(y_label)
        if m.y_log:
            ax.set_yscale("log")
    if m.x_log:
        ax.set_xscale("log")
    ax.set_xlabel(x_label)
    if handles:  # below the axes: over the plot it would hide points
        ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    note = f"; {m.errors} failed runs left out" if m.errors else ""
    if m.dropped:
        note += f"; {m.dropped} rows without a finite axis value left out"
    if m.partial:
        note += f"; partial: {m.rows} of {m.runs} runs"
    ax.set_title(
        (title + "\n" if title else "")
        + f"{z_name}{' (mean of ' + str(int(m.counts.max())) + ' rows per point)' if several else ''}{note}",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def _line_label(m: StudyMap) -> str:
    """The security line's legend entry: what it is and where."""
    unit = "m"
    what = "security distance c" if m.z in ("min_distance", "swept_min_distance") else "margin 0"
    if m.z == "min_obstacle_distance":
        what = "obstacle clearance b"
    return f"{what} = {m.line:g} {unit}"


def _edges(centres: np.ndarray, log: bool = False) -> np.ndarray:
    """Cell edges around sorted centres (half-way between neighbours, in the logarithm on a log
    axis; unit width, or a factor of 2, for one centre)."""
    c = np.asarray(centres, dtype=np.float64)
    if log:
        return np.exp(_edges(np.log(c))) if len(c) > 1 else np.array([c[0] / np.sqrt(2), c[0] * np.sqrt(2)])
    if len(c) == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = (c[1:] + c[:-1]) / 2
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def default_figure_path(folder: Path, m: StudyMap) -> Path:
    name = f"{m.z}_over_{m.x}" + ("" if m.y is None else f"_and_{m.y}")
    return Path(folder) / "_plots" / (file_stem(name, "map", limit=200) + ".png")


def write_map(
    folder, x: str, z: str, y: str | None = None, out: str | Path | None = None, force: bool = False
) -> tuple[Path, StudyMap]:
    """Draw and save the map (default ``DIR/_plots/Z_over_X[_and_Y].png``); beside it its JSON and
    an interactive ``.html`` (plotly, self-contained; hover gives each point's axes, value and rows).

    Nothing is written through a symbolic link (:func:`_targets`); with ``out``, a figure, JSON or
    page already there is replaced only with ``force``. Each file is written to a fresh temporary
    name and renamed into place, so a link or file planted under that name is never followed."""
    m = study_map(folder, x, z, y)
    path = Path(out) if out is not None else default_figure_path(Path(folder), m)
    if path.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ScenarioError("--out", f"expected a .png, .svg or .pdf file, got {str(path)!r}")
    targets = _targets(Path(folder), path, out is not None, force)
    info = read_study_file(Path(folder), "DIR") or {}
    name = info.get("name", Path(folder).name)
    writers = [
        lambda temp: save(draw_map(m, info.get("name", "")), temp),
        lambda temp: temp.write_text(json.dumps(m.to_dict(), indent=1) + "\n"),
        lambda temp: temp.write_text(map_page(m, name), encoding="utf-8"),
    ]
    _write_beside(targets, writers)
    return path, m


def _targets(folder: Path, path: Path, named: bool, force: bool) -> list[Path]:
    """The figure and the two files beside it (``.json``, ``.html``), once they may be written: a
    symbolic link among them, or as ``DIR/_plots`` (planted in a dataset folder, it would send the
    files elsewhere), is refused; so is, for a figure the command line ``named``, any of the three
    already there, unless ``force``."""
    label = "--out" if named else "DIR"
    plots = folder / "_plots"
    if not named and (plots.is_symlink() or (plots.exists() and not plots.is_dir())):
        raise ScenarioError(
            "DIR",
            f"{plots} is a symbolic link or not a folder: plot writes only into a real DIR/_plots; "
            "remove it, or name the figure with --out",
        )
    targets = [path, path.with_suffix(".json"), path.with_suffix(".html")]
    for target in targets:
        if target.is_symlink():
            raise ScenarioError(
                label, f"{target} is a symbolic link: plot never writes through one; remove it, or name another --out"
            )
        if target.is_dir():
            raise ScenarioError(label, f"{str(target)!r} is a folder: name a figure file")
    there = [str(t) for t in targets if t.exists()] if named and not force else []
    if there:
        raise ScenarioError(
            "--out",
            f"{', '.join(there)} already exist{'s' * (len(there) == 1)} (plot writes the figure, its .json "
            "and its .html): pass --force to replace them, or name another --out",
        )
    return targets


def _write_beside(targets: list[Path], writers: list) -> None:
    """Write each target through its writer into a fresh file beside it (``mkstemp``: created new,
    so nothing planted is followed), then rename each into place; a failure is one line and leaves
    no temporary file behind."""
    temps: list[Path] = []
    try:
        targets[0].parent.mkdir(parents=True, exist_ok=True)
        for target, write in zip(targets, writers):
            fd, temp = new_file_beside(target.with_name(target.stem), target.suffix)
            os.close(fd)
            temps.append(Path(temp))
            write(Path(temp))
        for temp, target in zip(temps, targets):
            os.replace(temp, target)
    except OSError as exc:
        raise ScenarioError("--out", f"cannot write {str(targets[0])!r}: {exc.strerror or exc}") from None
    finally:
        for temp in temps:
            temp.unlink(missing_ok=True)


def map_page(m: StudyMap, name: str) -> str:
    """The HTML page beside a map's figure: its heading and the interactive figure."""
    return study_report(f"swarmfield plot: {name}", f"# {md_text(name)}: {md_text(m.z)}", {"map": map_figure(m, name)})

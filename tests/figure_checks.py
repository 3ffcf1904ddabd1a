"""What every matplotlib figure of swarmfield must satisfy to be put in a paper, checked on the
drawn figure (Agg): each axis labelled with a unit, tick labels on every panel, no text cut off by
the figure's edge, no marker or text hidden under a legend, and every colour drawn in the legend.

:func:`check` runs them all; each check alone is here too, for a test that wants one.
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import to_rgb
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

UNIT = (
    "(m",
    "(s",
    "(m/s",
    "(m/s^2",
    "(m^2/s^2",
    "(m^4",
    "(dimensionless",
    "(1/s",
    "(count",
    "(fraction",
    "(agents",
    "(kg",
    "(samples",
    "(probability",
    "(agent-s",
)


def _drawn(ax) -> bool:
    return ax.get_visible() and ax.axison


def _colorbar(ax) -> bool:
    return ax.get_label() == "<colorbar>"


def check_units(fig) -> None:
    """Every panel's axes are labelled (or a panel that shares the axis is), with a unit."""
    for ax in fig.axes:
        if not _drawn(ax):
            continue
        xl, yl = ax.get_xlabel(), ax.get_ylabel()
        if _colorbar(ax):
            assert (xl or yl) and any(u in (xl or yl) for u in UNIT), f"colour bar {xl or yl!r} has no unit"
            continue
        shared = any(o is not ax and o.get_xlabel() for o in ax.get_shared_x_axes().get_siblings(ax))
        shared_y = any(o is not ax and o.get_ylabel() for o in ax.get_shared_y_axes().get_siblings(ax))
        assert xl or shared, f"{ax.get_title()!r}: no x label"
        assert yl or shared_y, f"{ax.get_title()!r}: no y label"
        for label in (xl, yl):
            if label:
                assert any(u in label for u in UNIT), f"{label!r} has no unit"


def _shown_ticks(axis) -> list:
    """The tick labels drawn: visible, with text, at a tick inside the view (matplotlib keeps labels
    of the ticks just outside it, which it does not draw)."""
    lo, hi = sorted(axis.get_view_interval())
    lo, hi = lo - 1e-9 * abs(lo), hi + 1e-9 * abs(hi)  # relative: a log axis spans decades
    out = []
    for locs, ticks in (
        (axis.get_majorticklocs(), axis.get_major_ticks),
        (axis.get_minorticklocs(), axis.get_minor_ticks),
    ):
        for tick, loc in zip(ticks(len(locs)), locs):
            if lo <= loc <= hi:
                out += [t for t in (tick.label1, tick.label2) if t.get_visible() and t.get_text()]
    return out


def check_ticks(fig) -> None:
    """Every drawn panel has tick labels on both axes, unless a drawn panel that shares that axis
    stands directly below it (x) or to its left (y) and carries them."""
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if _drawn(ax) and not _colorbar(ax)]
    for ax in panels:
        box = ax.get_position()
        for axis, siblings, beside in (
            (ax.xaxis, ax.get_shared_x_axes().get_siblings(ax), _below),
            (ax.yaxis, ax.get_shared_y_axes().get_siblings(ax), _left_of),
        ):
            if _shown_ticks(axis):
                continue
            carried = any(
                o is not ax
                and o in panels
                and beside(o.get_position(), box)
                and _shown_ticks(getattr(o, axis.axis_name + "axis"))
                for o in siblings
            )
            assert carried, (
                f"panel {ax.get_title()!r}: no {axis.axis_name} tick labels, and no panel beside it shows them"
            )


def _below(b, box) -> bool:
    """Panel box ``b`` stands below ``box``, in its column."""
    return b.y1 <= box.y0 + 1e-6 and min(b.x1, box.x1) - max(b.x0, box.x0) > 0.5 * box.width


def _left_of(b, box) -> bool:
    """Panel box ``b`` stands to the left of ``box``, in its row."""
    return b.x1 <= box.x0 + 1e-6 and min(b.y1, box.y1) - max(b.y0, box.y0) > 0.5 * box.height


def _texts(fig) -> list:
    out = [fig._suptitle] if fig._suptitle is not None else []
    for ax in fig.axes:
        if not _drawn(ax):
            continue
        out += [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
        out += _shown_ticks(ax.xaxis) + _shown_ticks(ax.yaxis)
        if ax.get_legend() is not None:
            out += ax.get_legend().get_texts()
    out += [t for leg in fig.legends for t in leg.get_texts()]
    return [t for t in out if t is not None and t.get_visible() and t.get_text()]


def check_text_inside(fig) -> None:
    """No title, label, tick label, annotation or legend text is cut off by the figure's edge."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    for text in _texts(fig):
        ext = text.get_window_extent(renderer)
        assert ext.x0 >= box.x0 - 1 and ext.x1 <= box.x1 + 1 and ext.y0 >= box.y0 - 1 and ext.y1 <= box.y1 + 1, (
            f"{text.get_text()!r} is cut off"
        )


def _legends(fig) -> list:
    return [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)


def _markers(ax) -> np.ndarray:
    """Display coordinates of every marker of a line and the centre of every circle drawn in ``ax``."""
    pts = []
    for line in ax.get_lines():
        if line.get_visible() and line.get_marker() not in (None, "None", "", " ") and len(line.get_xdata()):
            xy = np.column_stack([np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)])
            pts.append(line.get_transform().transform(xy))
    for patch in ax.patches:
        if isinstance(patch, Circle) and patch.get_visible():
            pts.append(ax.transData.transform(np.asarray(patch.center, float)[None]))
    return np.concatenate(pts) if pts else np.empty((0, 2))


def check_legend_hides_nothing(fig) -> None:
    """No legend lies over a marker, a circle's centre or a text of any panel (its own excepted)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for legend in _legends(fig):
        lb = legend.get_window_extent(renderer)
        own = set(map(id, legend.get_texts()))
        for ax in fig.axes:
            if not _drawn(ax):
                continue
            pts = _markers(ax)
            pts = pts[np.isfinite(pts).all(axis=1)]
            inside = (pts[:, 0] > lb.x0) & (pts[:, 0] < lb.x1) & (pts[:, 1] > lb.y0) & (pts[:, 1] < lb.y1)
            assert not inside.any(), f"the legend hides {int(inside.sum())} markers of {ax.get_title()!r}"
        for text in _texts(fig):
            if id(text) in own:
                continue
            tb = text.get_window_extent(renderer)
            overlap = min(tb.x1, lb.x1) - max(tb.x0, lb.x0) > 1 and min(tb.y1, lb.y1) - max(tb.y0, lb.y0) > 1
            assert not overlap, f"the legend lies over the text {text.get_text()!r}"


def _rgb(colour) -> tuple:
    return tuple(np.round(to_rgb(colour), 3))


def legend_colours(fig) -> set:
    """The colours of every legend entry of the figure (lines' and markers', patches' faces and edges)."""
    out = set()
    for legend in _legends(fig):
        for handle in legend.legend_handles:
            if isinstance(handle, Line2D):
                out |= {
                    _rgb(handle.get_color()),
                    _rgb(handle.get_markerfacecolor()),
                    _rgb(handle.get_markeredgecolor()),
                }
            elif hasattr(handle, "get_facecolor"):
                for c in (handle.get_facecolor(), handle.get_edgecolor()):
                    c = np.atleast_2d(c)
                    out |= {_rgb(row[:3]) for row in c if len(row)}
    return out


def check_colours_in_legend(fig) -> None:
    """In a figure with a legend, every colour a line or circle of any panel is drawn in is the
    colour of one of its legend entries (white, the background, excepted)."""
    if not _legends(fig):
        return
    known = legend_colours(fig) | {(1.0, 1.0, 1.0)}
    for ax in fig.axes:
        if not _drawn(ax) or _colorbar(ax):
            continue
        for line in ax.get_lines():
            if line.get_visible() and len(line.get_xdata()):
                assert _rgb(line.get_color()) in known, (
                    f"{ax.get_title()!r}: a line drawn in {line.get_color()} has no legend entry of that colour"
                )
        for patch in ax.patches:
            if isinstance(patch, Circle) and patch.get_fill():
                assert _rgb(patch.get_facecolor()[:3]) in known, (
                    f"{ax.get_title()!r}: a circle's colour is in no legend"
                )


def check(fig) -> None:
    """Every check of this module."""
    fig.canvas.draw()
    check_units(fig)
    check_ticks(fig)
    check_text_inside(fig)
    check_legend_hides_nothing(fig)
    check_colours_in_legend(fig)

"""Figures in the style of the thesis's Figs. 2.1-2.12. Each returns a matplotlib Figure.

Drawing never happens inside a simulation: every function here reads a
finished :class:`~swarmfield.record.result.SimulationResult`.
"""

from __future__ import annotations

from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection

from swarmfield.laws.shapes import formation_error
from swarmfield.metrics.distances import (
    closest_pairs,
    pairwise_distances,
)
from swarmfield.metrics.sample import nearest_with_distance
from swarmfield.record.result import SimulationResult
from swarmfield.registry import LAWS, POTENTIALS
from swarmfield.scenario.targets import command_kind, target_velocities

__all__ = [
    "plain_text",
    "nearest_distances",
    "potential_shapes",
    "initial_configuration",
    "trajectories",
    "relative_distances",
    "nearest_distance_band",
    "velocity_components",
    "control_effort",
    "lyapunov",
    "standard_figures",
    "command_timeline",
    "rmin_curve",
    "FAMILY_COLOURS",
    "family_colour",
]

#: One colour per potential family (matplotlib's tab10 C0..C3), the same in every figure, PNG or
#: interactive, so that a family reads the same across the report.
FAMILY_COLOURS = {"gradient": "#1f77b4", "gaussian": "#ff7f0e", "sinusoidal": "#2ca02c", "none": "#7f7f7f"}


def family_colour(name: str, k: int = 0) -> str:
    """The colour of potential family ``name`` (:data:`FAMILY_COLOURS`), else the k-th of tab10."""
    if name in FAMILY_COLOURS:
        return FAMILY_COLOURS[name]
    cycle = ("#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
    return cycle[k % len(cycle)]


def _labels(result: SimulationResult) -> list[int]:
    """1-based numbers of the recorded agents (all of them unless ``recording.agents`` chose some)."""
    if result.agents is None:
        return list(range(1, result.positions.shape[1] + 1))
    return [int(a) + 1 for a in result.agents]


def _recorded(result: SimulationResult, per_agent: np.ndarray) -> np.ndarray:
    """A per-agent parameter (of every agent) for the recorded agents only."""
    per_agent = np.asarray(per_agent)
    return per_agent if result.agents is None else per_agent[np.asarray(result.agents)]


def _agent_colors(n: int):
    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


#: Up to this many recorded agents a figure draws (and labels) one curve per agent; above, a band.
CURVES_UP_TO = 12


def _seconds(t: float) -> str:
    """A time for a caption, in ms below a second: '5 ms', '0.25 s', '12 s'."""
    return f"{t * 1e3:.3g} ms" if t < 1 else f"{t:.3g} s"


def _band(ax, t, values, color="C0", label="agents", log=False):
    """The least, median and greatest over the agents (axis 1) of ``values`` (S, n), NaN ignored."""
    lo, mid, hi = (np.nanmin(values, axis=1), np.nanmedian(values, axis=1), np.nanmax(values, axis=1))
    if log:
        lo, mid, hi = (np.maximum(a, 1e-12) for a in (lo, mid, hi))
    ax.fill_between(t, lo, hi, color=color, alpha=0.25, lw=0, label=f"{label}: least to greatest")
    ax.plot(t, mid, color=color, lw=1, label=f"{label}: median")


def potential_shapes(ps=(1, 2, 3), D_max: float = 10.0):
    """Fig. 2.1: V_r against D for the three families and several p."""
    D = np.linspace(0.0, D_max, 801)[1:]
    fig, axes = plt.subplots(3, 1, figsize=(6, 8), sharex=True)
    for ax, name, label in zip(
        axes, ("gradient", "gaussian", "sinusoidal"), ("1/D^p", "exp(-D^p)", "sin(pi/2/(1+D^p))")
    ):
        fam = POTENTIALS.get(name)
        for p in ps:
            ax.plot(D, fam.value(D, p), label=f"p = {p}")
        ax.set_ylabel("V_r (dimensionless)")
        ax.set_title(f"{name}: V_r = {label}")
        ax.grid(True, alpha=0.3)
        ax.legend()
        if name == "gradient":
            ax.set_ylim(0, 5)
    axes[-1].set_xlabel("D_ij = (|x_i - x_j|^2 - c^2)^2 (m^4)")
    fig.tight_layout()
    return fig


def initial_configuration(result: SimulationResult, title: str = "Initial configuration"):
    """Figs. 2.2 and 2.11: start positions, velocity arrows, obstacles and security circles.

    The view is the box of everything drawn (agents, arrow tips, obstacles), padded and widened to
    at least half as tall as it is wide, so that a swarm on a line (two agents head-on) is not a
    thin strip; the legend sits below the axes, where it hides nothing."""
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    x, v = result.positions[0], result.velocities[0]
    n = x.shape[0]
    c = _recorded(result, result.security_distance)
    colors = _agent_colors(n)
    labels = _labels(result)
    if n <= CURVES_UP_TO:
        for i in range(n):
            ax.add_patch(plt.Circle(x[i, :2], c[i] / 2, color=colors[i], alpha=0.2))
            ax.plot(*x[i, :2], "o", color=colors[i], ms=6, label=f"agent {labels[i]}")
    else:  # one artist for all of them: a loop of plot calls takes long at 10^4 agents
        if n <= 200:
            circles = EllipseCollection(
                c, c, 0.0, units="xy", offsets=x[:, :2], offset_transform=ax.transData, facecolors=colors, alpha=0.2
            )
            ax.add_collection(circles)
        ax.scatter(x[:, 0], x[:, 1], s=20 if n <= 200 else 2, c=colors, edgecolors="none", label=f"{n} agents")
    ax.quiver(x[:, 0], x[:, 1], v[:, 0], v[:, 1], angles="xy", scale_units="xy", scale=2.0, width=0.004)
    obstacles = np.asarray(result.obstacles).reshape(-1, 3)
    for o, pos in enumerate(obstacles):
        ax.plot(*pos[:2], "ks", ms=8, label="obstacle" if o == 0 else None)
    _frame(ax, np.concatenate([x[:, :2], x[:, :2] + 0.5 * v[:, :2], obstacles[:, :2]]), pad=float(np.max(c, initial=0)))
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}\narrows: velocity x 0.5 s" + ("; circles: radius c_i / 2" if n <= 200 else ""), fontsize=10)
    handles = ax.get_legend_handles_labels()[0]
    rows = -(-len(handles) // 5)
    # the figure takes the view's shape: a wide view in a square figure leaves most of it blank
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    fig.set_size_inches(6.4, min(6.4, 5.4 * (y1 - y0) / (x1 - x0)) + 1.3 + 0.25 * rows)
    if handles:  # under the axes and their label, in a strip of its own
        fig.legend(fontsize=7, loc="lower center", ncol=min(len(handles), 5), frameon=False)
        fig.tight_layout(rect=(0, 0.25 * rows / fig.get_figheight() + 0.01, 1, 1))
    else:
        fig.tight_layout()
    return fig


def _frame(ax, pts: np.ndarray, pad: float = 0.0, aspect: float = 0.5) -> None:
    """Set ``ax``'s limits to the box of ``pts`` (K, 2), padded by ``pad`` and 8 %, the shorter
    side widened to at least ``aspect`` of the longer (both at least 1 m)."""
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    span = np.maximum(hi - lo, 1.0)
    span = np.maximum(span * 1.16, aspect * float(span.max()) * 1.16)
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)


def trajectories(result: SimulationResult, title: str = "Trajectories", marks: int = 18):
    """Figs. 2.3, 2.8, 2.12: the paths seen from above (x-y) and, where they leave a plane, from the
    side (x-z); each start is a hollow circle, each end a filled triangle, and ``marks`` equally
    spaced time samples are dots (small swarms)."""
    x = result.positions
    # agents far apart that each move little (a short run of a large swarm): at the scale of their
    # spread every path is a dot, so each is drawn from its own start instead
    moved = float(np.nanmax(np.linalg.norm(x - x[:1], axis=-1))) if x.size else 0.0
    spread = float(np.nanmax(np.nanmax(x[0], axis=0) - np.nanmin(x[0], axis=0))) if x.size else 0.0
    relative = x.shape[1] > 1 and moved < 0.02 * spread
    if relative:
        x = x - x[:1]
        result = replace(result, positions=x, obstacles=np.empty((0, 3)))
    planar = not np.nanmax(np.abs(x[..., 2] - x[:1, :, 2])) > 1e-9 if x.size else True
    fig, axes = plt.subplots(1, 1 if planar else 2, figsize=(7.2 if planar else 12, 6), squeeze=False)
    labels = _labels(result)
    n = len(labels)
    colors = _agent_colors(n)
    idx = np.linspace(0, len(result.t) - 1, marks).round().astype(int)
    views = [(0, 1, axes[0][0], "top view")] + ([] if planar else [(0, 2, axes[0][1], "side view")])
    for a, b, ax, view in views:
        if n <= CURVES_UP_TO:
            for i, lab in enumerate(labels):
                p = x[:, i]
                ax.plot(p[:, a], p[:, b], color=colors[i], lw=1, label=f"agent {lab}")
                ax.plot(p[idx, a], p[idx, b], "o", color=colors[i], ms=2.5)
        else:  # one artist for every path
            paths = np.stack([x[:, :, a], x[:, :, b]], axis=-1).transpose(1, 0, 2)  # (n, S, 2)
            ax.add_collection(LineCollection(paths, colors=colors, linewidths=1 if n <= 50 else 0.4))
            if n <= 50:
                ax.scatter(x[idx, :, a].ravel(), x[idx, :, b].ravel(), s=5, c=np.tile(colors, (len(idx), 1)))
            ax.autoscale_view()
        ax.plot(x[0, :, a], x[0, :, b], "o", mfc="none", mec="k", ms=7 if n <= 50 else 3, ls="none", label="start")
        ax.plot(x[-1, :, a], x[-1, :, b], "^", color="k", ms=6 if n <= 50 else 2, ls="none", label="end")
        for o, pos in enumerate(result.obstacles):
            ax.plot(pos[a], pos[b], "ks", ms=8, label="obstacle" if o == 0 else None)
            ax.add_patch(
                plt.Circle((pos[a], pos[b]), float(result.obstacle_clearance.max()), fill=False, ls="--", color="k")
            )
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        rel = "displacement from its start, " if relative else ""
        ax.set_xlabel(f"{rel}{'xyz'[a]} (m)")
        ax.set_ylabel(f"{rel}{'xyz'[b]} (m)")
        ax.set_title(
            view + (" (z = const)" if planar else "") + (": each path from its own start" if relative else ""),
            fontsize=9,
        )
    dots = f"; dots every {_seconds(result.t[-1] / (marks - 1))}" if n <= 50 and len(result.t) > 1 else ""
    fig.suptitle(f"{title}\n{n} agents over {_seconds(float(result.t[-1]))}{dots}", fontsize=10)
    axes[0][0].legend(fontsize=7, loc="best", ncol=2 if n > 6 else 1)
    fig.tight_layout()
    return fig


def nearest_distance_band(result: SimulationResult, block: int = 256) -> np.ndarray:
    """(S, 3): the least, median and greatest over the recorded agents of each one's distance to its
    nearest recorded neighbour, at each sample. O(S N) memory: samples are taken ``block`` at a time."""
    nearest = nearest_distances(result, block)
    return np.stack([np.nanmin(nearest, axis=1), np.nanmedian(nearest, axis=1), np.nanmax(nearest, axis=1)], axis=1)


def nearest_distances(result: SimulationResult, block: int = 256) -> np.ndarray:
    """(S, n): each recorded agent's distance to its nearest recorded neighbour (m), ``block`` samples at a time."""
    x = result.positions
    S, n = x.shape[:2]
    out = np.empty((S, n))
    for s0 in range(0, S, block):
        xs = x[s0 : s0 + block]
        idx, dist = nearest_with_distance(xs)
        if dist is None:
            nb = np.take_along_axis(xs, np.where(idx >= 0, idx, 0)[..., None], axis=1)
            dist = np.where(idx >= 0, np.linalg.norm(xs - nb, axis=-1), np.inf)
        out[s0 : s0 + block] = dist
    return out


#: Fig. 2.4 as the thesis draws it (each agent's distance to every other) up to this many agents,
#: where it is asked for (``every_pair``: the reproduction's Fig. 2.4).
EVERY_PAIR_UP_TO = 10


def relative_distances(result: SimulationResult, title: str = "Relative distances", every_pair: bool = False):
    """Fig. 2.4: how close each agent comes to the others, with the security distance.

    One panel: each recorded agent's distance to its nearest recorded neighbour (a curve each up to
    :data:`CURVES_UP_TO` agents, else the least / median / greatest band), log scale, with the least
    c_i dashed. ``every_pair`` (the reproduction's Fig. 2.4, up to :data:`EVERY_PAIR_UP_TO` agents)
    draws the thesis's form instead: one panel per agent with its distance to every other.
    O(S N) memory whatever N.
    """
    n = result.positions.shape[1]
    c = _recorded(result, result.security_distance)
    if every_pair and n <= EVERY_PAIR_UP_TO and result.agents is None:
        return _every_pair(result, title)
    nearest = nearest_distances(result)
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    labels = _labels(result)
    if n <= CURVES_UP_TO:
        for i, (lab, col) in enumerate(zip(labels, _agent_colors(n))):
            ax.plot(result.t, nearest[:, i], color=col, lw=1, label=f"agent {lab}")
    else:
        _band(ax, result.t, nearest, label=f"{n} agents")
        ax.plot(result.t, np.nanmin(nearest, axis=1), color="C3", lw=1, label="the closest pair")
    ax.axhline(float(np.min(c)), color="r", ls="--", lw=1, label=f"security distance c = {np.min(c):g} m")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance to the nearest neighbour (m)")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2 if n > 6 else 1)
    ax.set_title(title + ("" if result.agents is None else f"\n(among the {n} recorded agents)"), fontsize=10)
    fig.tight_layout()
    return fig


def _every_pair(result: SimulationResult, title: str):
    n = result.n_agents
    d = pairwise_distances(result)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), sharex=True, sharey=True, squeeze=False)
    colors = _agent_colors(n)
    for i in range(n):
        ax = axes.flat[i]
        for j in range(n):
            if j != i:
                ax.plot(result.t, d[:, i, j], color=colors[j], lw=1, label=f"to {j + 1}")
        ax.axhline(result.security_distance[i], color="r", ls="--", lw=1, label="c_i")
        ax.set_title(f"agent {i + 1}", fontsize=9)
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if n <= 6:
            ax.legend(fontsize=6)
    for ax in axes.flat[n:]:
        ax.axis("off")
    # the lowest drawn panel of each column carries the time axis: with a short last row, the panel
    # above an empty cell would otherwise lose its tick labels to sharex
    for col in range(cols):
        lowest = axes[(n - 1 - col) // cols, col] if n > col else None
        if lowest is not None:
            lowest.xaxis.set_tick_params(which="both", labelbottom=True)
            lowest.set_xlabel("t (s)")
    for ax in axes[:, 0]:
        ax.set_ylabel("distance (m)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _components(result: SimulationResult, data: np.ndarray, unit: str, symbol: str, title: str, target: bool):
    fig, axes = plt.subplots(3, 1, figsize=(7.2, 7), sharex=True, sharey=True)
    labels = _labels(result)
    n = len(labels)
    colors = _agent_colors(n)
    for d, ax in enumerate(axes):
        if n <= CURVES_UP_TO:
            for i, lab in enumerate(labels):
                ax.plot(result.t, data[:, i, d], color=colors[i], lw=1, label=f"agent {lab}")
        else:
            _band(ax, result.t, data[:, :, d], label=f"{n} agents")
        if target and result.targets.ndim == 2:  # one v* for all agents
            ax.plot(result.t, result.target_velocity[:, d], "k--", lw=1, label="v*")
        ax.set_ylabel(f"{symbol}_{'xyz'[d]} ({unit})")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def velocity_components(result: SimulationResult, title: str = "Velocity components"):
    """Figs. 2.5 and 2.9: v_x, v_y, v_z of every agent (or their band) against the target (dashed)."""
    return _components(result, result.velocities, "m/s", "v", title, target=True)


def control_effort(result: SimulationResult, title: str = "Control u_i/m_i"):
    """Figs. 2.6 and 2.10: the applied acceleration components."""
    return _components(result, result.acceleration, "m/s^2", "u/m", title, target=False)


def lyapunov(result: SimulationResult, title: str = "Artificial potential V_i"):
    """Fig. 2.7: V_i(t) of every agent, or the band over them (log scale)."""
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    labels = _labels(result)
    colors = _agent_colors(len(labels))
    if len(labels) <= CURVES_UP_TO:
        for i, lab in enumerate(labels):
            ax.semilogy(result.t, np.maximum(result.V[:, i], 1e-12), color=colors[i], lw=1, label=f"agent {lab}")
    else:
        _band(ax, result.t, result.V, label=f"{len(labels)} agents", log=True)
        ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V_i (m^2/s^2)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def command_timeline(result: SimulationResult, title: str = "Command timeline", snapshots: int = 6):
    """The swarm's answer to each command (:mod:`swarmfield.scenario.targets`).

    Top: the swarm (x-y) at each command's onset and at the end (at most
    ``snapshots`` panels), with the slots of a formation shape then in
    force placed on the swarm's centre. Below, against time with each onset
    marked: max_i |v_i - v*_i|^2 and the tolerance eps, the formation error
    and the shape's tolerance (under a formation), and the least pairwise
    distance with the least security distance.
    """

    t, x, tidx = result.t, result.positions, result.target_index
    scn = result.scenario
    onsets = [(k, int(np.flatnonzero(tidx == k)[0])) for k in range(len(scn.targets)) if (tidx == k).any()]
    shots = [s for _, s in onsets] + [len(t) - 1]
    shots = sorted(set(shots))[:snapshots]
    plan = result.formation
    shape = formation_error(result)
    rows = 3 if shape is not None else 2
    fig = plt.figure(figsize=(2.6 * max(len(shots), 3), 3.0 + 2.0 * rows))
    grid = fig.add_gridspec(1 + rows, len(shots), height_ratios=[1.6] + [1] * rows)
    for m, s in enumerate(shots):
        ax = fig.add_subplot(grid[0, m])
        live = np.isfinite(x[s, :, 0])
        ax.plot(x[s, live, 0], x[s, live, 1], ".", ms=4, color="C0")
        if plan is not None and np.isfinite(plan.slots[tidx[s]]).all():
            centre = x[s, live].mean(axis=0) - plan.slots[tidx[s]][live].mean(axis=0)
            slot = plan.slots[tidx[s]] + centre
            ax.plot(slot[:, 0], slot[:, 1], "o", mfc="none", ms=6, color="C3", lw=0.8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"t = {t[s]:.4g} s, #{tidx[s]}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
    e = result.velocities - target_velocities(result)
    err = np.einsum("snk,snk->sn", e, e)
    err = np.where(np.isnan(err), 0.0, err).max(axis=1)
    dmin = closest_pairs(result)[0] if result.n_agents >= 2 else np.full(len(t), np.nan)
    first = fig.add_subplot(grid[1, :])
    axes = [first] + [fig.add_subplot(grid[1 + r, :], sharex=first) for r in range(1, rows)]
    for ax in axes[:-1]:  # one time axis, labelled under the last panel
        ax.tick_params(labelbottom=False)
    axes[0].semilogy(t, np.maximum(err, 1e-12), lw=1, color="C0", label="max_i |v_i - v*_i|^2")
    eps = result.convergence_tolerance
    axes[0].axhline(eps, color="k", ls=":", lw=1, label=f"eps = {eps:g} m^2/s^2")
    axes[0].set_ylabel("velocity error (m^2/s^2)")
    if shape is not None:
        axes[1].plot(t, shape, lw=1, color="C2", label="formation error")
        axes[1].plot(t, plan.tolerance[tidx], color="k", ls=":", lw=1, label="tolerance")
        axes[1].set_ylabel("formation error (m)")
    c_min = float(np.min(result.security_distance))
    axes[-1].plot(t, dmin, lw=1, color="C1", label="least pairwise distance")
    axes[-1].axhline(c_min, color="r", ls="--", lw=1, label=f"c = {c_min:g} m")
    axes[-1].set_ylabel("min distance (m)")
    axes[-1].set_xlabel("t (s)")
    for ax in axes:
        for _, s in onsets:
            ax.axvline(t[s], color="0.5", ls="--", lw=0.8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    # what the snapshots and the onset lines are: once, under the figure
    from matplotlib.lines import Line2D

    keys = [Line2D([], [], ls="none", marker=".", ms=6, color="C0", label="agents, x-y at the panel's time")]
    if plan is not None:
        keys.append(Line2D([], [], ls="none", marker="o", mfc="none", color="C3", label="the formation's slots"))
    keys.append(Line2D([], [], ls="--", lw=0.8, color="0.5", label="a command's onset"))
    fig.legend(handles=keys, loc="lower center", ncol=len(keys), fontsize=7, frameon=False)
    for k, s in onsets:
        axes[0].annotate(
            f"#{k} {command_kind(scn, k)}",
            (t[s], 1.0),
            xycoords=("data", "axes fraction"),
            fontsize=7,
            rotation=90,
            va="top",
            ha="right",
        )
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.3 / fig.get_figheight(), 1, 1))
    return fig


def plain_text(value) -> str:
    """``value`` (a name from a user's file) as matplotlib text that draws as its characters: on one
    line, and each ``$`` escaped, so that no mathtext is parsed from it (a bad formula such as
    ``$\\foo{$`` would stop the figure with a parse error)."""
    text = "".join(" " if ch.isspace() or not ch.isprintable() else ch for ch in str(value))
    return text.replace("$", r"\$")


def standard_figures(result: SimulationResult, label: str = "") -> dict:
    """The figures ``swarmfield run --out`` writes, by file stem (``label``, the scenario's name,
    drawn as its text: :func:`plain_text`)."""
    # a long label (a run's title with what --set changed) on a line of its own, so that no title is cut off
    prefix = "" if not label else f"{plain_text(label)}: " if len(label) <= 30 else f"{plain_text(label)}\n"
    figures = {
        "initial": initial_configuration(result, prefix + "initial configuration"),
        "trajectories": trajectories(result, prefix + "trajectories"),
        "distances": relative_distances(result, prefix + "relative distances"),
        "velocities": velocity_components(result, prefix + "velocity components"),
        "control": control_effort(result, prefix + "control u_i/m_i"),
    }
    if LAWS.get(result.scenario.controller.law).has_lyapunov:  # V_i (Eq. 2.44): the thesis's law only
        figures["potential"] = lyapunov(result, prefix + "artificial potential V_i")
    if len(result.scenario.targets) > 1 or result.formation is not None:
        figures["commands"] = command_timeline(result, prefix + "command timeline")
    return figures


def rmin_curve(
    curves: dict,
    security_distance: float = 1.0,
    title: str = "Minimum distance against start radius",
    thesis: dict | None = None,
    zoom: tuple[float, float] | None = (6.5, 9.5),
):
    """Minimum pairwise distance of each run against its start radius, one line per label.

    ``curves`` maps a label to an :class:`~swarmfield.studies.rmin.RminResult`. Each r_min found is
    dotted; ``thesis`` (label -> {"r_min": m}, Table 2.1) is dashed beside it. ``zoom``: a second
    panel over these radii (m), where the r_min of Case I lie, with its own distance scale.
    """
    panels = 2 if zoom is not None else 1
    fig, axes = plt.subplots(1, panels, figsize=(6.5 * panels, 4.4), squeeze=False)
    for k, ax in enumerate(axes[0]):
        for m, (label, res) in enumerate(curves.items()):
            keep = np.ones(len(res.radii), bool) if k == 0 else (res.radii >= zoom[0]) & (res.radii <= zoom[1])
            line = ax.plot(
                res.radii[keep],
                res.min_distance[keep],
                "o-",
                ms=2.5,
                lw=1.2,
                color=family_colour(label, m),  # the family's colour in every figure of the report
                label=f"{label}: r_min = {res.r_min} m",
            )[0]
            if res.r_min is not None:
                ax.axvline(res.r_min, color=line.get_color(), ls=":", lw=1.2)
            if thesis and label in thesis:
                ax.axvline(
                    thesis[label]["r_min"],
                    color=line.get_color(),
                    ls="--",
                    lw=1,
                    alpha=0.7,
                    label=f"{label}: Table 2.1, {thesis[label]['r_min']} m",
                )
        ax.axhline(security_distance, color="r", ls="--", lw=1, label=f"security distance {security_distance:g} m")
        ax.set_xlabel("start radius r (m)")
        ax.set_ylabel("least pairwise distance (m)")
        ax.grid(True, alpha=0.3)
        ax.set_title("whole grid" if k == 0 else f"{zoom[0]:g} to {zoom[1]:g} m", fontsize=9)
    axes[0][-1].legend(fontsize=7)
    fig.suptitle(title + ("\ndotted: our r_min; dashed: the thesis's" if thesis else ""), fontsize=10)
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    """Write ``fig`` as PNG and close it."""
    fig.savefig(path, dpi=110)
    plt.close(fig)

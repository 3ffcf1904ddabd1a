"""Figures in the style of the thesis's Figs. 2.1-2.12. Each returns a matplotlib Figure.

Drawing never happens inside a simulation: every function here reads a
finished :class:`~swarmfield.results.result.SimulationResult`.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from swarmfield.laws.shapes import formation_error
from swarmfield.metrics.distances import (
    closest_pairs,
    pairwise_distances,
)
from swarmfield.metrics.sample import nearest_with_distance
from swarmfield.registry import POTENTIALS
from swarmfield.results.result import SimulationResult
from swarmfield.scenario.targets import command_kind, target_velocities

__all__ = [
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
]


def _labels(result: SimulationResult) -> list[int]:
    """1-based numbers of the recorded agents (all of them unless ``recording.agents`` chose some)."""
    if result.agents is None:
        return list(range(1, result.positions.shape[1] + 1))
    return [int(a) + 1 for a in result.agents]


def _agent_colors(n: int):
    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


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
        ax.set_ylabel("V_r")
        ax.set_title(f"{name}: V_r = {label}")
        ax.legend()
        if name == "gradient":
            ax.set_ylim(0, 5)
    axes[-1].set_xlabel("D_ij")
    fig.tight_layout()
    return fig


def initial_configuration(result: SimulationResult, title: str = "Initial configuration"):
    """Figs. 2.2 and 2.11: start positions, velocity arrows, obstacles and security circles."""
    fig, ax = plt.subplots(figsize=(6, 6))
    x, v = result.positions[0], result.velocities[0]
    colors = _agent_colors(result.n_agents)
    for i in range(result.n_agents):
        ax.add_patch(plt.Circle(x[i, :2], result.security_distance[i] / 2, color=colors[i], alpha=0.2))
        ax.plot(*x[i, :2], "o", color=colors[i], label=f"agent {i + 1}")
    ax.quiver(x[:, 0], x[:, 1], v[:, 0], v[:, 1], angles="xy", scale_units="xy", scale=2.0, width=0.004)
    for o, pos in enumerate(result.obstacles):
        ax.plot(*pos[:2], "ks", ms=8, label="obstacle" if o == 0 else None)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title + " (arrows: velocity / 2 s; circles: c_i / 2)")
    ax.legend(fontsize=7, loc="best")
    return fig


def trajectories(result: SimulationResult, title: str = "Trajectories", marks: int = 18):
    """Figs. 2.3, 2.8, 2.12: x-y paths, with ``marks`` equally spaced time samples."""
    fig, ax = plt.subplots(figsize=(7, 6))
    labels = _labels(result)
    colors = _agent_colors(len(labels))
    idx = np.linspace(0, len(result.t) - 1, marks).round().astype(int)
    for i, lab in enumerate(labels):
        p = result.positions[:, i]
        ax.plot(p[:, 0], p[:, 1], color=colors[i], lw=1, label=f"agent {lab}" if len(labels) <= 12 else None)
        ax.plot(p[idx, 0], p[idx, 1], "o", color=colors[i], ms=3)
    for o, pos in enumerate(result.obstacles):
        ax.plot(*pos[:2], "ks", ms=8, label="obstacle" if o == 0 else None)
        ax.add_patch(plt.Circle(pos[:2], float(result.obstacle_clearance.max()), fill=False, ls="--", color="k"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title} (dots every {result.t[-1] / (marks - 1):.2f} s)")
    if ax.get_legend_handles_labels()[0]:  # agents are labelled up to 12 of them
        ax.legend(fontsize=7, loc="best")
    return fig


#: Up to this many recorded agents Fig. 2.4 shows every pair (S x N x N values); above, a band.
EVERY_PAIR_UP_TO = 10


def nearest_distance_band(result: SimulationResult, block: int = 256) -> np.ndarray:
    """(S, 3): the least, median and greatest over the recorded agents of each one's distance to its
    nearest recorded neighbour, at each sample. O(S N) memory: samples are taken ``block`` at a time."""
    x = result.positions
    S, n = x.shape[:2]
    band = np.empty((S, 3))
    for s0 in range(0, S, block):
        xs = x[s0 : s0 + block]
        idx, dist = nearest_with_distance(xs)
        if dist is None:
            nb = np.take_along_axis(xs, np.where(idx >= 0, idx, 0)[..., None], axis=1)
            dist = np.where(idx >= 0, np.linalg.norm(xs - nb, axis=-1), np.inf)
        band[s0 : s0 + block] = np.stack(
            [np.nanmin(dist, axis=1), np.nanmedian(dist, axis=1), np.nanmax(dist, axis=1)], axis=1
        )
    return band


def _distance_band(result: SimulationResult, title: str):
    """Fig. 2.4 for a large swarm: the band of nearest-neighbour distances, with the security distance."""
    band = nearest_distance_band(result)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.fill_between(result.t, band[:, 0], band[:, 2], color="C0", alpha=0.25, label="least to greatest")
    ax.plot(result.t, band[:, 1], color="C0", lw=1, label="median")
    ax.plot(result.t, band[:, 0], color="C3", lw=1, label="least (the closest pair)")
    ax.axhline(np.min(result.security_distance), color="r", ls="--", lw=1, label="least c_i")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance to the nearest neighbour (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{title} ({result.positions.shape[1]} agents recorded)")
    fig.tight_layout()
    return fig


def relative_distances(result: SimulationResult, title: str = "Relative distances"):
    """Fig. 2.4: each agent's distance to every other agent, with the security distance.

    Above :data:`EVERY_PAIR_UP_TO` recorded agents, the N(N-1) curves (and the S x N x N array
    behind them) give way to the band of each agent's nearest-neighbour distance
    (:func:`nearest_distance_band`): O(S N) memory whatever N.
    """
    if result.positions.shape[1] > EVERY_PAIR_UP_TO:
        return _distance_band(result, title)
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
        ax.set_title(f"agent {i + 1}")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if n <= 6:
            ax.legend(fontsize=6)
    for ax in axes.flat[n:]:
        ax.axis("off")
    fig.supxlabel("t (s)")
    fig.supylabel("distance (m)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _components(result: SimulationResult, data: np.ndarray, ylabel: str, title: str, target: bool):
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True, sharey=True)
    labels = _labels(result)
    colors = _agent_colors(len(labels))
    for d, ax in enumerate(axes):
        for i, lab in enumerate(labels):
            ax.plot(result.t, data[:, i, d], color=colors[i], lw=1, label=f"agent {lab}" if len(labels) <= 12 else None)
        if target:
            if result.targets.ndim == 2:  # one v* for all agents
                ax.plot(result.t, result.target_velocity[:, d], "k--", lw=1, label="v*")
        ax.set_ylabel(f"{ylabel}_{'xyz'[d]}")
        ax.grid(True, alpha=0.3)
    if len(labels) <= 12:
        axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def velocity_components(result: SimulationResult, title: str = "Velocity components"):
    """Figs. 2.5 and 2.9: v_x, v_y, v_z of every agent against the target (dashed)."""
    return _components(result, result.velocities, "v (m/s)", title, target=True)


def control_effort(result: SimulationResult, title: str = "Control u_i/m_i"):
    """Figs. 2.6 and 2.10: the applied acceleration components."""
    return _components(result, result.acceleration, "u/m (m/s^2)", title, target=False)


def lyapunov(result: SimulationResult, title: str = "Artificial potential V_i"):
    """Fig. 2.7: V_i(t) of every agent (log scale)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    labels = _labels(result)
    colors = _agent_colors(len(labels))
    for i, lab in enumerate(labels):
        ax.semilogy(
            result.t,
            np.maximum(result.V[:, i], 1e-12),
            color=colors[i],
            lw=1,
            label=f"agent {lab}" if len(labels) <= 12 else None,
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V_i (m^2/s^2)")
    ax.grid(True, alpha=0.3)
    if len(labels) <= 12:
        ax.legend(fontsize=7, ncol=3)
    ax.set_title(title)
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
    e = result.velocities - target_velocities(result)
    err = np.einsum("snk,snk->sn", e, e)
    err = np.where(np.isnan(err), 0.0, err).max(axis=1)
    dmin = closest_pairs(result)[0] if result.n_agents >= 2 else np.full(len(t), np.nan)
    axes = [fig.add_subplot(grid[1 + r, :]) for r in range(rows)]
    axes[0].semilogy(t, np.maximum(err, 1e-12), lw=1, color="C0")
    axes[0].axhline(result.convergence_tolerance, color="k", ls=":", lw=1, label="eps")
    axes[0].set_ylabel("max |v - v*|^2")
    if shape is not None:
        axes[1].plot(t, shape, lw=1, color="C2")
        axes[1].plot(t, plan.tolerance[tidx], color="k", ls=":", lw=1, label="tolerance")
        axes[1].set_ylabel("formation error (m)")
    axes[-1].plot(t, dmin, lw=1, color="C1")
    axes[-1].axhline(float(np.min(result.security_distance)), color="r", ls="--", lw=1, label="c")
    axes[-1].set_ylabel("min distance (m)")
    axes[-1].set_xlabel("t (s)")
    for ax in axes:
        for _, s in onsets:
            ax.axvline(t[s], color="0.5", ls="--", lw=0.8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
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
    fig.tight_layout()
    return fig


def standard_figures(result: SimulationResult, label: str = "") -> dict:
    """The figures ``swarmfield run --out`` writes, by file stem."""
    prefix = f"{label}: " if label else ""
    figures = {
        "initial": initial_configuration(result, prefix + "initial configuration"),
        "trajectories": trajectories(result, prefix + "trajectories"),
        "distances": relative_distances(result, prefix + "relative distances"),
        "velocities": velocity_components(result, prefix + "velocity components"),
        "control": control_effort(result, prefix + "control u_i/m_i"),
    }
    if result.scenario.controller.law == "thesis":  # V_i (Eq. 2.44) exists for the thesis's law only
        figures["potential"] = lyapunov(result, prefix + "artificial potential V_i")
    if len(result.scenario.targets) > 1 or result.formation is not None:
        figures["commands"] = command_timeline(result, prefix + "command timeline")
    return figures


def rmin_curve(curves: dict, security_distance: float = 1.0, title: str = "Minimum distance against start radius"):
    """Minimum pairwise distance of each run against its start radius, one line per label.

    ``curves`` maps a label to an :class:`~swarmfield.studies.rmin.RminResult`.
    """
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, res in curves.items():
        line = ax.plot(res.radii, res.min_distance, lw=1.2, label=f"{label} (r_min = {res.r_min} m)")[0]
        if res.r_min is not None:
            ax.axvline(res.r_min, color=line.get_color(), ls=":", lw=1)
    ax.axhline(security_distance, color="r", ls="--", lw=1, label="security distance")
    ax.set_xlabel("start radius r (m)")
    ax.set_ylabel("min pairwise distance (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    """Write ``fig`` as PNG and close it."""
    fig.savefig(path, dpi=110)
    plt.close(fig)

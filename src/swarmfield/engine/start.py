"""Warnings about a start that is already a violation: agents inside each other's security distance,
or inside an obstacle's clearance, at t = 0.

Such a start is legal (a study may want it) but every safety metric then reports a violation at
t = 0 that no law caused, so the run says so on stderr (:class:`StartWarning`) instead of leaving
the user to find it in the numbers.
"""

from __future__ import annotations

import warnings

import numpy as np

from swarmfield.errors import SwarmfieldWarning

__all__ = ["StartWarning", "start_problems", "warn_about_start"]


class StartWarning(SwarmfieldWarning):
    """The start is already a violation (printed by the CLI as one line on stderr)."""


def start_problems(x, c, b, obstacles, geometry=None) -> list[str]:
    """What is wrong with the start ``x`` (N, 3), one sentence each (at most two: pairs, obstacles).

    Parameters
    ----------
    x : (N, 3) start positions, m.
    c, b : (N,) security distances and obstacle clearances, m.
    obstacles : (M, 3) point obstacles, m; ``geometry`` the shaped ones (or None).
    """
    out = []
    n = len(x)
    if n >= 2:
        from scipy.spatial import cKDTree  # lazy: the start of every process

        pairs = cKDTree(x).query_pairs(r=float(np.max(c)), output_type="ndarray")
        if len(pairs):
            d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
            bad = d < np.maximum(c[pairs[:, 0]], c[pairs[:, 1]])
            if bad.any():
                k = np.flatnonzero(bad)[np.argmin(d[bad])]
                i, j = (int(v) for v in pairs[k])
                out.append(
                    f"{int(bad.sum())} pair(s) of agents start inside their security distance (closest: agents "
                    f"{i} and {j}, {d[k]:.4g} m apart, 0-based): a violation at t = 0"
                )
    if len(obstacles) or geometry is not None:
        if geometry is not None:
            dist = geometry.distances(x[None])[0]
        else:
            r = x[:, None, :] - obstacles[None]
            dist = np.sqrt(np.einsum("nmk,nmk->nm", r, r))
        inside = dist < b[:, None]
        if inside.any():
            i, m = (int(v) for v in np.argwhere(inside)[0])
            out.append(
                f"{int(inside.any(axis=1).sum())} agent(s) start inside an obstacle's clearance (first: agent {i}, "
                f"{dist[i, m]:.4g} m from obstacle {m}): a violation at t = 0"
            )
    return out


def warn_about_start(x, c, b, obstacles, geometry=None) -> None:
    """:func:`start_problems` as :class:`StartWarning` s."""
    for text in start_problems(x, c, b, obstacles, geometry):
        warnings.warn(text, StartWarning, stacklevel=3)

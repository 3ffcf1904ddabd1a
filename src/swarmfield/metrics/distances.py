"""Distances: between agents (closest approach, security violations) and to obstacles (Eqs. 2.3, 2.43).

Evaluated at the recorded samples, so a closest approach between two samples is missed by at
most O(|relative acceleration| dt^2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from swarmfield.sensing.obstacles import ObstacleGeometry

if TYPE_CHECKING:
    from swarmfield.results.result import SimulationResult

__all__ = [
    "pairwise_distances",
    "closest_pairs",
    "closest_pairs_of",
    "MinDistance",
    "min_distance",
    "Violation",
    "security_violation",
    "min_obstacle_distance",
    "obstacle_violation",
]


def pairwise_distances(result: SimulationResult) -> np.ndarray:
    """(S, N, N) distances between agents at every sample, m; inf on the diagonal."""
    x = result.positions
    diff = x[:, :, None, :] - x[:, None, :, :]
    d = np.sqrt(np.einsum("sijk,sijk->sij", diff, diff))
    n = x.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


@njit(cache=True)
def _closest_compiled(x, c):  # pragma: no cover - compiled
    S, N, _ = x.shape
    dmin = np.empty(S)
    ii = np.empty(S, dtype=np.int64)
    jj = np.empty(S, dtype=np.int64)
    bad = np.zeros((N, N), dtype=np.bool_)
    for s in range(S):
        best = np.inf
        bi = 0
        bj = 1
        for i in range(N):
            for j in range(i + 1, N):
                r0 = x[s, i, 0] - x[s, j, 0]
                r1 = x[s, i, 1] - x[s, j, 1]
                r2 = x[s, i, 2] - x[s, j, 2]
                d = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
                if d < best:
                    best = d
                    bi = i
                    bj = j
                if d < max(c[i], c[j]):
                    bad[i, j] = True
                    bad[j, i] = True
        dmin[s] = best
        ii[s] = bi
        jj[s] = bj
    return dmin, ii, jj, bad


def closest_pairs_of(x: np.ndarray, c: np.ndarray):
    """:func:`closest_pairs` of positions ``x`` (S, N, 3) with security distances ``c`` (N,)."""
    return _closest_compiled(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(c, dtype=np.float64))


def closest_pairs(result: SimulationResult):
    """Per-sample closest pair, and which pairs ever broke their security distance.

    Returns
    -------
    dmin : (S,) least pairwise distance at each sample, m.
    i, j : (S,) the pair at each sample (i < j; ties to the first in row order).
    bad : (N, N) bool, symmetric: pair ever closer than max(c_i, c_j).
    """
    return closest_pairs_of(result.positions, result.security_distance)


@dataclass(frozen=True)
class MinDistance:
    """Closest approach of two agents: ``distance`` (m) at ``time`` (s) between ``pair``."""

    distance: float | None
    time: float | None
    pair: tuple[int, int] | None


def min_distance(result: SimulationResult) -> MinDistance:
    """Minimum pairwise distance over the run, with its time and pair (i < j).

    For a single agent all three are ``None``.
    """
    if result.n_agents < 2:
        return MinDistance(None, None, None)
    dmin, i, j, _ = closest_pairs(result)
    s = int(np.argmin(dmin))
    if not np.isfinite(dmin[s]):  # never two agents present at once (vanished ones are NaN)
        return MinDistance(None, None, None)
    return MinDistance(float(dmin[s]), float(result.t[s]), (int(min(i[s], j[s])), int(max(i[s], j[s]))))


@dataclass(frozen=True)
class Violation:
    """Whether a constraint was ever broken, first when, and by which pairs or agents."""

    violated: bool
    first_time: float | None
    pairs: list[tuple[int, int]]


def security_violation(result: SimulationResult) -> Violation:
    """Any pair ever closer than its security distance (Eq. 2.3, reading R6, docs/method.md).

    With per-agent c_i, the pair (i, j) is in violation when its distance is
    below max(c_i, c_j): one of the two agents' constraints is broken.
    """
    if result.n_agents < 2:
        return Violation(False, None, [])
    _, _, _, bad = closest_pairs(result)
    if not bad.any():
        return Violation(False, None, [])
    i, j = np.nonzero(np.triu(bad, 1))
    pairs = [(int(a), int(b)) for a, b in zip(i, j)]
    # First time: the earliest sample at which any offending pair is inside.
    x = result.positions
    c = result.security_distance
    first = None
    for a, b in pairs:
        r = x[:, a] - x[:, b]
        inside = np.flatnonzero(np.sqrt(np.einsum("sk,sk->s", r, r)) < max(c[a], c[b]))
        if len(inside) and (first is None or inside[0] < first):
            first = int(inside[0])
    return Violation(True, float(result.t[first]), pairs)


def _obstacle_distances(result: SimulationResult) -> np.ndarray:
    """(S, N, M) distance of every agent to every obstacle's surface (:mod:`swarmfield.obstacles`)."""
    scn = result.scenario
    if scn is not None and scn.shaped_obstacles:
        return ObstacleGeometry.of(scn.obstacles).distances(result.positions)
    diff = result.positions[:, :, None, :] - result.obstacles[None, None, :, :]
    return np.sqrt(np.einsum("snmk,snmk->snm", diff, diff))


def min_obstacle_distance(result: SimulationResult) -> float | None:
    """Least distance from any agent to any obstacle over the run, m (None without obstacles)."""
    if len(result.obstacles) == 0:
        return None
    d = _obstacle_distances(result)
    d = d[np.isfinite(d)]  # vanished agents are NaN
    return float(d.min()) if d.size else None


def obstacle_violation(result: SimulationResult) -> Violation:
    """Any agent ever closer than its clearance b_i to an obstacle (Eq. 2.43).

    ``pairs`` lists (agent, obstacle).
    """
    if len(result.obstacles) == 0:
        return Violation(False, None, [])
    d = _obstacle_distances(result)
    bad = d < result.obstacle_clearance[None, :, None]
    if not bad.any():
        return Violation(False, None, [])
    first = int(np.argmax(bad.any(axis=(1, 2))))
    i, o = np.nonzero(bad.any(axis=0))
    return Violation(True, float(result.t[first]), sorted(zip(map(int, i), map(int, o))))

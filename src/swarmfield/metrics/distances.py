"""Distances: between agents (closest approach, security violations) and to obstacles (Eqs. 2.3, 2.43).

Evaluated at the samples t_n, so a closest approach between two samples can be missed by up to
|v_i - v_j| dt / 2 (a fast pass with a large dt); :mod:`swarmfield.metrics.swept` measures along
each step's chord and reports ``swept_min_distance`` and ``swept_violation`` beside these. The least pairwise distance at a sample is the least distance
to a nearest neighbour; the pairs closer than max(c_i, c_j) (reading R6, docs/method.md) are
found exactly from the agents whose nearest neighbour is inside their own c_i
(:func:`~swarmfield.metrics.sample.violating_pairs_of`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from swarmfield.metrics.base import Metric, MetricContext, context_of_record, evaluate_record
from swarmfield.metrics.sample import Samples

if TYPE_CHECKING:
    from swarmfield.record.result import SimulationResult

__all__ = [
    "LeastPair",
    "PairSets",
    "ClosestApproach",
    "SecurityViolations",
    "ObstacleClearance",
    "pairwise_distances",
    "closest_pairs",
    "MinDistance",
    "min_distance",
    "Violation",
    "security_violation",
    "min_obstacle_distance",
    "obstacle_violation",
]


class LeastPair:
    """Per swarm, the least distance of a pair seen so far: its value, its time and the pair (i < j)."""

    def __init__(self, B: int):
        self.best = np.full(B, np.inf)
        self.time = np.full(B, np.nan)
        self.pair = np.full((B, 2), -1)

    def offer(self, b: int, d: float, t: float, i: int, j: int) -> None:
        """Keep (d, t, (i, j)) for swarm b if d is below the least so far."""
        if d < self.best[b]:
            self.best[b], self.time[b], self.pair[b] = d, t, sorted((int(i), int(j)))

    def values(self, b: int, prefix: str) -> dict:
        """``{prefix}``, ``{prefix}_time`` and ``{prefix}_pair`` of swarm b (None before any pair)."""
        if not np.isfinite(self.best[b]):
            return {prefix: None, f"{prefix}_time": None, f"{prefix}_pair": None}
        return {
            prefix: float(self.best[b]),
            f"{prefix}_time": float(self.time[b]),
            f"{prefix}_pair": [int(p) for p in self.pair[b]],
        }


class PairSets:
    """Per swarm, a set of pair keys (lo * N + hi), kept as one sorted array of b * N^2 + key for
    the whole batch: a block's new pairs join in one union, not one per swarm (a batch of 128
    small swarms made 128 unions at every block)."""

    def __init__(self, N: int):
        self.span = N * N
        self.keys = np.zeros(0, dtype=np.int64)

    def add(self, b: np.ndarray, keys: np.ndarray) -> None:
        """Add pair ``keys`` of swarms ``b`` (arrays of the same length)."""
        if len(keys):
            self.keys = np.union1d(self.keys, np.asarray(b, dtype=np.int64) * self.span + keys)

    def of(self, b: int) -> np.ndarray:
        """Swarm b's keys, in order."""
        lo, hi = np.searchsorted(self.keys, [b * self.span, (b + 1) * self.span])
        return self.keys[lo:hi] - b * self.span


class ClosestApproach(Metric):
    """``min_distance`` (m), ``min_distance_time`` (s), ``min_distance_pair`` (i < j): the least
    pairwise distance over the run (None for fewer than two agents present at once)."""

    keys = ("min_distance", "min_distance_time", "min_distance_pair")
    quantities = {
        "min_distance": ("least pairwise distance", "m"),
        "min_distance_time": ("time of the least distance", "s"),
    }
    table = {k: k for k in keys}
    structured = frozenset({"min_distance_pair"})

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.least = LeastPair(ctx.B)

    def update(self, s: Samples) -> None:
        if self.ctx.N < 2:
            return
        d = s.nearest_distance  # (S, B, N)
        k = np.argmin(d, axis=2)  # first agent of the closest pair at each sample
        dk = np.take_along_axis(d, k[..., None], axis=2)[..., 0]  # (S, B)
        first = np.argmin(dk, axis=0)  # the earliest sample of the block's least
        for b in np.flatnonzero(dk[first, np.arange(s.x.shape[1])] < self.least.best):
            at = int(first[b])
            i, j = int(k[at, b]), int(s.nearest[at, b, k[at, b]])
            if s.ids is not None:
                i, j = int(s.ids[i]), int(s.ids[j])
            self.least.offer(b, dk[at, b], s.t[at], i, j)

    def result(self, b: int, ids=None) -> dict:
        return self.least.values(b, "min_distance")


class SecurityViolations(Metric):
    """``security_violation``: some pair ever closer than max(c_i, c_j) (Eq. 2.3, reading R6);
    ``first_violation_time`` (s); ``violating_pairs``: every such pair, [i, j] with i < j;
    ``security_margin`` (m): the least over the samples of min_ij (d_ij - max(c_i, c_j)), negative
    exactly when there is a violation (None for fewer than two agents present at once).

    The margin needs only each agent's nearest neighbour: it equals min_i (d_i,nn - c_i), because
    d_ij - max(c_i, c_j) >= d_i,nn - c_i for the i of the pair with the larger c, and
    d_i,nn - c_i >= d_ij - max(c_i, c_j) for j the nearest neighbour of i. It is the robustness that
    ``swarmfield falsify`` drives down by default (docs/studies.md).
    """

    keys = ("security_violation", "first_violation_time", "violating_pairs", "security_margin")
    quantities = {
        "security_violation": ("security violation", "fraction of runs"),
        "first_violation_time": ("first violation", "s"),
        "violating_pairs": ("violating pairs", "count"),
        "security_margin": ("security margin, least of d_ij - c", "m"),
    }
    table = {k: k for k in keys}
    structured = frozenset({"violating_pairs"})
    flags = frozenset({"security_violation"})

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.margin = np.full(ctx.B, np.inf)
        self.first = np.full(ctx.B, np.nan)
        # pairs as keys lo * N + hi, kept unique (vectorised: a jam can hold millions)
        self.pairs = PairSets(ctx.N)

    def update(self, s: Samples) -> None:
        if self.ctx.N < 2:
            return
        self.margin = np.minimum(self.margin, (s.nearest_distance - s.c[None]).min(axis=(0, 2)))
        hit = s.inside.any(axis=2)  # (S, B)
        now = hit.any(axis=0)
        if not now.any():
            return
        new = now & np.isnan(self.first)
        self.first[new] = s.t[np.argmax(hit, axis=0)[new]]
        self.pairs.add(s.pairs[:, 1], s.pairs[:, 2])

    def result(self, b: int, ids=None) -> dict:
        violated = not np.isnan(self.first[b])
        N = self.ctx.N
        return {
            "security_violation": violated,
            "first_violation_time": float(self.first[b]) if violated else None,
            "violating_pairs": [[int(k // N), int(k % N)] for k in self.pairs.of(b)],
            "security_margin": float(self.margin[b]) if np.isfinite(self.margin[b]) else None,
        }

    @classmethod
    def columns(cls, values: dict) -> dict:
        return {
            "violating_pairs": len(values["violating_pairs"]),
            "first_violation_time": values["first_violation_time"],
            "security_margin": values["security_margin"],
        }


class ObstacleClearance(Metric):
    """``min_obstacle_distance`` (m, None without obstacles) and ``obstacle_violation``: some agent
    ever closer than its clearance b_i to an obstacle's surface (Eq. 2.43); ``obstacle_margin`` (m,
    None without obstacles): the least over the samples of (distance to the surface - b_i),
    negative exactly when there is a violation."""

    keys = ("min_obstacle_distance", "obstacle_violation", "obstacle_margin")
    quantities = {
        "min_obstacle_distance": ("least distance to an obstacle", "m"),
        "obstacle_violation": ("obstacle violation", "fraction of runs"),
        "obstacle_margin": ("obstacle margin", "m"),
    }
    table = {k: k for k in keys}
    flags = frozenset({"obstacle_violation"})

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.margin = np.full(ctx.B, np.inf)
        self.least = np.full(ctx.B, np.inf)
        self.first = np.full(ctx.B, np.nan)
        self.hits = [set() for _ in range(ctx.B)]  # (agent, obstacle) pairs in violation

    def distances(self, x: np.ndarray) -> np.ndarray:
        """(S, B, N, M) distance of every agent to every obstacle's surface; inf for vanished agents."""
        S, B, N, _ = x.shape
        if self.ctx.geometry is not None:
            d = self.ctx.geometry.distances(x.reshape(S * B, N, 3)).reshape(S, B, N, -1)
        else:
            r = x[..., None, :] - self.ctx.obstacles
            d = np.sqrt(np.einsum("sbnmk,sbnmk->sbnm", r, r))
        return np.where(np.isnan(d), np.inf, d)

    def update(self, s: Samples) -> None:
        if not len(self.ctx.obstacles):
            return
        d = self.distances(s.x)
        self.least = np.minimum(self.least, d.min(axis=(0, 2, 3)))
        self.margin = np.minimum(self.margin, (d - s.b[None, :, :, None]).min(axis=(0, 2, 3)))
        bad = d < s.b[None, :, :, None]
        for si, b in zip(*np.nonzero(bad.any(axis=(2, 3)))):
            if np.isnan(self.first[b]):
                self.first[b] = s.t[si]
            agents, obstacles = np.nonzero(bad[si, b])
            if s.ids is not None:
                agents = s.ids[agents]
            self.hits[b].update(zip(agents.tolist(), obstacles.tolist()))

    def result(self, b: int, ids=None) -> dict:
        has = len(self.ctx.obstacles) and np.isfinite(self.least[b])
        return {
            "min_obstacle_distance": float(self.least[b]) if has else None,
            "obstacle_violation": not np.isnan(self.first[b]),
            "obstacle_margin": float(self.margin[b]) if has else None,
        }

    def violation(self, b: int) -> Violation:
        """The violation of swarm b with its first time and (agent, obstacle) pairs."""
        hit = not np.isnan(self.first[b])
        return Violation(hit, float(self.first[b]) if hit else None, sorted(self.hits[b]))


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


def closest_pairs(result: SimulationResult):
    """Per-sample closest pair, and which pairs ever broke their security distance.

    Returns
    -------
    dmin : (S,) least pairwise distance at each sample, m.
    i, j : (S,) the pair at each sample (i < j; ties to the first in row order).
    bad : (N, N) bool, symmetric: pair ever closer than max(c_i, c_j).
    """
    x = np.ascontiguousarray(result.positions, dtype=np.float64)
    return _closest_compiled(x, np.ascontiguousarray(result.security_distance, dtype=np.float64))


@dataclass(frozen=True)
class MinDistance:
    """Closest approach of two agents: ``distance`` (m) at ``time`` (s) between ``pair``."""

    distance: float | None
    time: float | None
    pair: tuple[int, int] | None


def min_distance(result: SimulationResult) -> MinDistance:
    """:class:`ClosestApproach` of a whole record (all three None for fewer than two agents)."""
    s = evaluate_record(result, ["min_distance"])
    pair = None if s.min_distance_pair is None else tuple(s.min_distance_pair)
    return MinDistance(s.min_distance, s.min_distance_time, pair)


@dataclass(frozen=True)
class Violation:
    """Whether a constraint was ever broken, first when, and by which pairs or agents."""

    violated: bool
    first_time: float | None
    pairs: list[tuple[int, int]]


def security_violation(result: SimulationResult) -> Violation:
    """:class:`SecurityViolations` of a whole record."""
    s = evaluate_record(result, ["security_violation"])
    return Violation(s.security_violation, s.first_violation_time, [tuple(p) for p in s.violating_pairs])


def min_obstacle_distance(result: SimulationResult) -> float | None:
    """Least distance from any agent to any obstacle over a whole record, m (None without obstacles)."""
    return evaluate_record(result, ["obstacle_clearance"]).min_obstacle_distance


def obstacle_violation(result: SimulationResult) -> Violation:
    """Any agent ever closer than its clearance b_i to an obstacle (Eq. 2.43); ``pairs`` lists (agent, obstacle)."""
    metric = ObstacleClearance(context_of_record(result))
    metric.update(Samples.of_record(result))
    return metric.violation(0)

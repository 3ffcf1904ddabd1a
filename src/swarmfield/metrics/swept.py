"""Distances between samples: the closest approach of every pair along each step's chord.

The sampled metrics (:mod:`swarmfield.metrics.distances`) look at t_n only, so two agents that
pass each other between two samples are missed by up to |v_i - v_j| dt / 2: at 20 m/s of closing
speed and dt = 0.1 s, a pass 0.5 m apart inside c = 1 m reports no violation. Here each agent
moves along the straight segment (chord) from x_i(t_n) to x_i(t_n+1), and each pair's least
distance over the step is exact for those chords:

    r(s) = r_n + s (r_n+1 - r_n),  s in [0, 1],  s* = clip(-r_n . dr / |dr|^2, 0, 1).

The chord differs from the flown path by O(|a| dt^2), so ``swept_min_distance`` is exact to that
order, and never above ``min_distance``. Candidate pairs only: a pair whose chord approach can
beat m (the step's least endpoint distance) or c_max is within m + 2 D, or c_max + 2 D, at t_n,
where D is the step's largest displacement of one agent (|dr| <= 2 D); found with a compiled cell
list on the agents whose nearest neighbour is that close above :data:`BRUTE_FORCE_UP_TO` agents
(:func:`~swarmfield.sensing.cells.pairs_within`), by all pairs below; either way one compiled
scan of the pairs, the least taken first in step order, then (i, j) order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.metrics.base import Metric, MetricContext
from swarmfield.metrics.distances import LeastPair
from swarmfield.metrics.sample import Samples
from swarmfield.runtime import kernel_args, threads_for
from swarmfield.sensing.cells import pairs_within

__all__ = ["SweptApproach", "chord_approach", "BRUTE_FORCE_UP_TO"]

#: Up to this many agents every pair is tried at every step (vectorised); above, a k-d tree.
BRUTE_FORCE_UP_TO = 48


def chord_approach(r0: np.ndarray, r1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least |r| along the chords from r0 to r1 (..., 3), and where (s in [0, 1])."""
    dr = r1 - r0
    dd = np.einsum("...k,...k->...", dr, dr)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(dd > 0, np.clip(-np.einsum("...k,...k->...", r0, dr) / dd, 0.0, 1.0), 0.0)
    r = r0 + s[..., None] * dr
    return np.sqrt(np.einsum("...k,...k->...", r, r)), s


@njit(cache=True)
def _chord_scan_of_swarm(b, x, pairs, least, at_n, at_k, at_s, margin):  # pragma: no cover - compiled
    """:func:`_chord_scan` of swarm b, ``pairs`` (pi, pj, thr, bad).

    Called from the parallel loop, not inlined into it: there, writes through a tuple of arrays
    (``bad``) were lost (numba 0.68); a call of its own keeps them, at one call per swarm."""
    pi, pj, thr, bad = pairs
    S = x.shape[0] - 1
    P = pi.shape[0]
    for n in range(S):
        for k in range(P):
            i = pi[k]
            j = pj[k]
            a0 = x[n, b, i, 0] - x[n, b, j, 0]
            a1 = x[n, b, i, 1] - x[n, b, j, 1]
            a2 = x[n, b, i, 2] - x[n, b, j, 2]
            d0 = (x[n + 1, b, i, 0] - x[n + 1, b, j, 0]) - a0
            d1 = (x[n + 1, b, i, 1] - x[n + 1, b, j, 1]) - a1
            d2 = (x[n + 1, b, i, 2] - x[n + 1, b, j, 2]) - a2
            dd = d0 * d0 + d1 * d1 + d2 * d2
            s = 0.0
            if dd > 0:
                s = -(a0 * d0 + a1 * d1 + a2 * d2) / dd
                s = s if math.isnan(s) else min(max(s, 0.0), 1.0)
            r0 = a0 + s * d0
            r1 = a1 + s * d1
            r2 = a2 + s * d2
            d = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if math.isnan(d):
                d = math.inf
            if d < least[b]:
                least[b] = d
                at_n[b] = n
                at_k[b] = k
                at_s[b] = s
            margin[b] = min(margin[b], d - thr[b, k])
            if d < thr[b, k]:
                bad[b, k] = True


@njit(cache=True, parallel=True)
def _chord_scan_of_swarms(x, pairs, least, at_n, at_k, at_s, margin):  # pragma: no cover - compiled
    for b in prange(x.shape[1]):
        _chord_scan_of_swarm(np.int64(b), x, pairs, least, at_n, at_k, at_s, margin)


def _chord_scan(x, pi, pj, thr, bad):
    """:func:`chord_approach` of every pair (pi, pj) of every swarm over every step of x (S + 1, B, N, 3).

    Per swarm: the least chord distance (the first in step order, then pair order: numpy's argmin
    over (steps, pairs)), its step, pair and s, and the least of d - thr (thr (B, P): max(c_i, c_j));
    ``bad`` (B, P) is set where d < thr at some step. A NaN distance (a vanished agent) counts as
    no pair (inf). The same arithmetic as :func:`chord_approach`, in one pass and no temporaries;
    the swarms in parallel when there is enough work (a batch of small swarms, a block of steps).
    """
    B = x.shape[1]
    least = np.full(B, np.inf)
    at_n = np.full(B, -1, dtype=np.int64)
    at_k = np.full(B, -1, dtype=np.int64)
    at_s = np.zeros(B)
    margin = np.full(B, np.inf)
    work = B * (x.shape[0] - 1) * len(pi) if B > 1 else 0  # one swarm: nothing to share out
    with threads_for(work):
        x_, *pairs = kernel_args((x, pi, pj, thr, bad))
        _chord_scan_of_swarms(x_, tuple(pairs), least, at_n, at_k, at_s, margin)
    return least, at_n, at_k, at_s, margin


@njit(cache=True)
def _candidates(x0, x1, nd0, c):  # pragma: no cover - compiled
    """R of the module docstring and the agents (finite at both ends) whose nearest neighbour is
    within R at t_n, in one pass: R = max(least nearest distance, max c) + 2 D (-1: fewer than two)."""
    N = x0.shape[0]
    ok = np.empty(N, dtype=np.bool_)
    count = 0
    D2 = 0.0
    nd_min = math.inf
    for i in range(N):
        good = True
        for d in range(3):
            if not (math.isfinite(x0[i, d]) and math.isfinite(x1[i, d])):
                good = False
        ok[i] = good
        if good:
            count += 1
            e0, e1, e2 = x1[i, 0] - x0[i, 0], x1[i, 1] - x0[i, 1], x1[i, 2] - x0[i, 2]
            D2 = max(D2, e0 * e0 + e1 * e1 + e2 * e2)
            nd_min = min(nd_min, nd0[i])
    if count < 2:
        return -1.0, np.zeros(0, dtype=np.int64)
    radius = max(nd_min, np.max(c)) + 2.0 * math.sqrt(D2)
    near = np.empty(count, dtype=np.int64)
    M = 0
    for i in range(N):
        if ok[i] and nd0[i] <= radius:
            near[M] = i
            M += 1
    return radius, near[:M]


class SweptApproach(Metric):
    """``swept_min_distance`` (m), ``swept_min_distance_time`` (s) and ``_pair``: the least distance of
    any pair along the steps' chords; ``swept_violation`` and ``swept_violating_pairs``: the pairs
    closer than max(c_i, c_j) at some point of a step (reading R6), which the samples may miss;
    ``swept_margin`` (m): the least along the chords of d_ij - max(c_i, c_j), negative exactly when
    ``swept_violation``. Unlike the sampled ``security_margin`` it is continuous in the start (a
    sampled minimum jumps by up to |v_i - v_j| dt / 2 as the closest approach slides between
    samples), which is why ``swarmfield falsify`` minimises it."""

    keys = (
        "swept_min_distance",
        "swept_min_distance_time",
        "swept_min_distance_pair",
        "swept_violation",
        "swept_violating_pairs",
        "swept_margin",
    )
    quantities = {
        "swept_min_distance": ("least pairwise distance along each step", "m"),
        "swept_min_distance_time": ("time of the least swept distance", "s"),
        "swept_violation": ("swept violation", "fraction of runs"),
        "swept_violating_pairs": ("swept violating pairs", "count"),
        "swept_margin": ("swept security margin", "m"),
    }
    table = {k: k for k in keys}
    structured = frozenset({"swept_min_distance_pair", "swept_violating_pairs"})
    flags = frozenset({"swept_violation"})

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        self.least = LeastPair(ctx.B)
        self.margin = np.full(ctx.B, np.inf)
        # every pair (i < j) of a small swarm, made once rather than at every step
        self.all_pairs = np.triu_indices(ctx.N, 1) if ctx.N <= BRUTE_FORCE_UP_TO else None
        self.pairs: list[set] = [set() for _ in range(ctx.B)]
        self.prev: tuple | None = None  # the last sample: (t, x (B, N, 3), nearest distances (B, N) or None)

    def permute(self, perm: np.ndarray) -> None:
        if self.prev is not None:
            t, x, nd = self.prev
            self.prev = (t, x[:, perm], None if nd is None else nd[:, perm])

    def update(self, s: Samples) -> None:
        if self.ctx.N < 2:
            return
        large = self.all_pairs is None
        t, x = np.asarray(s.t, dtype=np.float64), s.x
        nd = s.nearest_distance if large else None  # (S, B, N): only agents this close can pair up
        if self.prev is not None:  # the step from the last block's last sample to this block's first
            t, x = np.concatenate([[self.prev[0]], t]), np.concatenate([self.prev[1][None], x])
            nd = None if nd is None else np.concatenate([self.prev[2][None], nd])
        self.prev = (float(t[-1]), x[-1], None if nd is None else nd[-1])
        if len(t) < 2:
            return
        if not large:
            self._all_pairs(t, x, s.c, s.ids)
            return
        for b in range(x.shape[1]):
            for n in range(len(t) - 1):
                self._tree_step(b, t[n], t[n + 1], x[n, b], x[n + 1, b], nd[n, b], s.c[b], s.ids)

    def _all_pairs(self, t, x, c, ids) -> None:
        """Every pair of every swarm at every step of ``x`` (S, B, N, 3), in one compiled pass."""
        i, j = self.all_pairs
        B = x.shape[1]
        threshold = np.ascontiguousarray(np.maximum(c[:, i], c[:, j]), dtype=np.float64)  # (B, P)
        bad = np.zeros((B, len(i)), dtype=np.bool_)
        least, at_n, at_k, at_s, margin = _chord_scan(np.ascontiguousarray(x, dtype=np.float64), i, j, threshold, bad)
        label = (lambda a: a) if ids is None else (lambda a: ids[a])
        self.margin = np.minimum(self.margin, margin)
        for b in np.flatnonzero(least < self.least.best):
            n, k = int(at_n[b]), int(at_k[b])
            when = t[n] + at_s[b] * (t[n + 1] - t[n])
            self.least.offer(int(b), least[b], when, label(i[k]), label(j[k]))
        for b in np.flatnonzero(bad.any(axis=1)):
            lo = np.minimum(label(i[bad[b]]), label(j[bad[b]]))
            hi = np.maximum(label(i[bad[b]]), label(j[bad[b]]))
            self.pairs[int(b)].update(zip(lo.tolist(), hi.tolist()))

    def _tree_step(self, b, t0, t1, x0, x1, nd0, c, ids) -> None:
        """One step of a large swarm: the candidate pairs from a cell list (see the module docstring).

        A pair within R of each other at t_n has both agents' nearest-neighbour distances below R,
        so the cells hold those agents only (in a spread-out swarm, a few); the pairs, in (i, j)
        order, then go through the all-pairs scan (:func:`_chord_scan`), so ties go to the first.
        """
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        radius, near = _candidates(x0, np.ascontiguousarray(x1, dtype=np.float64),
                                   np.ascontiguousarray(nd0, dtype=np.float64), np.ascontiguousarray(c, dtype=np.float64))  # fmt: skip
        if radius < 0:
            return
        i, j = pairs_within(x0, near, radius)
        if not len(i):
            return
        # the scan reads the candidates' chords only: their two ends, indexed by place in ``near``
        x = np.ascontiguousarray(np.stack([x0[near], x1[near]])[:, None], dtype=np.float64)
        threshold = np.ascontiguousarray(np.maximum(c[i], c[j])[None], dtype=np.float64)
        bad = np.zeros((1, len(i)), dtype=np.bool_)
        at = np.searchsorted(near, i), np.searchsorted(near, j)  # near is ascending and holds both
        least, _, at_k, at_s, margin = _chord_scan(x, *at, threshold, bad)
        label = (lambda a: a) if ids is None else (lambda a: ids[a])
        self.margin[b] = min(self.margin[b], float(margin[0]))
        if least[0] < self.least.best[b]:
            k = int(at_k[0])
            self.least.offer(int(b), float(least[0]), t0 + at_s[0] * (t1 - t0), int(label(i[k])), int(label(j[k])))
        if bad.any():
            bi, bj = label(i[bad[0]]), label(j[bad[0]])
            self.pairs[int(b)].update(zip(np.minimum(bi, bj).tolist(), np.maximum(bi, bj).tolist()))

    def result(self, b: int, ids=None) -> dict:
        pairs = [list(p) for p in sorted(self.pairs[b])]
        return {
            **self.least.values(b, "swept_min_distance"),
            "swept_violation": bool(pairs),
            "swept_violating_pairs": pairs,
            "swept_margin": float(self.margin[b]) if np.isfinite(self.margin[b]) else None,
        }

    @classmethod
    def columns(cls, values: dict) -> dict:
        return {
            "swept_min_distance": values["swept_min_distance"],
            "swept_violating_pairs": len(values["swept_violating_pairs"]),
            "swept_margin": values["swept_margin"],
        }

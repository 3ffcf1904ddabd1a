"""An exact nearest-neighbour index for large swarms: a uniform cell list (numba).

Agents are binned into cubic cells of side h over the swarm's bounding box
and sorted by cell (a counting sort), z fastest, so that the cells of one
(x, y) column are contiguous in memory. A query scans cubes of cells of
growing half-width k = 1, 2, ... around the agent's own cell and stops as
soon as its best squared distance is below (k h - 2 delta)^2: every agent
not yet scanned is in a cell more than k cells away along some axis, so at
least k h - 2 delta away, where delta bounds how far any agent has moved
since it was binned (0 for a fresh index). The result is therefore exact,
ties going to the lowest index, for any h and delta; they only set the
speed. An agent far from everyone else (more shells than agents) is
answered by a plain scan.

The cell side defaults to (volume / N)^(1/d) over the d axes along which
the swarm has any extent (about one agent per cell for a uniform swarm on a
line, in a plane or in a volume), enlarged where needed so that there are
at most 8 N + 64 cells. Clustered swarms stay exact but slow down, since
their cells hold many agents.

The k nearest (a query, and a tracker that re-uses its candidate lists) are in
:mod:`swarmfield.sensing.k_nearest`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.runtime import threads_for

#: About the candidates one agent's nearest-neighbour query scans: its work, for :func:`threads_for`.
WORK_PER_AGENT = 8

__all__ = [
    "WORK_PER_AGENT",
    "CellList",
    "build_index",
    "query_nearest",
    "pairs_within",
    "cell_size",
    "Index",
    "NeighbourTracker",
]


@njit(cache=True)
def cell_size(x):  # pragma: no cover - compiled
    """Default cell side (m) for positions ``x`` (N, 3): about one agent per cell."""
    n = x.shape[0]
    vol = 1.0
    dims = 0
    for d in range(3):
        lo = np.inf
        hi = -np.inf
        for i in range(n):
            v = x[i, d]
            lo = min(lo, v)
            hi = max(hi, v)
        ext = hi - lo
        if ext > 0.0 and math.isfinite(ext):
            vol *= ext
            dims += 1
    if dims == 0 or n < 2:
        return 1.0
    h = (vol / n) ** (1.0 / dims)
    if not (h > 0.0 and math.isfinite(h)):
        return 1.0
    return h


@njit(cache=True, parallel=True)
def build_index(x, h):  # pragma: no cover - compiled
    """Bin ``x`` (N, 3) into cells of side about ``h`` (enlarged to cap the cell count).

    Returns ``cell`` (N,) int64 linear cell of each agent, ``order`` (N,)
    agent indices sorted by cell (ascending index within a cell), ``start``
    (C + 1,) offsets into ``order``, ``lo`` (3,) the grid origin, ``dims``
    (3,) cells per axis, and the cell side actually used.
    """
    n = x.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = x[:, d].min()
        hi[d] = x[:, d].max()
    dims = np.empty(3, dtype=np.int64)
    while True:
        total = 1.0
        for d in range(3):
            dims[d] = np.int64(math.floor((hi[d] - lo[d]) / h)) + 1
            total *= dims[d]
        if total <= 8.0 * n + 64.0:
            break
        h *= max(1.01, (total / (8.0 * n + 64.0)) ** (1.0 / 3.0))
    C = dims[0] * dims[1] * dims[2]
    cell = np.empty(n, dtype=np.int64)
    inv = 1.0 / h
    for i in prange(n):
        cx = min(np.int64((x[i, 0] - lo[0]) * inv), dims[0] - 1)
        cy = min(np.int64((x[i, 1] - lo[1]) * inv), dims[1] - 1)
        cz = min(np.int64((x[i, 2] - lo[2]) * inv), dims[2] - 1)
        cell[i] = (cx * dims[1] + cy) * dims[2] + cz
    counts = np.zeros(C + 1, dtype=np.int64)
    for i in range(n):
        counts[cell[i] + 1] += 1
    for c in range(C):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):  # stable: ascending agent index inside each cell
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return cell, order, counts, lo, dims, h


@njit(cache=True)
def _pairs_within(x, idx, h):  # pragma: no cover - compiled
    """Every pair (idx[a], idx[b]), a < b, of the agents ``idx`` (ascending) of x (N, 3) at most h apart."""
    M = idx.shape[0]
    pts = np.empty((M, 3))
    for m in range(M):
        for d in range(3):
            pts[m, d] = x[idx[m], d]
    cell, order, start, lo, dims, hh = build_index(pts, h)
    out = np.empty((max(16, 2 * M), 2), dtype=np.int64)
    k = 0
    h2 = h * h
    d12 = dims[1] * dims[2]
    for a in range(M):
        ca = cell[a]
        cx, cy, cz = ca // d12, (ca // dims[2]) % dims[1], ca % dims[2]
        for nx in range(max(cx - 1, 0), min(cx + 2, dims[0])):
            for ny in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                for nz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                    cc = (nx * dims[1] + ny) * dims[2] + nz
                    for q in range(start[cc], start[cc + 1]):
                        b = order[q]
                        if b <= a:
                            continue
                        r0 = pts[a, 0] - pts[b, 0]
                        r1 = pts[a, 1] - pts[b, 1]
                        r2 = pts[a, 2] - pts[b, 2]
                        if r0 * r0 + r1 * r1 + r2 * r2 > h2:
                            continue
                        if k == out.shape[0]:
                            grown = np.empty((2 * k, 2), dtype=np.int64)
                            grown[:k] = out
                            out = grown
                        out[k, 0] = idx[a]
                        out[k, 1] = idx[b]
                        k += 1
    return out[:k]


def pairs_within(x: np.ndarray, idx: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j), i < j, of the agents ``idx`` of x (N, 3) at most ``h`` apart, in (i, j) order.

    A cell list of side at least h over those agents only (exact: a pair within h lies in adjacent
    cells); the metrics' candidate pairs of a large swarm (a few agents of many, each time).
    """
    idx = np.asarray(idx, dtype=np.int64)
    if len(idx) > 1 and not (idx[1:] > idx[:-1]).all():
        idx = np.unique(idx)  # ascending and once each, as the kernel reads them
    if len(idx) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pairs = _pairs_within(np.ascontiguousarray(x, dtype=np.float64), idx, float(h))
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order, 0], pairs[order, 1]


@njit(cache=True, inline="always")
def nearest_two(agent, point, xs, grid, limits, rank, mode):  # pragma: no cover - compiled
    """Nearest other agent of an agent and the two least squared distances.

    ``agent`` = (i, c): its index and the linear cell it was binned in; ``point`` = (x0, x1, x2)
    where it is; ``grid`` = (order, start, dims, h): the cell list (:func:`build_index`);
    ``limits`` = (delta, max_distance): how far any agent has moved since it was binned, and the
    range; ``mode`` = (need_second, direct).

    Returns ``(j, d1, d2)``: j is exact (ties to the lowest index, -1 if
    none within ``max_distance``), d1 its squared distance, and d2 the
    exact squared distance of the second nearest (inf if none, or if it is
    beyond ``max_distance``). ``xs`` holds the agents' *current* positions
    in index order (xs[k] is agent order[k]), or with ``direct`` false in
    agent order (xs[order[k]]). Ties go to the lowest
    ``rank`` (the agents' original indices when the state is kept permuted).
    With ``need_second`` false the search stops as soon as j is certain, and
    d2 is only an upper bound.
    """
    i, c = agent
    order, start, dims, h = grid
    delta, max_distance = limits
    need_second, direct = mode
    n = order.shape[0]
    nz = dims[2]
    nyz = dims[1] * nz
    cx = c // nyz
    cy = (c // nz) % dims[1]
    cz = c % nz
    best = np.inf
    bj = -1
    second = np.inf
    k = 1
    lo_k = 0  # cube half-width already scanned
    while True:
        for x_ in range(max(cx - k, 0), min(cx + k, dims[0] - 1) + 1):
            for y_ in range(max(cy - k, 0), min(cy + k, dims[1] - 1) + 1):
                row = x_ * nyz + y_ * nz
                inner = abs(x_ - cx) < lo_k and abs(y_ - cy) < lo_k
                if inner:  # only the two new z-ends of this column
                    zs = (cz - k, cz + k)
                    for z_ in zs:
                        if 0 <= z_ < nz:
                            span = (start[row + z_], start[row + z_ + 1])
                            best, bj, second = _scan2(i, point, xs, order, span, (best, bj, second), rank, direct)
                else:
                    z0 = max(cz - k, 0)
                    z1 = min(cz + k, nz - 1)
                    span = (start[row + z0], start[row + z1 + 1])
                    best, bj, second = _scan2(i, point, xs, order, span, (best, bj, second), rank, direct)
        lo_k = k + 1
        reach = k * h - 2.0 * delta  # nothing unscanned is closer than this
        covered = (
            cx - k <= 0
            and cy - k <= 0
            and cz - k <= 0
            and cx + k >= dims[0] - 1
            and cy + k >= dims[1] - 1
            and cz + k >= dims[2] - 1
        )
        target = second if need_second else best
        if covered or (reach > 0.0 and target < reach * reach) or reach > max_distance:
            break
        k += 1
        if (2 * k + 1) ** 3 > 8 + n:
            # far from everyone: a plain scan is cheaper than more shells
            best, bj, second = _scan2(i, point, xs, order, (0, n), (np.inf, -1, np.inf), rank, direct)
            break
    r2 = max_distance * max_distance
    if second > r2:
        second = np.inf
    if bj >= 0 and best > r2:
        return -1, np.inf, np.inf
    return bj, best, second


@njit(cache=True, inline="always")
def _scan2(i, point, xs, order, span, found, rank, direct):  # pragma: no cover - compiled
    # Agents order[a:b] (span = (a, b)) offered to agent i at point, its (best, bj, second) so far
    # in ``found``; direct: xs is sorted like ``order`` (xs[k] is agent order[k]); else xs is in agent order.
    xi0, xi1, xi2 = point
    a, b = span
    best, bj, second = found
    for k in range(a, b):
        j = order[k]
        if j == i:
            continue
        p = k if direct else j
        r0 = xi0 - xs[p, 0]
        r1 = xi1 - xs[p, 1]
        r2 = xi2 - xs[p, 2]
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        if d2 < best or (d2 == best and (bj < 0 or rank[j] < rank[bj])):
            second = best
            best = d2
            bj = j
        elif d2 < second:
            second = d2
    return best, bj, second


@njit(cache=True, parallel=True)
def query_nearest(x, cell, grid, limits, rank):  # pragma: no cover - compiled
    """For every agent at positions ``x``: nearest neighbour (N,) and the two least squared distances (N,), (N,).

    ``grid`` = (order, start, dims, h) and ``limits`` = (delta, max_distance), as :func:`nearest_two`'s.
    """
    # unpacked here, tuples made inside the parallel loop (numba's parallel region cannot take a
    # tuple of arrays from outside it)
    order, start, dims, h = grid
    delta, max_distance = limits
    n = x.shape[0]
    xs = np.empty((n, 3))
    for k in prange(n):
        xs[k] = x[order[k]]
    out = np.empty(n, dtype=np.int64)
    d1 = np.empty(n)
    d2 = np.empty(n)
    for k in prange(n):
        i = order[k]
        point = (xs[k, 0], xs[k, 1], xs[k, 2])
        out[i], d1[i], d2[i] = nearest_two(
            (i, cell[i]), point, xs, (order, start, dims, h), (delta, max_distance), rank, (True, True)
        )
    return out, d1, d2


class Index:
    """A built cell list over one swarm: ``Index(x)`` then ``index.nearest(x_now, delta)``."""

    def __init__(self, x: np.ndarray, h: float | None = None, rank: np.ndarray | None = None):
        x = np.ascontiguousarray(x, dtype=np.float64)
        self.rank = np.arange(len(x), dtype=np.int64) if rank is None else np.ascontiguousarray(rank, dtype=np.int64)
        h0 = cell_size(x) if h is None else float(h)
        self.cell, self.order, self.start, self.lo, self.dims, self.h = build_index(x, h0)
        # Binning rounds: allow a few ulps of the coordinates on top of any motion.
        self.slack = 8 * np.finfo(float).eps * (float(np.abs(x).max(initial=0.0)) + self.h)

    def nearest(self, x: np.ndarray, delta: float = 0.0, max_distance: float = np.inf) -> np.ndarray:
        """Nearest neighbours at positions ``x`` (N, 3), every agent within ``delta`` of where it was binned."""
        return self.nearest_two(x, delta, max_distance)[0]

    def nearest_two(self, x: np.ndarray, delta: float = 0.0, max_distance: float = np.inf):
        """Nearest neighbours and the first and second least squared distances, all (N,)."""
        with threads_for(len(x) * WORK_PER_AGENT):
            return self._nearest_two(x, delta, max_distance)

    def _nearest_two(self, x: np.ndarray, delta: float, max_distance: float):
        grid = (self.order, self.start, self.dims, self.h)
        limits = (float(delta) + self.slack, float(max_distance))
        return query_nearest(np.ascontiguousarray(x, dtype=np.float64), self.cell, grid, limits, self.rank)


@njit(cache=True, inline="always")
def mean_shift(x, x_b):  # pragma: no cover - compiled
    """u, the mean displacement from x_b to x (a common translation changes no distance)."""
    n = x.shape[0]
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    for i in prange(n):
        u0 += x[i, 0] - x_b[i, 0]
        u1 += x[i, 1] - x_b[i, 1]
        u2 += x[i, 2] - x_b[i, 2]
    return u0 / n, u1 / n, u2 / n


@njit(cache=True, inline="always")
def moved_by(i, x, x_b, u0, u1, u2):  # pragma: no cover - compiled
    """D_i = |x_i - x_b,i - u|: agent i's displacement relative to the swarm's mean one."""
    r0 = x[i, 0] - x_b[i, 0] - u0
    r1 = x[i, 1] - x_b[i, 1] - u1
    r2 = x[i, 2] - x_b[i, 2] - u2
    return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@njit(cache=True, inline="always")
def largest_move(x, x_b, u0, u1, u2):  # pragma: no cover - compiled
    """max_i D_i (see :func:`moved_by`), in parallel by chunks: no array of the D_i is kept (8 B per
    agent), as the certificate computes each again where it needs it, the same way."""
    n = x.shape[0]
    chunks = min(n, 256)
    part = np.zeros(chunks)
    for c in prange(chunks):
        m = 0.0
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            m = max(m, moved_by(i, x, x_b, u0, u1, u2))
        part[c] = m
    return part.max()


@njit(cache=True, inline="always")
def _doubtful(i, x, j, second, e_i, dmax, slack):  # pragma: no cover - compiled
    """Whether agent i's neighbour at the full query, j, may no longer be its nearest: unless j is
    now nearer than sqrt(d2) - D_i - D, the least distance any other agent can now be at."""
    r0 = x[i, 0] - x[j, 0]
    r1 = x[i, 1] - x[j, 1]
    r2 = x[i, 2] - x[j, 2]
    return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) >= second - e_i - dmax - 4.0 * slack


@njit(cache=True, parallel=True)
def _track(x, query, cell, grid, slack, rank, out, max_fraction):  # pragma: no cover - compiled
    """One tracked query (see :class:`NeighbourTracker`); returns (re-answered count, D), or (-1, D) to rebuild.

    ``query`` = (x_q, nbr_q, second): the positions, nearest neighbours and second-nearest
    distances (sqrt(d2)) of the full query; ``grid`` = (order, start, dims, h), its cell list.
    """
    x_q, nbr_q, second = query
    order, start, dims, h = grid
    n = x.shape[0]
    u0, u1, u2 = mean_shift(x, x_q)
    dmax = largest_move(x, x_q, u0, u1, u2)
    if dmax > 0.25 * h:
        return -1, dmax
    # One pass decides every agent (-1 marks a doubt), so that the re-answers' pass reads one
    # array, not the positions and margins again.
    flagged = 0
    for i in prange(n):
        j = nbr_q[i]
        if _doubtful(i, x, j, second[i], moved_by(i, x, x_q, u0, u1, u2), dmax, slack):
            out[i] = -1
            flagged += 1
        else:
            out[i] = j
    if flagged > max_fraction * n:
        return -1, dmax
    delta = dmax + slack
    for i in prange(n):
        if out[i] < 0:
            # Distances are unchanged by the common shift u, and x - u lies within D of the
            # binned positions: query the index with the true positions and delta = D.
            point = (x[i, 0], x[i, 1], x[i, 2])
            out[i], _, _ = nearest_two(
                (i, cell[i]), point, x, (order, start, dims, h), (delta, np.inf), rank, (False, False)
            )
    return flagged, dmax


class NeighbourTracker:
    """Exact nearest neighbours of a moving swarm, re-using work between calls.

    A full query (index build plus every agent's nearest and second-nearest
    squared distances, d1 <= d2) is made at some positions x_q. At later
    positions x, agent k has moved D_k = |x_k - x_q,k - u| relative to the
    swarm's mean displacement u (distances do not change under a common
    translation, so a migrating swarm only pays for its relative motion),
    and D = max_k D_k.
    Every agent other than i's neighbour j is now at least sqrt(d2) - D_i - D
    from i, so j cannot have changed if its distance now is less (measured:
    one distance, about a third fewer re-answers than bounding it by
    sqrt(d1) + D_i + D_j). The other agents are re-answered exactly from the
    same index (widened by D). So every call is exact; the tracker only
    decides how much work that takes. A new full query is made when D
    exceeds a quarter of the cell side or more than a quarter of the agents
    need re-answers.
    """

    def __init__(self, rank: np.ndarray | None = None):
        self.rank = rank  # tie-break order (original indices); None = the agents' own order
        self.index: Index | None = None
        self.x_q = None
        self.full_queries = 0
        self.requeried = 0

    def _full(self, x):
        # the last query's index and answers go first: kept while the new ones are built, a rebuild
        # would hold both (about 100 B per agent more at that moment)
        self.index = self.x_q = self.nbr = self.second = self.out = None
        self.index = Index(x, rank=self.rank)
        self.x_q = x.copy()
        nbr, d1, d2 = self.index.nearest_two(x)
        del d1  # the certificate measures j's distance afresh (8 B per agent less)
        self.out = nbr
        # What the certificate keeps, in 4 bytes each: the neighbour's index, and the second
        # distance rounded down (infinite where there is none), which keeps it a lower bound.
        self.nbr = nbr.astype(np.int32) if len(x) < 2**31 else nbr.copy()
        second = np.sqrt(d2, out=d2)
        low = second.astype(np.float32)
        self.second = np.where(low > second, np.nextafter(low, np.float32(-np.inf)), low)
        del second, d2, low
        self.full_queries += 1
        return self.out

    def nearest(self, x: np.ndarray) -> np.ndarray:
        """Nearest neighbour (N,) of every agent at positions ``x`` (N, 3); -1 where N = 1.

        The returned array is the tracker's own and is overwritten by the next call. A small swarm
        runs on one thread (:func:`~swarmfield.runtime.threads_for`: a parallel region over a few
        agents costs more than it saves, and far more when another process holds a core).
        """
        with threads_for(len(x) * WORK_PER_AGENT):
            return self._nearest(np.ascontiguousarray(x, dtype=np.float64))

    def _nearest(self, x: np.ndarray) -> np.ndarray:
        n = len(x)
        if n < 2:
            return np.full(n, -1, dtype=np.int64)
        if self.index is None or len(self.x_q) != n:
            return self._full(x)
        ix = self.index
        query = (self.x_q, self.nbr, self.second)
        grid = (ix.order, ix.start, ix.dims, ix.h)
        count, _ = _track(x, query, ix.cell, grid, ix.slack, ix.rank, self.out, 0.25)
        if count < 0:
            return self._full(x)
        self.requeried += count
        return self.out


class CellList:
    """Exact nearest neighbour for large N (see the module doc), one tracker per swarm of a batch.

    The trackers keep their index between calls (a search object belongs to
    one run), which only saves work: every answer is exact.
    """

    def __init__(self):
        self.trackers: list[NeighbourTracker] = []

    def nearest(self, positions: np.ndarray) -> np.ndarray:
        """See :class:`~swarmfield.sensing.neighbours.NeighbourSearch`. ``positions``: (B, N, 3), m."""
        B, N, _ = positions.shape
        while len(self.trackers) < B:
            self.trackers.append(NeighbourTracker())
        out = np.empty((B, N), dtype=np.int64)
        for b in range(B):
            out[b] = self.trackers[b].nearest(positions[b])
        return out

"""The exact k nearest others of every agent of a large swarm, from the cell list of
:mod:`swarmfield.sensing.cells`: one query (:func:`k_nearest_in_cells`), and a tracker that re-uses
each agent's candidate list from one call to the next (:class:`KNearestTracker`, exact at every call).

The query scans shells of cells around each agent's own, as the nearest-neighbour query of
:mod:`swarmfield.sensing.cells` does, keeping its K best sorted by distance, then rank (the ties).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.runtime import threads_for
from swarmfield.sensing.cells import build_index, cell_size, largest_move, mean_shift

__all__ = ["offer", "query_k_nearest", "k_nearest_in_cells", "KNearestTracker"]


@njit(cache=True, inline="always")
def offer(d2, j, rank, bd, bj, row, K):  # pragma: no cover - compiled
    """Insert (d2, j) into row ``row`` of bd, bj (sorted by distance, then rank; K slots) if it belongs there.

    Rows of the whole (N, K) arrays, not views of them: a view made per agent inside a parallel
    loop costs an atomic reference count on the shared array (several times slower, measured).
    """
    last = K - 1
    if d2 > bd[row, last] or (d2 == bd[row, last] and bj[row, last] >= 0 and rank[j] > rank[bj[row, last]]):
        return
    p = last
    while p > 0 and (
        d2 < bd[row, p - 1] or (d2 == bd[row, p - 1] and (bj[row, p - 1] < 0 or rank[j] < rank[bj[row, p - 1]]))
    ):
        bd[row, p] = bd[row, p - 1]
        bj[row, p] = bj[row, p - 1]
        p -= 1
    bd[row, p] = d2
    bj[row, p] = j


@njit(cache=True, inline="always")
def _scan_k(i, point, xs, order, span, rank, kept):  # pragma: no cover - compiled
    # Agents order[a:b] (span = (a, b)) offered to agent i at point; xs is sorted like ``order``
    # (xs[k] is agent order[k]); kept = (bd, bj, row, K): agent i's best so far in row ``row``
    xi0, xi1, xi2 = point
    a, b = span
    bd, bj, row, K = kept
    for k in range(a, b):
        j = order[k]
        if j == i:
            continue
        r0 = xi0 - xs[k, 0]
        r1 = xi1 - xs[k, 1]
        r2 = xi2 - xs[k, 2]
        offer(r0 * r0 + r1 * r1 + r2 * r2, j, rank, bd, bj, row, K)


@njit(cache=True, inline="always")
def _k_nearest_one(agent, xs, grid, limits, rank, kept):  # pragma: no cover - compiled
    """Row ``out_row`` of bd, bj (``kept`` = (bd, bj, out_row)): the K nearest other agents of agent
    i (``agent`` = (i, c, kk): cell c, sorted row kk of xs) within r2 (``limits`` = (slack, r2));
    ``grid`` = (order, start, dims, h), a fresh cell list."""
    i, c, kk = agent
    order, start, dims, h = grid
    slack, r2 = limits
    bd, bj, out_row = kept
    n = order.shape[0]
    K = bd.shape[1]
    best = (bd, bj, out_row, K)
    point = (xs[kk, 0], xs[kk, 1], xs[kk, 2])
    for s in range(K):
        bd[out_row, s] = np.inf
        bj[out_row, s] = -1
    nz = dims[2]
    nyz = dims[1] * nz
    cx = c // nyz
    cy = (c // nz) % dims[1]
    cz = c % nz
    k = 1
    lo_k = 0
    while True:
        for x_ in range(max(cx - k, 0), min(cx + k, dims[0] - 1) + 1):
            for y_ in range(max(cy - k, 0), min(cy + k, dims[1] - 1) + 1):
                row = x_ * nyz + y_ * nz
                if abs(x_ - cx) < lo_k and abs(y_ - cy) < lo_k:  # scanned already but for two new z-ends
                    for z_ in (cz - k, cz + k):
                        if 0 <= z_ < nz:
                            _scan_k(i, point, xs, order, (start[row + z_], start[row + z_ + 1]), rank, best)
                else:
                    z0 = max(cz - k, 0)
                    z1 = min(cz + k, nz - 1)
                    _scan_k(i, point, xs, order, (start[row + z0], start[row + z1 + 1]), rank, best)
        lo_k = k + 1
        reach = k * h - 2.0 * slack  # every agent not yet scanned is at least this far (a fresh index)
        covered = (
            cx - k <= 0
            and cy - k <= 0
            and cz - k <= 0
            and cx + k >= dims[0] - 1
            and cy + k >= dims[1] - 1
            and cz + k >= dims[2] - 1
        )
        if covered or (reach > 0.0 and (bd[out_row, K - 1] < reach * reach or reach * reach > r2)):
            break
        k += 1
        if (2 * k + 1) ** 3 > 8 + n:  # far from everyone: one plain scan instead of more shells
            for s in range(K):
                bd[out_row, s] = np.inf
                bj[out_row, s] = -1
            _scan_k(i, point, xs, order, (0, n), rank, best)
            break
    for s in range(K):
        if bd[out_row, s] > r2:
            bj[out_row, s] = -1


@njit(cache=True, inline="always")
def _k_nearest_row(agent, cell, xs, grid, limits, rank, scratch, out):  # pragma: no cover - compiled
    """Row i of ``out`` (``agent`` = (i, kk), kk its sorted row of xs): agent i's K nearest
    (:func:`_k_nearest_one`), found in the scratch rows ``scratch`` = (dist, near) (1, K), which
    keep its distances for the caller."""
    i, kk = agent
    dist, near = scratch
    _k_nearest_one((i, cell[i], kk), xs, grid, limits, rank, (dist, near, 0))
    for s in range(out.shape[1]):
        out[i, s] = near[0, s]


@njit(cache=True, parallel=True)
def query_k_nearest(x, K, cell, grid, limits, rank):  # pragma: no cover - compiled
    """Every agent's K nearest others within squared range r2, (N, K) int64, nearest first (-1: none).

    Ties go to the lowest ``rank``. ``cell`` and ``grid`` = (order, start, dims, h): a fresh index
    of ``x`` (:func:`build_index`), so the search is exact (see the module doc); ``limits`` =
    (slack, r2), slack bounding the binning's rounding, m.
    """
    # unpacked here, tuples made inside the parallel loop (numba's parallel region cannot take a
    # tuple of arrays from outside it)
    order, start, dims, h = grid
    slack, r2 = limits
    n = x.shape[0]
    xs = np.empty((n, 3))
    for k in prange(n):
        for d in range(3):
            xs[k, d] = x[order[k], d]
    out = np.empty((n, K), dtype=np.int64)
    chunks = min(n, 256)
    for c in prange(chunks):  # one row of distances per chunk, not an (N, K) array
        dist, near = np.empty((1, K)), np.empty((1, K), dtype=np.int64)
        for kk in range(c * n // chunks, (c + 1) * n // chunks):
            agent = (order[kk], kk)
            _k_nearest_row(agent, cell, xs, (order, start, dims, h), (slack, r2), rank, (dist, near), out)
    return out


def k_nearest_in_cells(x: np.ndarray, K: int, radius: float = np.inf, rank: np.ndarray | None = None) -> np.ndarray:
    """Exact K nearest others of every agent of one swarm ``x`` (N, 3), all positions finite, within
    ``radius`` (inclusive): (N, K) int64, nearest first, ties to the lowest index (or ``rank``), -1 in
    slots beyond the range. The cell list is built afresh (one counting sort, O(N))."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    n = len(x)
    if n < 2 or K < 1:
        return np.full((n, max(K, 0)), -1, dtype=np.int64)
    cell, order, start, _, dims, h = build_index(x, cell_size(x))
    rank = np.arange(n, dtype=np.int64) if rank is None else np.ascontiguousarray(rank, dtype=np.int64)
    r2 = float(radius) ** 2 if np.isfinite(radius) else np.inf
    slack = 8 * np.finfo(float).eps * (float(np.abs(x).max(initial=0.0)) + h)  # as :class:`Index`
    with threads_for(n * int(K)):
        return query_k_nearest(x, int(K), cell, (order, start, dims, h), (slack, r2), rank)


@njit(cache=True, inline="always")
def _count_within(agent, point, xs, grid, limits, into):  # pragma: no cover - compiled
    """Agents other than i (``agent`` = (i, c), c its cell) within squared distance r2 (``limits`` =
    (slack, r2)) of ``point`` = (xi0, xi1, xi2), from the cells ``grid`` = (order, start, dims, h):
    their number, and (unless ``count_only``, ``into`` = (count_only, lst, at)) their indices written
    into ``lst`` from ``at`` on."""
    i, c = agent
    xi0, xi1, xi2 = point
    order, start, dims, h = grid
    slack, r2 = limits
    count_only, lst, at = into
    nz = dims[2]
    nyz = dims[1] * nz
    cx = c // nyz
    cy = (c // nz) % dims[1]
    cz = c % nz
    reach = math.sqrt(r2) + 2.0 * slack
    w = np.int64(math.floor(reach / h)) + 1 if math.isfinite(reach) else max(dims[0], dims[1], dims[2])
    found = 0
    for x_ in range(max(cx - w, 0), min(cx + w, dims[0] - 1) + 1):
        for y_ in range(max(cy - w, 0), min(cy + w, dims[1] - 1) + 1):
            row = x_ * nyz + y_ * nz
            for k in range(start[row + max(cz - w, 0)], start[row + min(cz + w, nz - 1) + 1]):
                j = order[k]
                if j == i:
                    continue
                r0 = xi0 - xs[k, 0]
                r1 = xi1 - xs[k, 1]
                r2_ = xi2 - xs[k, 2]
                if r0 * r0 + r1 * r1 + r2_ * r2_ <= r2:
                    if not count_only:
                        lst[at + found] = j
                    found += 1
    return found


@njit(cache=True, parallel=True)
def _candidate_lists(x, K, R2, skin, cell, grid, slack, rank):  # pragma: no cover - compiled
    """For :class:`KNearestTracker`: every agent's candidates, all agents within T_i + 2 skin, T_i its
    K-th nearest distance within the range (the range itself when fewer are in it), nearest first.
    CSR: (offsets, list). ``cell``, ``grid`` = (order, start, dims, h): a fresh cell list of x."""
    order, start, dims, h = grid  # tuples made again inside the parallel loops (see query_k_nearest)
    n = x.shape[0]
    xs = np.empty((n, 3))
    for k in prange(n):
        for d in range(3):
            xs[k, d] = x[order[k], d]
    best = np.empty((n, K), dtype=np.int64)
    radius2 = np.empty(n)
    counts = np.zeros(n + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int64)
    R = math.sqrt(R2)
    chunks = min(n, 256)
    for c in prange(chunks):  # one row of distances per chunk, not an (N, K) array (8 K B per agent)
        dist, near = np.empty((1, K)), np.empty((1, K), dtype=np.int64)
        for kk in range(c * n // chunks, (c + 1) * n // chunks):
            i = order[kk]
            cells = (order, start, dims, h)
            _k_nearest_row((i, kk), cell, xs, cells, (slack, R2), rank, (dist, near), best)
            T = math.sqrt(dist[0, K - 1]) if near[0, K - 1] >= 0 else R
            rc = T + 2.0 * skin
            radius2[i] = rc * rc
            point = (xs[kk, 0], xs[kk, 1], xs[kk, 2])
            counts[i + 1] = _count_within((i, cell[i]), point, xs, cells, (slack, rc * rc), (True, dummy, 0))
    longest = 0
    for i in range(n):
        longest = max(longest, counts[i + 1])
        counts[i + 1] += counts[i]
    lst = np.empty(counts[n], dtype=np.int64)
    chunks = min(n, 256)
    for c in prange(chunks):  # by chunks: one scratch row of distances per chunk, not per agent
        d2 = np.empty(longest)
        for kk in range(c * n // chunks, (c + 1) * n // chunks):
            i = order[kk]
            point = (xs[kk, 0], xs[kk, 1], xs[kk, 2])
            into = (False, lst, counts[i])
            _count_within((i, cell[i]), point, xs, (order, start, dims, h), (slack, radius2[i]), into)
            _sort_by_distance(i, x, lst, counts[i], counts[i + 1], rank, d2)
    return counts, lst, best


@njit(cache=True, inline="always")
def _sort_by_distance(i, x, lst, a, b, rank, d2):  # pragma: no cover - compiled
    """Sort lst[a:b] by distance from agent i, then rank (an insertion sort: a few dozen entries).

    Any order gives the same K nearest; this one makes a later query's insertions nearly all
    rejections or appends at the end, with few mispredicted branches, while the agents have moved
    little since.
    """
    for m in range(a, b):
        j = lst[m]
        r0 = x[i, 0] - x[j, 0]
        r1 = x[i, 1] - x[j, 1]
        r2 = x[i, 2] - x[j, 2]
        dj = r0 * r0 + r1 * r1 + r2 * r2
        p = m - a
        while p > 0 and (d2[p - 1] > dj or (d2[p - 1] == dj and rank[lst[a + p - 1]] > rank[j])):
            d2[p] = d2[p - 1]
            lst[a + p] = lst[a + p - 1]
            p -= 1
        d2[p] = dj
        lst[a + p] = j


@njit(cache=True, parallel=True)
def _k_from_candidates(x, K, R2, offsets, lst, rank, out):  # pragma: no cover - compiled
    """The K nearest within R2 of every agent among its candidates (see :class:`KNearestTracker`)."""
    n = x.shape[0]
    dist = np.empty((n, K))
    for i in prange(n):
        for s in range(K):
            dist[i, s] = np.inf
            out[i, s] = -1
        xi0, xi1, xi2 = x[i, 0], x[i, 1], x[i, 2]
        for m in range(offsets[i], offsets[i + 1]):
            j = lst[m]
            r0 = xi0 - x[j, 0]
            r1 = xi1 - x[j, 1]
            r2 = xi2 - x[j, 2]
            offer(r0 * r0 + r1 * r1 + r2 * r2, j, rank, dist, out, i, K)
        for s in range(K):
            if dist[i, s] > R2:
                out[i, s] = -1


@njit(cache=True, parallel=True)
def _relative_displacement(x, x_b):  # pragma: no cover - compiled
    """max_k |x_k - x_b,k - u|, u the mean displacement (see :func:`~swarmfield.sensing.cells.moved_by`)."""
    u0, u1, u2 = mean_shift(x, x_b)
    return largest_move(x, x_b, u0, u1, u2)


class KNearestTracker:
    """The exact K nearest within a range of every agent of a moving swarm, re-using work between calls.

    At a build (positions x_b) every agent i gets its candidates: all agents within T_i + 2 s of it,
    T_i its K-th nearest distance within the range R (R where fewer are in range), s the skin. Later,
    with D the largest displacement of any agent since x_b relative to the mean displacement u
    (distances do not change under a common translation), and D < s / 2: a non-candidate j was
    more than T_i + 2 s from i, so is now more than T_i + 2 s - 2 D > T_i + 2 D; the K nearest at
    the build are now within T_i + 2 D (or, with fewer than K in range, a non-candidate is beyond
    R + 2 s - 2 D > R). So the K nearest now, ties included, are among the candidates, and a query
    scans those only. Past D >= s / 2 the lists are built again. Every answer is exact; the skin
    (a fraction :data:`SKIN` of the cell side) only trades a longer list against fewer builds.
    """

    #: The skin as a fraction of the cell side (about the mean spacing).
    SKIN = 0.3

    def __init__(self, K: int, radius: float = np.inf, rank: np.ndarray | None = None):
        self.K = int(K)
        self.R2 = float(radius) ** 2 if np.isfinite(radius) else np.inf
        self.given_rank = rank  # tie-break order (original indices when the state is kept permuted)
        self.x_b = None
        self.builds = 0

    def _build(self, x: np.ndarray) -> np.ndarray:
        h0 = cell_size(x)
        cell, order, start, _, dims, h = build_index(x, h0)
        slack = 8 * np.finfo(float).eps * (float(np.abs(x).max(initial=0.0)) + h)
        self.skin = self.SKIN * h
        rank = np.arange(len(x), dtype=np.int64) if self.given_rank is None else self.given_rank
        grid = (order, start, dims, h)
        self.offsets, self.lst, best = _candidate_lists(x, self.K, self.R2, self.skin, cell, grid, slack, rank)
        self.rank = rank
        self.x_b = x.copy()
        self.u_ref = np.zeros(3)
        self.builds += 1
        return best

    def nearest(self, x: np.ndarray) -> np.ndarray:
        """(N, K) int64: every agent's K nearest others within the range, nearest first (-1: none);
        ``x`` (N, 3) all finite. The returned array is new at each call."""
        with threads_for(len(x) * self.K):
            return self._nearest(np.ascontiguousarray(x, dtype=np.float64))

    def _nearest(self, x: np.ndarray) -> np.ndarray:
        if self.x_b is None or len(self.x_b) != len(x) or len(x) < 2:
            return self._build(x) if len(x) >= 2 else np.full((len(x), self.K), -1, dtype=np.int64)
        if _relative_displacement(x, self.x_b) >= 0.5 * self.skin:
            return self._build(x)
        out = np.empty((len(x), self.K), dtype=np.int64)
        _k_from_candidates(x, self.K, self.R2, self.offsets, self.lst, self.rank, out)
        return out

    def tracked(self, n: int) -> tuple | None:
        """What a kernel needs to answer the next query of ``n`` agents in its own pass (as
        :func:`~swarmfield.laws.kernels.tracked_neighbourhood_law` does): (offsets, lst, rank, R2,
        x_b, u_ref, index (1, n, K), moved (chunks, 4)); None before the first build or for another
        size. The kernel reports each chunk's largest move relative to ``u_ref`` (the mean move at the
        last accepted query: any common translation keeps the bound of the class doc) and its sum of
        moves; :meth:`accept` then says whether its answer stands."""
        if self.x_b is None or len(self.x_b) != n or n < 2:
            return None
        index = np.empty((1, n, self.K), dtype=np.int64)
        moved = np.empty((min(n, 256), 4))
        return self.offsets, self.lst, self.rank, self.R2, self.x_b, self.u_ref, index, moved

    def accept(self, moved: np.ndarray, n: int) -> bool:
        """Whether the answer of a kernel given :meth:`tracked` is exact (the largest move within half
        the skin); if so the mean move becomes the next query's translation."""
        if not moved[:, 0].max() < 0.5 * self.skin:
            return False
        self.u_ref = moved[:, 1:].sum(axis=0) / n
        return True

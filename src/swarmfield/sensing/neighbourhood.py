"""What one agent senses: its k nearest neighbours within range, and the obstacles.

The thesis's agent sees only its nearest neighbour. The laws of the
literature (:mod:`swarmfield.laws.apf`, :mod:`swarmfield.laws.flocking`,
:mod:`swarmfield.laws.boids`, :mod:`swarmfield.laws.orca`) and the safety filter
(:mod:`swarmfield.safety`) use a *neighbourhood*: the ``k`` nearest other
agents (``controller.neighbours``) that lie within the sensing range
(``swarm.sensing_range``), and every obstacle (obstacles are static map
features, as in the thesis's Sec. 2.7, where the nearest one is always
known).

Neighbours are sorted by distance, ties to the lowest index, so that slot 0
is the thesis's nearest neighbour. For large swarms the k nearest come from
the compiled cell list (:func:`~swarmfield.sensing.k_nearest.k_nearest_in_cells`,
exact, the same ties), for small ones from all pairs: both give the same
answers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit, prange

from swarmfield.sensing.k_nearest import KNearestTracker, k_nearest_in_cells

__all__ = ["Neighbourhood", "k_nearest", "KNearest", "sense", "BRUTE_FORCE_UP_TO"]

#: Up to this many agents per swarm the k nearest are found from all pairs.
BRUTE_FORCE_UP_TO = 512


@dataclass(frozen=True)
class Neighbourhood:
    """What every agent senses at one instant. All float arrays are float64.

    Attributes
    ----------
    x, v : (B, N, 3)
        Own position (m) and velocity (m/s).
    v_target : (B, 1, 3) or (B, N, 3)
        Target velocity v* (m/s).
    index : (B, N, K) int64
        The sensed neighbours, nearest first; -1 in unused slots.
    present : (B, N, K) bool
        ``index >= 0``.
    p, w : (B, N, K, 3)
        Relative position x_i - x_j (m) and velocity v_i - v_j (m/s); zero
        in unused slots.
    v_j : (B, N, K, 3)
        The neighbours' velocities (m/s); zero in unused slots.
    c_pair : (B, N, K)
        Security distance of each pair, max(c_i, c_j) (m): the distance a
        violation is counted against (thesis Eq. 2.3 with per-agent c).
    c, b, max_acceleration : (B, N)
        Own security distance c_i, obstacle clearance b_i (m) and bound
        u_max/m_i (m/s^2; inf if unbounded).
    max_acceleration_j : (B, N, K)
        The neighbours' bounds, m/s^2 (own bound in unused slots).
    p_o : (B, N, M, 3)
        x_i - x_o for every obstacle o (m), x_o its nearest surface point
        (:mod:`swarmfield.sensing.obstacles`); M may be 0.
    p_oc, obstacle_radius, obstacle_vertical : (B, N, M, 3), (M,), (M,) or None
        With spheres or cylinders: x_i less each obstacle's centre (base
        point), its radius (0 for a point), and whether it is a vertical
        cylinder (the safety filter's exact view of the shapes).
    formation_slot, formation_slot_j, formation_spacing : (B, N, 3), (B, N, K, 3), (B, 1) or None
        Under a formation shape (:mod:`swarmfield.laws.shapes`): own slot r_i
        and the neighbours' r_j (m; NaN where the shape is a spacing), and
        the spacing (m; NaN under slots). None without one.
    age : (B, N) or None
        How old each agent's neighbour information is, s (None: perfect sensing, current).
    predicted : bool
        The neighbours' positions were carried forward by their velocities over ``age``
        (``sensing.predict``).
    """

    x: np.ndarray
    v: np.ndarray
    v_target: np.ndarray
    index: np.ndarray
    present: np.ndarray
    p: np.ndarray
    w: np.ndarray
    v_j: np.ndarray
    c_pair: np.ndarray
    c: np.ndarray
    b: np.ndarray
    max_acceleration: np.ndarray
    max_acceleration_j: np.ndarray
    p_o: np.ndarray
    p_oc: np.ndarray | None = None
    obstacle_radius: np.ndarray | None = None
    obstacle_vertical: np.ndarray | None = None
    formation_slot: np.ndarray | None = None
    formation_slot_j: np.ndarray | None = None
    formation_spacing: np.ndarray | None = None
    age: np.ndarray | None = None
    predicted: bool = False

    @property
    def nearest(self) -> np.ndarray:
        """(B, N) index of the nearest sensed neighbour (-1: none)."""
        return self.index[..., 0]

    def first(self, k: int) -> Neighbourhood:
        """The same neighbourhood cut to the k nearest (slots are sorted nearest first)."""
        if k >= self.index.shape[2]:
            return self
        cut = {
            name: getattr(self, name)[:, :, :k]
            for name in ("index", "present", "p", "w", "v_j", "c_pair", "max_acceleration_j")
        }
        return replace(self, **cut)


def k_nearest(x: np.ndarray, k: int, radius: float = np.inf) -> np.ndarray:
    """Indices of each agent's k nearest other agents within ``radius``.

    Parameters
    ----------
    x : (B, N, 3) positions, m.
    k : number of neighbours, >= 1.
    radius : sensing range, m (a neighbour at exactly ``radius`` is sensed).

    Returns
    -------
    (B, N, K) int64 with K = min(k, N - 1) (at least 1), nearest first, ties
    to the lowest index; -1 where fewer than K agents are in range. An agent
    whose position is not finite (vanished, :mod:`swarmfield.dynamics.faults`) is
    nobody's neighbour and has none.
    """
    B, N, _ = x.shape
    K = max(1, min(k, N - 1))
    out = np.full((B, N, K), -1, dtype=np.int64)
    if N < 2:
        return out
    if N <= BRUTE_FORCE_UP_TO:
        diff = x[:, :, None, :] - x[:, None, :, :]
        d2 = np.einsum("bijk,bijk->bij", diff, diff)
        idx = np.arange(N)
        d2[:, idx, idx] = np.inf
        d2[~np.isfinite(d2)] = np.inf
        # A stable sort keeps equal distances in index order: ties to the lowest index.
        order = np.argsort(d2, axis=2, kind="stable")[:, :, :K]
        dk = np.take_along_axis(d2, order, axis=2)
        return np.where(dk <= radius * radius, order, -1)

    for b in range(B):  # loop over swarms, not agents
        alive = np.isfinite(x[b]).all(axis=1)
        if not alive.all():
            sub = k_nearest(x[b][alive][None], k, radius)[0] if alive.sum() >= 2 else None
            ids = np.flatnonzero(alive)
            if sub is not None:
                kk = min(K, sub.shape[1])
                out[b, alive, :kk] = np.where(sub[:, :kk] >= 0, ids[np.maximum(sub[:, :kk], 0)], -1)
            continue
        out[b] = k_nearest_in_cells(x[b], K, radius)
    return out


class KNearest:
    """:func:`k_nearest` for one run: the same answers, from a
    :class:`~swarmfield.sensing.k_nearest.KNearestTracker` per swarm above :data:`BRUTE_FORCE_UP_TO`
    agents, which re-uses its candidate lists from one call to the next (a cache: it never
    changes an answer)."""

    def __init__(self, k: int, radius: float = np.inf, rank: np.ndarray | None = None):
        self.k = int(k)
        self.radius = float(radius)
        self.rank = None if rank is None else np.ascontiguousarray(rank, dtype=np.int64)  # ties: lowest rank
        self.trackers: list[KNearestTracker] = []

    def tracker_for(self, x: np.ndarray) -> KNearestTracker | None:
        """The tracker that would answer ``x`` (B, N, 3) where it is one swarm's and has built
        (a kernel may then query it in its own pass, :meth:`KNearestTracker.tracked`), else None."""
        B, N, _ = x.shape
        if B != 1 or not self.trackers or self.trackers[0].K != max(1, min(self.k, N - 1)):
            return None
        if self.rank is None and (N <= BRUTE_FORCE_UP_TO or not np.isfinite(x).all()):
            return None
        return self.trackers[0]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """As :func:`k_nearest` (``x`` (B, N, 3))."""
        B, N, _ = x.shape
        if self.rank is None and (N <= BRUTE_FORCE_UP_TO or not np.isfinite(x).all()):
            return k_nearest(x, self.k, self.radius)
        K = max(1, min(self.k, N - 1))
        while len(self.trackers) < B:
            self.trackers.append(KNearestTracker(K, self.radius, self.rank))
        if B == 1:  # the tracker's answer is a new array: no copy (8 K bytes per agent)
            return self.trackers[0].nearest(x[0])[None]
        out = np.empty((B, N, K), dtype=np.int64)
        for b in range(B):
            out[b] = self.trackers[b].nearest(x[b])
        return out


def sense(
    x: np.ndarray,
    v: np.ndarray,
    v_target: np.ndarray,
    k: int,
    sensing_range: float,
    c: np.ndarray,
    b: np.ndarray,
    max_acceleration: np.ndarray,
    obstacles: np.ndarray,
    geometry=None,
    search: KNearest | None = None,
) -> Neighbourhood:
    """Build every agent's :class:`Neighbourhood` (shapes as there; ``obstacles`` (M, 3); ``geometry``
    an :class:`~swarmfield.sensing.obstacles.ObstacleGeometry` when some are spheres or cylinders;
    ``search`` a run's :class:`KNearest` for the same k and range, else :func:`k_nearest`)."""
    B, N, _ = x.shape
    index = k_nearest(x, k, sensing_range) if search is None else search(x)
    c_full = np.ascontiguousarray(np.broadcast_to(c, (B, N)), dtype=np.float64)
    a_full = np.ascontiguousarray(np.broadcast_to(max_acceleration, (B, N)), dtype=np.float64)
    p, w, v_j, c_pair, a_j = _gather(np.ascontiguousarray(x), np.ascontiguousarray(v), index, c_full, a_full)
    p_o = obstacle_offsets(x, obstacles, geometry)
    shapes = {}
    if geometry is not None:
        shapes = dict(
            p_oc=x[:, :, None, :] - geometry.centres[None, None],
            obstacle_radius=geometry.radius,
            obstacle_vertical=geometry.kind == 2,
        )
    return Neighbourhood(
        x=x,
        v=v,
        v_target=v_target,
        index=index,
        present=index >= 0,
        p=p,
        w=w,
        v_j=v_j,
        c_pair=c_pair,
        c=c_full,
        b=np.broadcast_to(b, (B, N)),
        max_acceleration=a_full,
        max_acceleration_j=a_j,
        p_o=p_o,
        **shapes,
    )


def obstacle_offsets(x: np.ndarray, obstacles: np.ndarray, geometry=None) -> np.ndarray:
    """x_i - x_o for every obstacle, (B, N, M, 3): x_o the point, or the nearest surface point."""
    if geometry is not None:
        return x[:, :, None, :] - geometry.surface_points(x)
    return x[:, :, None, :] - np.asarray(obstacles, dtype=np.float64).reshape(1, 1, -1, 3)


@njit(cache=True)
def _gather_slots_of_agent(m, state, slots, out):  # pragma: no cover - compiled
    """Agent m's slots: state = (x, v); slots = (index, c, amax); out = (p, w, vj, cp, aj)."""
    x, v = state
    index, c, amax = slots
    p, w, vj, cp, aj = out
    B, N, K = index.shape
    b = m // N
    i = m % N
    for k in range(K):
        j = index[b, i, k]
        if j < 0:
            cp[b, i, k] = c[b, i]
            aj[b, i, k] = amax[b, i]
            continue
        for d in range(3):
            p[b, i, k, d] = x[b, i, d] - x[b, j, d]
            w[b, i, k, d] = v[b, i, d] - v[b, j, d]
            vj[b, i, k, d] = v[b, j, d]
        cp[b, i, k] = max(c[b, i], c[b, j])
        aj[b, i, k] = amax[b, j]


@njit(cache=True, parallel=True)
def _gather_parallel(state, slots, out):  # pragma: no cover - compiled
    # a parallel region takes no tuple of arrays from outside: unpacked here, rebuilt per agent
    x, v = state
    index, c, amax = slots
    p, w, vj, cp, aj = out
    B, N, K = index.shape
    for m in prange(B * N):
        _gather_slots_of_agent(np.int64(m), (x, v), (index, c, amax), (p, w, vj, cp, aj))


@njit(cache=True)
def _gather_serial(state, slots, out):  # pragma: no cover - compiled
    B, N, K = slots[0].shape
    for m in range(B * N):
        _gather_slots_of_agent(m, state, slots, out)


#: Below this many agent-slots the gather runs on one thread (a parallel region costs more than it saves).
PARALLEL_FROM = 4096


def _gather(x, v, index, c, amax):
    """p = x_i - x_j, w = v_i - v_j, v_j, max(c_i, c_j) and u_max_j per slot; zeros (own c, bound) where unused."""
    B, N, K = index.shape
    p = np.zeros((B, N, K, 3))
    w = np.zeros((B, N, K, 3))
    vj = np.zeros((B, N, K, 3))
    cp = np.empty((B, N, K))
    aj = np.empty((B, N, K))
    kernel = _gather_parallel if B * N * K >= PARALLEL_FROM else _gather_serial
    kernel((x, v), (index, c, amax), (p, w, vj, cp, aj))
    return p, w, vj, cp, aj

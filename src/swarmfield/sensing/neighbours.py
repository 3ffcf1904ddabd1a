"""Nearest-neighbour search: which agent j (and which obstacle o) agent i sees.

The thesis's agent knows only its *nearest* neighbour (Eq. 2.3) and its
nearest obstacle (Eq. 2.43). Here "nearest" is by Euclidean distance, ties
going to the lowest index (reading R7, docs/method.md).

Interface
---------
A search is an object with one method::

    nearest(positions) -> index

``positions`` has shape (B, N, 3) (B independent swarms of N agents, m) and
``index`` has shape (B, N), dtype int64: for each agent the index of its
nearest other agent in the same swarm, or -1 when it has none (N = 1). A
search must be exact and must break ties to the lowest index, so that every
search gives the same trajectories. Register a new one with
:func:`register_search`; the scenario key ``controller.neighbour_search``
selects it.

:class:`BruteForce` is the reference: all pairs, O(N^2) per swarm.
``cell_list`` (:mod:`swarmfield.sensing.cells`) gives the same answers in O(N) for
large swarms.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = [
    "NeighbourSearch",
    "BruteForce",
    "nearest_point",
]


class NeighbourSearch(Protocol):
    """Protocol of a nearest-neighbour search (see the module docstring)."""

    def nearest(self, positions: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """Index (B, N) of each agent's nearest other agent, -1 if none."""
        ...


class BruteForce:
    """Exact all-pairs search, the reference.

    Memory is O(B N^2); meant for small swarms and batches of them.
    """

    def nearest(self, positions: np.ndarray) -> np.ndarray:
        """See :class:`NeighbourSearch`. ``positions``: (B, N, 3), m."""
        B, N, _ = positions.shape
        if N < 2:
            return np.full((B, N), -1, dtype=np.int64)
        d2 = squared_distances(positions)
        # The diagonal would always win; inf removes self-matches.
        idx = np.arange(N)
        d2[:, idx, idx] = np.inf
        # argmin returns the first minimum: ties go to the lowest index.
        return np.argmin(d2, axis=2)


def squared_distances(positions: np.ndarray) -> np.ndarray:
    """All pairwise squared distances (B, N, N), m^2, from positions (B, N, 3).

    Computed from differences, not from |a|^2 + |b|^2 - 2 a.b, so that it is
    exact for agents far from the origin and bitwise symmetric.
    """
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    return np.einsum("bijk,bijk->bij", diff, diff)


def nearest_point(positions: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Index of the nearest of M fixed points for each agent.

    Parameters
    ----------
    positions : (B, N, 3) array, m
    points : (M, 3) array, m (obstacles)

    Returns
    -------
    (B, N) int64 array, -1 everywhere when M = 0. Ties go to the lowest index.
    """
    B, N, _ = positions.shape
    if len(points) == 0:
        return np.full((B, N), -1, dtype=np.int64)
    diff = positions[:, :, None, :] - points[None, None, :, :]
    d2 = np.einsum("bnmk,bnmk->bnm", diff, diff)
    return np.argmin(d2, axis=2)

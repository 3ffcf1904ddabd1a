"""Samples of a run as the observers see them (:class:`~swarmfield.engine.progress.Observer`).

A :class:`Samples` is a block of consecutive samples t_n = n dt of B swarms: every array has a
leading sample axis S, then the swarm axis B. The engine hands each observer a block of one
sample at every step (:meth:`Samples.one`); a finished record is one block of all its samples
(:meth:`Samples.of_record`). A metric (:mod:`swarmfield.metrics.base`) is therefore computed the
same way on the fly and over a whole record. Quantities that several metrics need (|a_i|, the
true nearest neighbour's distance, the pairs closer than their security distance) are computed
once per block, on first use.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from functools import cached_property
from typing import Any

import numpy as np
from numba import njit, prange

from swarmfield.metrics.per_agent import nearest_distances, norms, velocity_errors
from swarmfield.runtime import kernel_array
from swarmfield.scenario.targets import target_velocities
from swarmfield.sensing.cells import pairs_within
from swarmfield.sensing.neighbourhood import k_nearest

__all__ = ["Samples", "violating_rows", "violating_pairs_of", "nearest_with_distance"]

#: Up to this many agents, the pairs inside their security distance at a sample are found by a
#: compiled scan of every agent for each agent inside; beyond, by a cell list over the agents
#: whose nearest neighbour is that close (:func:`violating_rows`).
SCAN_UP_TO = 256


#: Up to this many agents, the nearest neighbours of a block are found by one compiled scan of
#: every pair (ties to the lowest index, as the engine's searches); beyond, by the cell lists.
NEAREST_SCAN_UP_TO = 512


@njit(cache=True, parallel=True)
def _nearest_scan(x):  # pragma: no cover - compiled
    """Nearest other agent and its distance for every row of x (L, N, 3); -1 and inf where none."""
    L, N, _ = x.shape
    idx = np.full((L, N), -1, dtype=np.int64)
    dist = np.full((L, N), np.inf)
    for m in prange(L * N):
        ell = m // N
        i = m % N
        best = np.inf
        for j in range(N):
            if j != i:
                r0 = x[ell, i, 0] - x[ell, j, 0]
                r1 = x[ell, i, 1] - x[ell, j, 1]
                r2 = x[ell, i, 2] - x[ell, j, 2]
                d = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
                if d < best:  # NaN (a vanished agent) never is
                    best = d
                    idx[ell, i] = j
        dist[ell, i] = best
    return idx, dist


def nearest_with_distance(x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Each agent's true nearest neighbour in x (..., N, 3), ties to the lowest index (-1 where
    none), and its distance (inf where none) when the compiled scan found it (None otherwise)."""
    shape = x.shape
    flat = np.ascontiguousarray(x.reshape(-1, shape[-2], 3), dtype=np.float64)
    if shape[-2] <= NEAREST_SCAN_UP_TO:
        idx, dist = _nearest_scan(flat)
        return idx.reshape(shape[:-1]), dist.reshape(shape[:-1])
    return k_nearest(flat, 1)[..., 0].reshape(shape[:-1]), None


@njit(cache=True)
def _closer(x, ell, i, j, ci):  # pragma: no cover - compiled
    r0 = x[ell, i, 0] - x[ell, j, 0]
    r1 = x[ell, i, 1] - x[ell, j, 1]
    r2 = x[ell, i, 2] - x[ell, j, 2]
    return np.sqrt(r0 * r0 + r1 * r1 + r2 * r2) < ci


@njit(cache=True)
def _pair_scan(x, c, inside):  # pragma: no cover - compiled
    """Rows (l, lo, hi), each pair once, with |x_i - x_j| < max(c_i, c_j) found from the inside
    agents of every row l of x (L, N, 3); a pair both of whose agents find it is kept from the lower."""
    L, N, _ = x.shape
    out = np.empty((16, 3), dtype=np.int64)
    k = 0
    for ell in range(L):
        for i in range(N):
            if not inside[ell, i]:
                continue
            for j in range(N):
                if j == i or not _closer(x, ell, i, j, c[ell, i]):
                    continue
                if j < i and inside[ell, j] and _closer(x, ell, j, i, c[ell, j]):
                    continue  # j found it already
                if k == out.shape[0]:
                    grown = np.empty((2 * k, 3), dtype=np.int64)
                    grown[:k] = out
                    out = grown
                out[k, 0] = ell
                out[k, 1] = min(i, j)
                out[k, 2] = max(i, j)
                k += 1
    return out[:k]


def _pairs_by_cells(x: np.ndarray, c: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(i, j), i < j, with |x_i - x_j| < max(c_i, c_j) at one instant x (N, 3), from the agents
    ``near`` (whose nearest neighbour is within the largest c: both agents of such a pair are)."""
    i, j = pairs_within(x, np.flatnonzero(near), float(np.max(c)))
    r = x[i] - x[j]
    keep = np.sqrt(np.einsum("pk,pk->p", r, r)) < np.maximum(c[i], c[j])
    return i[keep], j[keep]


def violating_rows(x: np.ndarray, c: np.ndarray, inside: np.ndarray, near: np.ndarray | None = None) -> np.ndarray:
    """Every pair closer than max(c_i, c_j) in every row of x (L, N, 3) (c, inside: (L, N)), as rows
    (l, lo, hi), each pair once per row, in order of l.

    Exact: in a pair closer than max(c_i, c_j), the agent with the larger c has its nearest
    neighbour within its own c, so it is ``inside``, and a search of radius c_i around every
    inside agent finds every such pair: one compiled scan over the row. Where ``near`` (L, N) is
    given (the agents whose nearest neighbour is within the row's largest c, which both agents of
    such a pair are) and the swarm is larger than :data:`SCAN_UP_TO`, a cell list over those
    agents alone instead (:func:`~swarmfield.sensing.cells.pairs_within`): the scan reads every
    agent for each inside one, which at 10^6 agents costs more than the step.
    """
    L, N, _ = x.shape
    if near is not None and N > SCAN_UP_TO:
        parts = [np.zeros((0, 3), dtype=np.int64)]
        for ell in range(L):
            i, j = _pairs_by_cells(x[ell], c[ell], near[ell])
            parts.append(np.stack([np.full(len(i), ell), i, j], axis=1))
        return np.concatenate(parts)  # each pair once, (i, j) in order, rows in order
    return _pair_scan(kernel_array(x, np.float64), kernel_array(c, np.float64), kernel_array(inside, np.bool_))


def violating_pairs_of(x: np.ndarray, c: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`violating_rows` of one instant x (N, 3): the pairs (i, j), i < j."""
    rows = violating_rows(x[None], c[None], inside[None])
    return rows[:, 1], rows[:, 2]


@dataclass(frozen=True)
class Samples:
    """A block of S consecutive samples of B swarms, in the engine's internal agent order.

    Attributes
    ----------
    n, t : (S,) sample indices and times (s).
    x, v, applied : (S, B, N, 3) positions, velocities, applied commands (m, m/s, m/s^2).
    saturated, neighbour, obstacle, V : (S, B, N) the bound active, the sensed neighbour and
        obstacle (-1: none), the Lyapunov function V_i (NaN for a law without one).
    target_index : (S, B) the entry in force; v_target : (S, B, 1, 3) or (S, B, N, 3) v* then.
    nearest : (S, B, N) each agent's true nearest neighbour (-1: none).
    c, b : (B, N) security distances and obstacle clearances, in this order.
    ids : (N,) internal index -> agent, or None (identity); inv : its inverse.
    filtered, infeasible, limited, failsafe, info_age, jammed, shortfall : (S, B, N), or None where
        they do not apply.
    law : the law's full output (:class:`~swarmfield.laws.base.LawOutput` with the same leading
        axes), for the recorder; None over a record.

    Any field a metric does not need may be None (a record that kept positions only).
    """

    n: np.ndarray
    t: np.ndarray
    x: np.ndarray
    c: np.ndarray
    b: np.ndarray
    v: np.ndarray | None = None
    applied: np.ndarray | None = None
    saturated: np.ndarray | None = None
    neighbour: np.ndarray | None = None
    obstacle: np.ndarray | None = None
    V: np.ndarray | None = None
    target_index: np.ndarray | None = None
    v_target: np.ndarray | None = None
    nearest: np.ndarray | None = None
    ids: np.ndarray | None = None
    inv: np.ndarray | None = None
    filtered: np.ndarray | None = None
    infeasible: np.ndarray | None = None
    limited: np.ndarray | None = None
    failsafe: np.ndarray | None = None
    info_age: np.ndarray | None = None
    jammed: np.ndarray | None = None
    shortfall: np.ndarray | None = None
    #: (S, B, N, 4) a rigid body's attitude quaternion and rotor speeds (rad/s), or None without one
    attitude: np.ndarray | None = None
    rotor_speeds: np.ndarray | None = None
    law: Any = None

    @classmethod
    def one(cls, n: int, t: float, **arrays) -> Samples:
        """A block of the single sample n at time t: each array given as (B, ...) gains the sample axis."""
        c, b, ids, inv, law = (arrays.pop(k) for k in ("c", "b", "ids", "inv", "law"))
        lifted = {k: None if a is None else a[None] for k, a in arrays.items()}
        if law is not None:
            law = replace(law, **{f.name: getattr(law, f.name)[None] for f in fields(law)})
        return cls(n=np.array([n]), t=np.array([t]), c=c, b=b, ids=ids, inv=inv, law=law, **lifted)

    @classmethod
    def of_record(cls, result) -> Samples:
        """A whole record (every agent at every step) as one block of one swarm (B = 1)."""
        x = result.positions
        N = x.shape[1]

        def lift(a):
            return None if a is None else a[:, None]

        nearest, distance = nearest_with_distance(x) if N >= 2 else (np.full(x.shape[:2], -1), None)
        v_target = target_velocities(result) if result.velocities is not None else None
        S = len(result.t)
        block = cls(
            n=np.arange(S),
            t=np.asarray(result.t, dtype=np.float64),
            x=lift(x),
            c=np.asarray(result.security_distance, dtype=np.float64)[None],
            b=np.asarray(result.obstacle_clearance, dtype=np.float64)[None],
            v=lift(result.velocities),
            applied=lift(result.acceleration),
            saturated=lift(result.saturated),
            neighbour=lift(result.neighbour),
            obstacle=lift(result.obstacle),
            V=lift(result.V),
            target_index=lift(result.target_index),
            v_target=lift(v_target),
            nearest=lift(nearest),
            filtered=lift(result.filtered),
            infeasible=lift(result.infeasible),
            limited=lift(result.limited),
            failsafe=lift(result.failsafe),
            jammed=lift(result.jammed),
            shortfall=lift(getattr(result, "shortfall", None)),
        )
        if distance is not None:  # the scan's distances are the nearest_distance (cached: not computed twice)
            block.__dict__["nearest_distance"] = distance[:, None]
        return block

    @classmethod
    def concat(cls, blocks: list[Samples]) -> Samples:
        """Consecutive blocks (same agent order) as one; the law's full output is not kept."""
        if len(blocks) == 1:
            return replace(blocks[0], law=None)
        first = blocks[0]
        joined = {}
        for f in fields(cls):
            if f.name in ("c", "b", "ids", "inv", "law"):
                continue
            parts = [getattr(blk, f.name) for blk in blocks]
            joined[f.name] = None if parts[0] is None else np.concatenate(parts)
        return cls(**joined, c=first.c, b=first.b, ids=first.ids, inv=first.inv)

    @property
    def S(self) -> int:
        return len(self.n)

    @cached_property
    def anorm(self) -> np.ndarray:
        """|a_i|, (S, B, N)."""
        return norms(self.applied)

    @cached_property
    def nearest_distance(self) -> np.ndarray:
        """Distance to the true nearest neighbour, (S, B, N); inf where there is none (and for a
        vanished agent, whose position is NaN: a NaN would hide every other distance from a minimum).
        Compiled (:func:`~swarmfield.metrics.per_agent.nearest_distances`)."""
        return nearest_distances(self.x, self.nearest)

    @cached_property
    def inside(self) -> np.ndarray:
        """(S, B, N): the nearest neighbour is closer than the agent's own security distance."""
        return self.nearest_distance < self.c[None]

    @cached_property
    def velocity_error(self) -> np.ndarray:
        """max_i |v_i - v*_i|^2 under the entry in force, (S, B); vanished agents (NaN) left out."""
        return np.max(self.velocity_errors, axis=2, initial=0.0)

    @cached_property
    def velocity_errors(self) -> np.ndarray:
        """|v_i - v*_i|^2 under the entry in force, (S, B, N); 0 for a vanished agent (NaN)."""
        return velocity_errors(self.v, self.v_target)

    @cached_property
    def pairs(self) -> np.ndarray:
        """Every pair closer than max(c_i, c_j) at every sample of the block (exact,
        :func:`violating_rows`), as rows (s, b, key) with key = lo * N + hi in agent indices."""
        S, B, N, _ = self.x.shape
        c = np.broadcast_to(self.c[None], (S, B, N)).reshape(S * B, N)
        # the agents that can be in such a pair, for the cell list of a large swarm (violating_rows)
        near = (self.nearest_distance < self.c.max(axis=1)[None, :, None]).reshape(S * B, N) if N > SCAN_UP_TO else None
        rows = violating_rows(self.x.reshape(S * B, N, 3), c, self.inside.reshape(S * B, N), near)
        lo, hi = rows[:, 1], rows[:, 2]
        if self.ids is not None:
            lo, hi = np.minimum(self.ids[lo], self.ids[hi]), np.maximum(self.ids[lo], self.ids[hi])
        return np.stack([rows[:, 0] // B, rows[:, 0] % B, lo * N + hi], axis=1)

"""Samples of a run as the observers see them, and the :class:`Observer` contract.

A :class:`Samples` is a block of consecutive samples t_n = n dt of B swarms: every array has a
leading sample axis S, then the swarm axis B. The engine hands each observer a block of one
sample at every step (:meth:`Samples.one`); a finished record is one block of all its samples
(:meth:`Samples.of_record`). A metric (:mod:`swarmfield.metrics.base`) is therefore computed the
same way on the fly and over a whole record. Quantities that several metrics need (|a_i|, the
true nearest neighbour's distance, the pairs closer than their security distance) are computed
once per block, on first use.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any, Protocol

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from swarmfield.scenario.targets import target_velocities
from swarmfield.sensing.neighbourhood import k_nearest

__all__ = ["Samples", "Observer", "violating_pairs_of"]

#: Up to this many agents inside their security distance at one sample, their pairs are found by a
#: compiled scan of every agent; beyond, through a k-d tree (a jam can hold thousands).
SCAN_UP_TO = 256


@njit(cache=True, parallel=True)
def _scan(x, c, rows):  # pragma: no cover - compiled
    """For each row agent i: the agents j != i with |x_i - x_j| < c_i, as a mask (len(rows), N)."""
    N = x.shape[0]
    out = np.zeros((rows.shape[0], N), dtype=np.bool_)
    for m in prange(rows.shape[0]):
        i = rows[m]
        for j in range(N):
            if j != i:
                r0 = x[i, 0] - x[j, 0]
                r1 = x[i, 1] - x[j, 1]
                r2 = x[i, 2] - x[j, 2]
                out[m, j] = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2) < c[i]
    return out


def violating_pairs_of(x: np.ndarray, c: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i, j), i != j, closer than max(c_i, c_j) at one instant: positions ``x`` (N, 3),
    security distances ``c`` (N,), ``inside`` (N,) the agents whose nearest neighbour is within c_i.

    Exact: in a pair closer than max(c_i, c_j), the agent with the larger c has its nearest
    neighbour within its own c, so it is ``inside``, and a search of radius c_i around every
    inside agent finds every such pair. Returns the two index arrays (each pair once, i < j).
    """
    rows = np.flatnonzero(inside)
    if not len(rows):
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    if len(rows) <= SCAN_UP_TO:
        hit = _scan(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(c, dtype=np.float64), rows)
        a, j = np.nonzero(hit)
        i = rows[a]
    else:
        alive = np.flatnonzero(np.isfinite(x).all(axis=1))  # vanished agents (NaN) are nobody's neighbour
        tree = cKDTree(x[alive])
        found = tree.query_ball_point(x[rows], r=np.nextafter(c[rows], 0.0))
        i = np.repeat(rows, [len(f) for f in found])
        j = alive[np.concatenate([np.asarray(f, dtype=np.int64) for f in found])] if len(i) else np.zeros(0, int)
        keep = i != j
        i, j = i[keep], j[keep]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    keys = np.unique(lo.astype(np.int64) * len(x) + hi)
    return keys // len(x), keys % len(x)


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
    filtered, infeasible, limited, failsafe, info_age : (S, B, N), or None where they do not apply.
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
    law: Any = None
    _pairs: dict = field(default_factory=dict, repr=False, compare=False)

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

        nearest = k_nearest(x, 1)[..., 0] if N >= 2 else np.full(x.shape[:2], -1)
        v_target = target_velocities(result) if result.velocities is not None else None
        S = len(result.t)
        return cls(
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
        )

    @property
    def S(self) -> int:
        return len(self.n)

    @cached_property
    def anorm(self) -> np.ndarray:
        """|a_i|, (S, B, N)."""
        return np.sqrt(np.einsum("sbnk,sbnk->sbn", self.applied, self.applied))

    @cached_property
    def nearest_distance(self) -> np.ndarray:
        """Distance to the true nearest neighbour, (S, B, N); inf where there is none (and for a
        vanished agent, whose position is NaN: a NaN would hide every other distance from a minimum)."""
        has = self.nearest >= 0
        j = np.where(has, self.nearest, 0)
        xj = np.take_along_axis(self.x, j[..., None], axis=2)
        r = self.x - xj
        d = np.sqrt(np.einsum("sbnk,sbnk->sbn", r, r))
        return np.where(has & ~np.isnan(d), d, np.inf)

    @cached_property
    def inside(self) -> np.ndarray:
        """(S, B, N): the nearest neighbour is closer than the agent's own security distance."""
        return self.nearest_distance < self.c[None]

    @cached_property
    def velocity_error(self) -> np.ndarray:
        """max_i |v_i - v*_i|^2 under the entry in force, (S, B); vanished agents (NaN) left out."""
        e = self.v - self.v_target
        ee = np.einsum("sbnk,sbnk->sbn", e, e)
        return np.max(np.where(np.isnan(ee), 0.0, ee), axis=2, initial=0.0)

    def pair_keys(self, s: int, b: int) -> np.ndarray:
        """Keys lo * N + hi (agent indices) of every pair of swarm b closer than max(c_i, c_j) at
        sample s of the block (exact, :func:`violating_pairs_of`); computed once per (s, b)."""
        if (s, b) not in self._pairs:
            i, j = violating_pairs_of(self.x[s, b], self.c[b], self.inside[s, b])
            if self.ids is not None:
                i, j = self.ids[i], self.ids[j]
            N = self.x.shape[2]
            self._pairs[(s, b)] = np.unique(np.minimum(i, j).astype(np.int64) * N + np.maximum(i, j))
        return self._pairs[(s, b)]


class Observer(Protocol):
    """The contract of whatever watches a run: ``update(samples)`` with every block, in order.

    An observer that keeps per-agent state in the engine's order also has ``permute(perm)``
    (new internal k is old internal perm[k]), called when the engine reorders its agents.
    """

    def update(self, samples: Samples) -> None: ...

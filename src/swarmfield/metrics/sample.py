"""One sample of a run as the observers see it, and the :class:`Observer` contract.

The engine builds a :class:`Sample` at every step t_n = n dt and hands it to each
observer (the recorder, the on-the-fly metrics, the per-command and per-fault
responses). Quantities that several observers need (|a_i|, the distance to the
true nearest neighbour) are computed once, on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol

import numpy as np

__all__ = ["Sample", "Observer"]


@dataclass(frozen=True)
class Sample:
    """The state and the command of B swarms at sample n, in the engine's internal agent order.

    Attributes
    ----------
    n, t : sample index and time (s).
    x, v, applied : (B, N, 3) positions, velocities, applied commands.
    saturated, neighbour, obstacle : (B, N) the bound active, the sensed neighbour and obstacle (-1: none).
    law : the law's output (:class:`~swarmfield.laws.base.LawOutput`; ``V`` is V_i).
    target_index : (B,) entry in force; v_target : (B, 1, 3) or (B, N, 3) v* now.
    nearest : (B, N) each agent's true nearest neighbour (-1: none).
    c : (B, N) security distances, in this order.
    ids : (N,) internal index -> agent, or None (identity); inv : its inverse.
    filtered, infeasible, limited, failsafe, info_age : (B, N) or None where they do not apply.
    """

    n: int
    t: float
    x: np.ndarray
    v: np.ndarray
    applied: np.ndarray
    saturated: np.ndarray
    neighbour: np.ndarray
    obstacle: np.ndarray
    law: Any
    target_index: np.ndarray
    v_target: np.ndarray
    nearest: np.ndarray
    c: np.ndarray
    ids: np.ndarray | None = None
    inv: np.ndarray | None = None
    filtered: np.ndarray | None = None
    infeasible: np.ndarray | None = None
    limited: np.ndarray | None = None
    failsafe: np.ndarray | None = None
    info_age: np.ndarray | None = None

    @cached_property
    def anorm(self) -> np.ndarray:
        """|a_i|, (B, N)."""
        return np.sqrt(np.einsum("bnk,bnk->bn", self.applied, self.applied))

    @cached_property
    def nearest_distance(self) -> np.ndarray:
        """Distance to the true nearest neighbour, (B, N); inf where there is none."""
        B = self.x.shape[0]
        has = self.nearest >= 0
        j = np.where(has, self.nearest, 0)
        r = self.x - self.x[np.arange(B)[:, None], j]
        return np.where(has, np.sqrt(np.einsum("bnk,bnk->bn", r, r)), np.inf)

    @cached_property
    def inside(self) -> np.ndarray:
        """(B, N): the nearest neighbour is closer than the agent's own security distance."""
        return self.nearest_distance < self.c

    def agent_pairs(self, b: int, N: int) -> np.ndarray:
        """Keys lo * N + hi (agent indices) of swarm b's agents inside and their nearest neighbours."""
        p = np.flatnonzero(self.inside[b])
        q = self.nearest[b, p]
        if self.ids is not None:
            p, q = self.ids[p], self.ids[q]
        return np.minimum(p, q).astype(np.int64) * N + np.maximum(p, q)


class Observer(Protocol):
    """The contract of whatever watches a run: ``update(sample)`` at every sample, in order.

    An observer that keeps per-agent state in the engine's order also has ``permute(perm)``
    (new internal k is old internal perm[k]), called when the engine reorders its agents.
    """

    def update(self, sample: Sample) -> None: ...

"""Which target (or command) is in force, and when the next takes over.

Targets change only at step boundaries: a ``converged`` trigger fires at the
first sample at which max_i |v_i - v*|^2 <= eps for the active target
(reading R8, docs/method.md) and, under a formation shape, the shape is held
to its tolerance (:mod:`swarmfield.laws.shapes`); a time trigger at the first
sample t_n >= after.
"""

from __future__ import annotations

import numpy as np

from swarmfield.engine.loop import StepInput
from swarmfield.laws.shapes import shape_error
from swarmfield.scenario.targets import current_targets

__all__ = ["TargetSchedule", "next_targets"]


class TargetSchedule:
    """The run's target index per swarm (state of the run, advanced at step boundaries).

    Parameters
    ----------
    scn : the scenario; velocities : (K, 3) or (K, N, 3) its target velocities;
    formation : the :class:`~swarmfield.laws.shapes.FormationSchedule`, or None; B : swarms.
    """

    def __init__(self, scn, velocities: np.ndarray, formation, B: int):
        self.scn = scn
        self.velocities = velocities
        self.formation = formation
        self.index = np.zeros(B, dtype=np.int64)
        self.triggers = [t.after for t in scn.targets]

    def _centres(self, x: np.ndarray) -> np.ndarray:
        """Where each agent's waypoint field is read: its own position, or its estimate of the formation's centre."""
        return x if self.formation is None else self.formation.centre_estimates(x, self.index)

    def v_target(self, x: np.ndarray) -> np.ndarray:
        """v* now at positions ``x`` (B, N, 3): (B, 1, 3) or (B, N, 3)."""
        return current_targets(self.scn, self.velocities, self.index, self._centres(x))

    def now(self, t: float, x: np.ndarray) -> StepInput:
        """The :class:`~swarmfield.engine.loop.StepInput` of the step that starts at ``t`` from positions ``x``."""
        return StepInput(t=t, v_target=self.v_target(x), target_index=self.index.copy())

    def _formed(self, x: np.ndarray, b: int) -> bool:
        plan = self.formation.plan
        k = int(self.index[b])
        if not plan.has_shape[k]:
            return True
        return bool(shape_error(x[b][None], np.array([k]), plan)[0] <= plan.tolerance[k])

    def advance(self, y: np.ndarray, t_next: float) -> None:
        """At the boundary t_next, after a step to state ``y``: the next entries that take over."""
        formed = None if self.formation is None else (lambda b, x=y[0]: self._formed(x, b))
        self.index = next_targets(
            self.index,
            y[1],
            self.v_target(y[0]),
            len(self.velocities),
            self.triggers,
            t_next,
            self.scn.convergence_tolerance,
            formed,
        )


def next_targets(tidx, v, v_target, count, triggers, t_next, eps, formed=None):
    """Advance each swarm's target index at a step boundary (see module doc); ``v_target`` is v* now;
    ``formed(b)``: whether swarm b holds its formation shape (a ``converged`` trigger waits for it too)."""
    tidx = tidx.copy()
    last = count - 1
    for b in np.flatnonzero(tidx < last):
        trig = triggers[tidx[b] + 1]
        if trig == "converged":
            e = v[b] - v_target[b]
            ee = np.einsum("nk,nk->n", e, e)
            if np.max(np.where(np.isnan(ee), 0.0, ee), initial=0.0) <= eps and (formed is None or formed(b)):
                tidx[b] += 1
        elif t_next >= trig - 1e-12:
            tidx[b] += 1
    return tidx

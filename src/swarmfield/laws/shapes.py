"""Formation shapes: slots, their assignment, the plan of shapes over the timeline, and the shape error.

Shapes come with the commands (``commands[].formation``, or
``targets[].formation``) and change with them: a *formation change*. Slots
are given to agents by index (slot i to agent i), or by the assignment of
least total squared distance (``assign: optimal``, the Hungarian method of
:func:`scipy.optimize.linear_sum_assignment`) from where the swarm is
expected to be: the previous shape's slots, or the initial positions
(centred) for the first shape. For straight-line motion that assignment is
the one of Turpin, Michael and Kumar's CAPT (IJRR 33(8), 2014), under which
straight paths between well-spaced slots do not cross. It is computed once,
from the scenario (not from the state at the trigger), so a run is a
function of its scenario and seed. Slots are centred (their mean is zero),
so that r_i is also agent i's offset from the formation's centre.

A waypoint under a slot shape is flown by the formation's centre: agent i
takes v*_i from the waypoint field at x_i - r_i, its own estimate of that
centre (:func:`swarmfield.scenario.targets.current_targets`), so that the shape
gathers around the waypoint instead of every agent aiming at it.

:func:`formation_error` measures the shape: for slots, the largest
distance of an agent from its slot once the translation is taken out,
max_i |(x_i - mean x) - r_i| (m); for a spacing, the largest deviation of
an agent's nearest-neighbour distance from d. A ``converged`` trigger while
a shape is active also waits for this error to be within the shape's
``tolerance``. The law that holds the shapes is :mod:`swarmfield.laws.formation`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from swarmfield.config.swarm import Lattice
from swarmfield.scenario.generators import lattice_formation
from swarmfield.sensing.neighbourhood import Neighbourhood, k_nearest

__all__ = [
    "FormationPlan",
    "FormationSchedule",
    "formation_plan",
    "slot_offsets",
    "assign_slots",
    "formation_error",
    "shape_error",
    "MAX_OPTIMAL_ASSIGNMENT",
]

#: ``assign: optimal`` is O(N^3) in time and O(N^2) in memory; above this many agents it is refused.
MAX_OPTIMAL_ASSIGNMENT = 5000


def slot_offsets(shape, n: int) -> np.ndarray:
    """The slots of a slot shape, centred (mean zero), in slot order: (n, 3) m."""
    if shape.offsets is not None:
        slots = np.asarray(shape.offsets, dtype=np.float64).reshape(-1, 3)
    elif shape.lattice is not None:
        slots = lattice_formation(Lattice(shape=shape.lattice.shape, spacing=shape.lattice.spacing))[0]
    else:
        angle = 2.0 * np.pi * np.arange(n) / n
        r = shape.ring.radius
        slots = np.stack([r * np.cos(angle), r * np.sin(angle), np.zeros(n)], axis=1)
    return slots - slots.mean(axis=0)


def assign_slots(reference: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Slots reordered so that agent i gets the slot of least total squared distance from ``reference``.

    Parameters
    ----------
    reference : (N, 3) where the agents are expected to be, relative to their centre, m.
    slots : (N, 3) centred slots, m.

    Returns
    -------
    (N, 3): row i is agent i's slot.
    """
    ref = reference - reference.mean(axis=0)
    cost = np.einsum("ik,ik->i", ref, ref)[:, None] - 2.0 * ref @ slots.T + np.einsum("jk,jk->j", slots, slots)[None]
    from scipy.optimize import linear_sum_assignment  # lazy: the start of every process

    rows, cols = linear_sum_assignment(cost)
    return slots[cols[np.argsort(rows)]]


@dataclass(frozen=True)
class FormationPlan:
    """The shape in force under each target (or command) index k.

    Attributes
    ----------
    slots : (K, N, 3) m, agent i's slot under entry k; NaN where entry k holds a spacing or no shape.
    spacing : (K,) m, the spacing under entry k; NaN where it holds slots or no shape.
    tolerance : (K,) m, the formation tolerance (NaN without a shape).
    """

    slots: np.ndarray
    spacing: np.ndarray
    tolerance: np.ndarray

    @property
    def has_shape(self) -> np.ndarray:
        """(K,) bool: some shape is in force under entry k."""
        return np.isfinite(self.tolerance)


def formation_plan(scn, initial_positions: np.ndarray) -> FormationPlan | None:
    """The :class:`FormationPlan` of ``scn`` (None when no entry gives a formation).

    A shape stays in force until the next entry that gives one. Optimal
    assignment starts from the previous slots, or from ``initial_positions``
    (N, 3) for the first slot shape or after a spacing.
    """
    entries = scn.targets
    if not any(t.formation is not None for t in entries):
        return None
    K, n = len(entries), len(initial_positions)
    slots = np.full((K, n, 3), np.nan)
    spacing = np.full(K, np.nan)
    tolerance = np.full(K, np.nan)
    previous = None  # the slots last in force
    for k, tgt in enumerate(entries):
        shape = tgt.formation
        if shape is None:
            if k:
                slots[k], spacing[k], tolerance[k] = slots[k - 1], spacing[k - 1], tolerance[k - 1]
            continue
        tolerance[k] = shape.tolerance
        if shape.spacing is not None:
            spacing[k] = shape.spacing
            previous = None
            continue
        s = slot_offsets(shape, n)
        if shape.assign == "optimal":
            s = assign_slots(initial_positions if previous is None else previous, s)
        slots[k] = previous = s
    return FormationPlan(slots, spacing, tolerance)


@dataclass(frozen=True)
class FormationSchedule:
    """The plan, read at each step under the entry in force in each swarm (``active``, (B,) int)."""

    plan: FormationPlan

    def attach(self, nb: Neighbourhood, active: np.ndarray) -> Neighbourhood:
        """``nb`` with own slots, the neighbours' slots and the spacing of the shape in force."""
        slot = self.plan.slots[active]  # (B, N, 3)
        slot_j = None  # every swarm under a spacing: no slots to gather
        if slot.shape[1] and np.isfinite(slot[:, 0, 0]).any():
            b = np.arange(slot.shape[0])[:, None, None]
            slot_j = slot[b, np.where(nb.present, nb.index, 0)]
        return replace(
            nb, formation_slot=slot, formation_slot_j=slot_j, formation_spacing=self.plan.spacing[active][:, None]
        )

    def centre_estimates(self, x: np.ndarray, active: np.ndarray) -> np.ndarray:
        """x_i - r_i under slot shapes (each agent's estimate of the formation's centre); x elsewhere."""
        slot = self.plan.slots[active]
        return np.where(np.isfinite(slot), x - slot, x)


def formation_error(result) -> np.ndarray | None:
    """Distance from the shape in force at every recorded sample, (S,) m (module docstring); NaN
    where no shape is in force; None when the scenario gives none or the record is partial."""
    plan = getattr(result, "formation", None)
    if plan is None or not result.complete:
        return None
    return shape_error(result.positions, result.target_index, plan)


def shape_error(x: np.ndarray, tidx: np.ndarray, plan: FormationPlan) -> np.ndarray:
    """:func:`formation_error` of positions ``x`` (S, N, 3) under entries ``tidx`` (S,), m."""
    S = x.shape[0]
    out = np.full(S, np.nan)
    slots = plan.slots[tidx]  # (S, N, 3)
    by_slot = np.isfinite(slots[:, 0, 0]) if x.shape[1] else np.zeros(S, dtype=bool)
    if by_slot.any():
        xs, rs = x[by_slot], slots[by_slot]
        alive = np.isfinite(xs[..., 0])
        # centre and slots of the live agents only (a vanished agent leaves its slot)
        w = alive[..., None]
        cnt = np.maximum(alive.sum(axis=1), 1)[:, None]
        xc = np.where(w, xs, 0.0).sum(axis=1) / cnt
        rc = np.where(w, rs, 0.0).sum(axis=1) / cnt
        e = (xs - xc[:, None]) - (rs - rc[:, None])
        dist = np.sqrt(np.einsum("snk,snk->sn", e, e))
        out[by_slot] = np.where(alive, dist, -np.inf).max(axis=1, initial=0.0)
    by_spacing = np.isfinite(plan.spacing[tidx])
    for s0 in range(0, S, 64):  # nearest neighbours in chunks of samples: O(chunk N^2) memory at most
        rows = np.flatnonzero(by_spacing[s0 : s0 + 64]) + s0
        if not len(rows) or x.shape[1] < 2:
            continue
        xs = x[rows]
        j = k_nearest(xs, 1)[..., 0]
        xj = np.take_along_axis(xs, np.maximum(j, 0)[..., None], axis=1)
        nn = np.sqrt(np.einsum("snk,snk->sn", xs - xj, xs - xj))
        dev = np.abs(nn - plan.spacing[tidx[rows]][:, None])
        out[rows] = np.where((j >= 0) & np.isfinite(dev), dev, -np.inf).max(axis=1, initial=0.0)
    return out

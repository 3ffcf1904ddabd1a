"""``formation``: a formation law, the shapes it holds, and how far a swarm is from its shape.

The thesis's future work asks for one framework of potentials for
formation, migration and obstacle avoidance. This law adds a shape term and
velocity alignment to the attractive velocity term, and the thesis's
repulsive and obstacle potentials as forces (as :mod:`swarmfield.apf`):

    u_i/m_i = -k (v_i - v*_i)                                    navigation (v*: velocity or waypoint)
              - k_a mean_{j in N_i} (v_i - v_j)                  velocity alignment
              - k_p mean_{j in N_i} e_ij                         shape
              - k_r sum_j grad V_r(D_ij) - k_o sum_o grad V_o(B_io)   repulsion (optional)

over the sensed neighbours N_i (the ``controller.neighbours`` nearest within
``swarm.sensing_range``). The shape error e_ij takes one of two forms:

*slots* (``offsets``, ``lattice``, ``ring``): agent i holds slot r_i and
knows its neighbours' slots r_j (they broadcast them, as they broadcast
their state); with desired relative positions
    e_ij = (x_i - x_j) - (r_i - r_j),
displacement-based formation control (Oh, Park and Ahn, Automatica 53,
2015, Sec. 4). With xi_i = x_i - r_i the term is a consensus on xi over the
sensing graph: the formation is reached up to a translation, which the
target velocity moves, whenever the graph stays connected.

*spacing*: only a distance d is given; every neighbour within ``ratio`` d
is driven to distance d along the line of centres,
    e_ij = (|x_i - x_j| - d) (x_i - x_j)/|x_i - x_j|,
the gradient of sum_j (|x_ij| - d)^2 / 2: an alpha-lattice in the sense of
Olfati-Saber (2006), without his sigma-norm and bump functions.

The means make k_p (1/s^2) and k_a (1/s) independent of how many
neighbours are sensed. Slots are centred (their mean is zero), so that
r_i is also agent i's offset from the formation's centre.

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
function of its scenario and seed.

A waypoint under a slot shape is flown by the formation's centre: agent i
takes v*_i from the waypoint field at x_i - r_i, its own estimate of that
centre (:func:`swarmfield.commands.current_targets`), so that the shape
gathers around the waypoint instead of every agent aiming at it.

:func:`formation_error` measures the shape: for slots, the largest
distance of an agent from its slot once the translation is taken out,
max_i |(x_i - mean x) - r_i| (m); for a spacing, the largest deviation of
an agent's nearest-neighbour distance from d. A ``converged`` trigger while
a shape is active also waits for this error to be within the shape's
``tolerance``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from typing import Annotated

import numpy as np
from pydantic import Field

from .apf import GradientAPF
from .law import potential_settings, register_law
from .scenario import StrictModel
from .sensing import Neighbourhood, k_nearest

__all__ = ["FormationLaw", "FormationPlan", "FormationSchedule", "formation_plan", "slot_offsets",
           "assign_slots", "formation_error", "MAX_OPTIMAL_ASSIGNMENT"]  # fmt: skip

#: ``assign: optimal`` is O(N^3) in time and O(N^2) in memory; above this many agents it is refused.
MAX_OPTIMAL_ASSIGNMENT = 5000


def slot_offsets(shape, n: int) -> np.ndarray:
    """The slots of a slot shape, centred (mean zero), in slot order: (n, 3) m."""
    if shape.offsets is not None:
        slots = np.asarray(shape.offsets, dtype=np.float64).reshape(-1, 3)
    elif shape.lattice is not None:
        from .scenario import Lattice
        from .swarm import lattice_formation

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
    from scipy.optimize import linear_sum_assignment

    ref = reference - reference.mean(axis=0)
    cost = np.einsum("ik,ik->i", ref, ref)[:, None] - 2.0 * ref @ slots.T + np.einsum("jk,jk->j", slots, slots)[None]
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


@dataclass
class FormationSchedule:
    """The plan and, per swarm, the entry in force (set by the simulator at each step)."""

    plan: FormationPlan
    active: np.ndarray  # (B,) int, the target index of each swarm

    def attach(self, nb: Neighbourhood) -> Neighbourhood:
        """``nb`` with own slots, the neighbours' slots and the spacing of the shape in force."""
        slot = self.plan.slots[self.active]  # (B, N, 3)
        slot_j = None  # every swarm under a spacing: no slots to gather
        if slot.shape[1] and np.isfinite(slot[:, 0, 0]).any():
            b = np.arange(slot.shape[0])[:, None, None]
            slot_j = slot[b, np.where(nb.present, nb.index, 0)]
        return replace(nb, formation_slot=slot, formation_slot_j=slot_j,
                       formation_spacing=self.plan.spacing[self.active][:, None])

    def centre_estimates(self, x: np.ndarray) -> np.ndarray:
        """x_i - r_i under slot shapes (each agent's estimate of the formation's centre); x elsewhere."""
        slot = self.plan.slots[self.active]
        return np.where(np.isfinite(slot), x - slot, x)


class FormationParams(StrictModel):
    """``controller.params`` of ``formation``: shape gain k_p (1/s^2), alignment gain k_a (1/s),
    and the interaction range of a spacing as a multiple of it."""

    k_p: Annotated[float, Field(ge=0)] = 1.0
    k_a: Annotated[float, Field(ge=0)] = 1.0
    ratio: Annotated[float, Field(gt=1)] = 1.2


@dataclass(frozen=True)
class FormationLaw:
    """The law of the module docstring; gains fixed (see :func:`make`). Needs ``nb.formation_slot`` and
    ``nb.formation_spacing``. ``base`` gives the navigation term and the potentials' forces: it is
    :class:`~swarmfield.apf.GradientAPF`, to which this law adds alignment and shape."""

    base: GradientAPF
    k_p: float
    k_a: float
    ratio: float

    senses = "neighbourhood"

    def __call__(self, nb: Neighbourhood) -> np.ndarray:
        """Desired u_i/m_i, (B, N, 3) m/s^2."""
        present = nb.present
        count = np.maximum(present.sum(axis=2), 1)[..., None]  # (B, N, 1)
        align = -self.k_a * np.einsum("bnk,bnkd->bnd", present, nb.w) / count
        shape = np.zeros_like(nb.x)
        if nb.formation_slot is not None and nb.formation_slot_j is not None:
            # swarms under a slot shape (the others' slots are NaN): sum_j (x_i - x_j) - (r_i - r_j)
            with_slots = np.isfinite(nb.formation_slot[..., 0])
            rel = nb.p - (nb.formation_slot[:, :, None, :] - nb.formation_slot_j)
            use = present & with_slots[..., None]
            shape -= self.k_p * np.einsum("bnk,bnkd->bnd", use, np.nan_to_num(rel)) / count
        spacing = nb.formation_spacing
        if spacing is not None and np.isfinite(spacing).any():
            # swarms under a spacing (NaN under slots): neighbours within ratio d driven to d
            d = np.nan_to_num(spacing)[..., None]  # (B, 1, 1)
            dist = np.sqrt(np.einsum("bnkd,bnkd->bnk", nb.p, nb.p))
            near = present & np.isfinite(spacing)[..., None] & (dist <= self.ratio * d) & (dist > 0)
            unit = nb.p / np.where(dist > 0, dist, 1.0)[..., None]
            pull = np.where(near, dist - d, 0.0)
            shape -= self.k_p * np.einsum("bnk,bnkd->bnd", pull, unit) / np.maximum(near.sum(axis=2), 1)[..., None]
        return self.base(nb) + align + shape


@register_law("formation")
def make(ctl, params: FormationParams | None = None) -> FormationLaw:
    """Build from the ``controller`` section (``params``: :class:`FormationParams`)."""
    params = params or FormationParams()
    return FormationLaw(base=GradientAPF(k=ctl.k, **potential_settings(ctl)), **params.model_dump())


make.Params = FormationParams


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
        rows = np.flatnonzero(by_spacing[s0:s0 + 64]) + s0
        if not len(rows) or x.shape[1] < 2:
            continue
        xs = x[rows]
        j = k_nearest(xs, 1)[..., 0]
        xj = np.take_along_axis(xs, np.maximum(j, 0)[..., None], axis=1)
        nn = np.sqrt(np.einsum("snk,snk->sn", xs - xj, xs - xj))
        dev = np.abs(nn - plan.spacing[tidx[rows]][:, None])
        out[rows] = np.where((j >= 0) & np.isfinite(dev), dev, -np.inf).max(axis=1, initial=0.0)
    return out

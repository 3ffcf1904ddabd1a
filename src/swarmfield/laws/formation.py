"""``formation``: a formation law, the shapes it holds, and how far a swarm is from its shape.

The thesis's future work asks for one framework of potentials for
formation, migration and obstacle avoidance. This law adds a shape term and
velocity alignment to the attractive velocity term, and the thesis's
repulsive and obstacle potentials as forces (as :mod:`swarmfield.laws.apf`):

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

The shapes, their assignment and the shape error are :mod:`swarmfield.laws.shapes`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field

from swarmfield.config.types import StrictModel
from swarmfield.errors import ScenarioError
from swarmfield.laws.apf import GradientAPF
from swarmfield.laws.base import Law
from swarmfield.laws.kernels import FORMATION, law_params
from swarmfield.laws.shapes import MAX_OPTIMAL_ASSIGNMENT, slot_offsets
from swarmfield.laws.thesis import potential_settings
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["FormationLaw", "FormationParams"]


class FormationParams(StrictModel):
    """``controller.params`` of ``formation``: shape gain k_p (1/s^2), alignment gain k_a (1/s),
    and the interaction range of a spacing as a multiple of it."""

    k_p: Annotated[float, Field(ge=0)] = 1.0
    k_a: Annotated[float, Field(ge=0)] = 1.0
    ratio: Annotated[float, Field(gt=1)] = 1.2


@dataclass(frozen=True)
class FormationLaw(Law):
    """The law of the module docstring; gains fixed (see :meth:`from_scenario`). Needs ``nb.formation_slot`` and
    ``nb.formation_spacing``. ``base`` gives the navigation term and the potentials' forces: it is
    :class:`~swarmfield.laws.apf.GradientAPF`, to which this law adds alignment and shape."""

    base: GradientAPF
    k_p: float
    k_a: float
    ratio: float

    Params = FormationParams
    senses = "neighbourhood"
    needs_formation = True
    potentials = True  # its base, the gradient APF, reads the scenario's families
    default_potential = "gradient"

    @classmethod
    def from_scenario(cls, scn, params: FormationParams | None = None) -> FormationLaw:
        """Build from the ``controller`` section (``params``: :class:`FormationParams`)."""
        params = params or FormationParams()
        return cls(base=GradientAPF(k=scn.controller.k, **potential_settings(scn.controller)), **params.model_dump())

    @classmethod
    def check(cls, scn) -> None:
        """A shape from the first entry on; each shape fits the swarm and keeps slots apart."""
        label = "commands" if scn.commands else "targets"
        if scn.targets[0].formation is None:
            raise ScenarioError(
                f"{label}[0].formation", "controller.law 'formation' needs a formation from the first entry"
            )
        check_shapes(scn, label)

    def compiled(self) -> np.ndarray | None:
        prm = self.base.potential_params()
        return (
            None if prm is None else law_params(FORMATION, **prm, k_p=self.k_p, k_a=self.k_a, spacing_ratio=self.ratio)
        )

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


def check_shapes(scn, label: str) -> None:
    """The ``formation`` entries of the targets (or commands, ``label``), against the swarm."""
    n = scn.n_agents
    c = float(np.max(np.atleast_1d(scn.swarm.security_distance)))
    for i, shape in ((i, t.formation) for i, t in enumerate(scn.targets) if t.formation is not None):
        where = f"{label}[{i}].formation"
        keys = [k for k in ("offsets", "lattice", "ring", "spacing") if getattr(shape, k) is not None]
        if len(keys) != 1:
            raise ScenarioError(where, "needs exactly one of offsets, lattice, ring, spacing")
        if shape.offsets is not None and len(shape.offsets) != n:
            raise ScenarioError(f"{where}.offsets", f"has {len(shape.offsets)} entries for {n} agents")
        if shape.lattice is not None and int(np.prod(shape.lattice.shape)) != n:
            raise ScenarioError(
                f"{where}.lattice.shape", f"holds {int(np.prod(shape.lattice.shape))} slots for {n} agents"
            )
        if shape.spacing is not None:
            if shape.spacing <= c:
                raise ScenarioError(f"{where}.spacing", f"must exceed the security distance ({c:g} m)")
            if "assign" in shape.model_fields_set:
                raise ScenarioError(f"{where}.assign", "applies to offsets, lattice and ring (slots), not to a spacing")
            continue
        slots = slot_offsets(shape, n)
        from scipy.spatial import cKDTree  # lazy: scipy.spatial is 0.4 s of every process's start

        close = sorted(cKDTree(slots).query_pairs(np.nextafter(c, 0.0)))
        if close:
            a, b = close[0]
            dist = float(np.linalg.norm(slots[a] - slots[b]))
            raise ScenarioError(
                where, f"slots {a} and {b} are {dist:.4g} m apart, within the security distance ({c:g} m)"
            )
        if shape.assign == "optimal" and n > MAX_OPTIMAL_ASSIGNMENT:
            raise ScenarioError(
                f"{where}.assign",
                f"optimal assignment is O(N^3): at most {MAX_OPTIMAL_ASSIGNMENT} agents ({n} here); use index",
            )

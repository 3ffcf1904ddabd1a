"""``gradient_apf``: the classic artificial-potential-field law, a force along the line of centres.

    u_i/m_i = -k (v_i - v*) - k_r sum_j grad_{x_i} V_r(D_ij) - k_o sum_o grad_{x_i} V_o(B_io)

over the sensed neighbours j (``controller.neighbours`` nearest within the
sensing range) and every obstacle o, with the thesis's potentials
(``controller.repulsive``, ``controller.obstacle``: the same families, gains
and exponents) and the exact chain rule:

    D_ij = q_ij^2,  q_ij = |x_i - x_j|^2 - c_i^2,
    grad_{x_i} V_r(D_ij) = V_r'(D_ij) 4 q_ij (x_i - x_j).

Unlike the thesis's law (Eq. 2.46), which only rescales -(v_i - v*), this
force turns the command away from a neighbour. Units: V_r is
dimensionless, so k_r is in m^2/s^2 here (a force per unit mass times a
length), unlike the thesis's dimensionless k_r; the same number means a
different strength.

Note what D = q^2 implies: V_r peaks on the security sphere (q = 0) and
falls again inside it, so inside the sphere the gradient points *inward*.
A law built on D repels only from outside; this is the potential of the
thesis, taken as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmfield.config.types import StrictModel
from swarmfield.laws.base import Law
from swarmfield.laws.kernels import APF, family_code, law_params
from swarmfield.laws.potentials import PotentialFamily
from swarmfield.laws.thesis import SINGULAR_GAIN, potential_settings
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["GradientAPF", "potential_force"]


def potential_force(
    family: PotentialFamily, p: int, gain: float, r: np.ndarray, clearance: np.ndarray, present: np.ndarray
) -> np.ndarray:
    """-gain * grad_x V(D) summed over the last-but-one axis.

    Parameters
    ----------
    family, p, gain : the potential, its exponent and gain (m^2/s^2).
    r : (B, N, K, 3) x_i - x_other, m.
    clearance : (B, N) or (B, N, K) c_i or b_i, m.
    present : (B, N, K) bool, which terms count.

    Returns
    -------
    (B, N, 3) acceleration, m/s^2.
    """
    if gain == 0.0 or r.shape[2] == 0:
        return np.zeros(r.shape[:2] + (3,))
    cl = clearance if clearance.ndim == 3 else clearance[..., None]
    q = np.einsum("bnkd,bnkd->bnk", r, r) - cl * cl
    with np.errstate(invalid="ignore", over="ignore"):
        slope = family.derivative(q * q, p) * 4.0 * q
    # On the sphere the gradient family's slope is -inf * 0: the force there is
    # unbounded outward; take a huge finite one (saturation bounds it).
    slope = np.nan_to_num(slope, nan=-SINGULAR_GAIN, posinf=SINGULAR_GAIN, neginf=-SINGULAR_GAIN)
    slope = np.where(present, slope, 0.0)
    return -gain * np.einsum("bnk,bnkd->bnd", slope, r)


class GradientAPFParams(StrictModel):
    """``gradient_apf`` has no parameters of its own: it reads k, repulsive and obstacle."""


@dataclass(frozen=True)
class GradientAPF(Law):
    """The law of the module docstring; gains fixed (see :meth:`from_scenario`)."""

    k: float
    repulsive: PotentialFamily
    k_r: float
    p: int
    obstacle: PotentialFamily
    k_o: float
    s: int

    Params = GradientAPFParams
    senses = "neighbourhood"
    potentials = True
    default_potential = "gradient"

    @classmethod
    def from_scenario(cls, scn, params=None) -> GradientAPF:
        """Gains and potentials from the ``controller`` section."""
        return cls(k=scn.controller.k, **potential_settings(scn.controller))

    def potential_params(self) -> dict | None:
        """k, then the repulsive and obstacle families' codes, gains and exponents, as fields of
        :data:`~swarmfield.laws.kernels.LAW_PARAMS` (None: a user family)."""
        rep, ob = family_code(self.repulsive), family_code(self.obstacle)
        if rep is None or ob is None:
            return None
        return {
            "k": self.k,
            "family": rep,
            "k_r": self.k_r,
            "p": self.p,
            "obstacle_family": ob,
            "k_o": self.k_o,
            "s": self.s,
        }

    def compiled(self) -> np.ndarray | None:
        prm = self.potential_params()
        return None if prm is None else law_params(APF, **prm)

    def __call__(self, nb: Neighbourhood) -> np.ndarray:
        """Desired u_i/m_i, (B, N, 3) m/s^2."""
        u = -self.k * (nb.v - nb.v_target)
        u = u + potential_force(self.repulsive, self.p, self.k_r, nb.p, nb.c, nb.present)
        M = nb.p_o.shape[2]
        if M:
            every = np.ones(nb.p_o.shape[:3], dtype=bool)
            u = u + potential_force(self.obstacle, self.s, self.k_o, nb.p_o, nb.b, every)
        return u

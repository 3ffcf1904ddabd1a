"""``olfati_saber``: flocking with a virtual leader's velocity, Olfati-Saber (2006), Algorithm 2.

R. Olfati-Saber, "Flocking for multi-agent dynamic systems: algorithms and
theory", IEEE Trans. Automatic Control 51(3), 2006. With q_i, p_i an agent's
position and velocity and N_i its sensed neighbours within the interaction
range r:

    u_i = c1a sum_j phi_a(||q_j - q_i||_s) n_ij            (gradient term)
        + c2a sum_j a_ij(q) (p_j - p_i)                    (velocity consensus)
        - c2g (p_i - p_r)                                  (navigational feedback)

    ||z||_s  = (sqrt(1 + eps |z|^2) - 1) / eps             (sigma-norm, Eq. 8)
    n_ij     = (q_j - q_i) / sqrt(1 + eps |q_j - q_i|^2)
    rho_h(z) = 1 on [0, h), (1 + cos(pi (z - h)/(1 - h)))/2 on [h, 1], else 0   (bump, Eq. 10)
    a_ij     = rho_h(||q_j - q_i||_s / r_a),  r_a = ||r||_s,  d_a = ||d||_s
    phi_a(z) = rho_h(z / r_a) phi(z - d_a)
    phi(z)   = ((a + b) s1(z + c0) + (a - b)) / 2,  s1(z) = z / sqrt(1 + z^2),  c0 = |a - b| / sqrt(4ab)

The gradient term drives neighbour distances to the lattice spacing d (an
alpha-lattice: |q_j - q_i| = d for every neighbour within r, Eq. 11). The
navigational feedback steers toward the target velocity v* = p_r with gain
c2g = ``controller.k``. Algorithm 2's position feedback -c1g (q_i - q_r)
needs a reference position that the thesis's scenarios do not give (they
set a target velocity only); it is not implemented, so c1g = 0. Without it
the paper notes a flock can fragment; the lattice property holds within
each connected group.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field

from swarmfield.config.types import StrictModel
from swarmfield.laws.base import Law
from swarmfield.laws.kernels import OLFATI_SABER, law_params
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["OlfatiSaber", "sigma_norm", "bump"]


def sigma_norm(z2: np.ndarray, eps: float) -> np.ndarray:
    """||z||_s from |z|^2 (Eq. 8)."""
    return (np.sqrt(1.0 + eps * z2) - 1.0) / eps


def bump(z: np.ndarray, h: float) -> np.ndarray:
    """rho_h(z) (Eq. 10): 1 below h, a cosine down to 0 at 1, 0 beyond."""
    mid = 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h)))
    return np.where(z < h, 1.0, np.where(z <= 1.0, mid, 0.0))


class OlfatiSaberParams(StrictModel):
    """``controller.params`` of ``olfati_saber`` (defaults: the paper's Sec. VIII, d = 2 m)."""

    d: Annotated[float, Field(gt=0)] = 2.0
    ratio: Annotated[float, Field(gt=1)] = 1.2
    epsilon: Annotated[float, Field(gt=0, lt=1)] = 0.1
    a: Annotated[float, Field(gt=0)] = 5.0
    b: Annotated[float, Field(gt=0)] = 5.0
    h: Annotated[float, Field(gt=0, lt=1)] = 0.2
    c1_alpha: Annotated[float, Field(ge=0)] = 1.0
    c2_alpha: Annotated[float, Field(ge=0)] = 1.0


@dataclass(frozen=True)
class OlfatiSaber(Law):
    """Algorithm 2 (gains fixed). ``d`` spacing (m), interaction range r = ratio * d (m)."""

    k: float
    d: float
    ratio: float = 1.2
    epsilon: float = 0.1
    a: float = 5.0
    b: float = 5.0
    h: float = 0.2
    c1_alpha: float = 1.0
    c2_alpha: float = 1.0

    Params = OlfatiSaberParams
    senses = "neighbourhood"

    @classmethod
    def from_scenario(cls, scn, params: OlfatiSaberParams | None = None) -> OlfatiSaber:
        """Build from the ``controller`` section (``params``: :class:`OlfatiSaberParams`)."""
        return cls(k=scn.controller.k, **(params or OlfatiSaberParams()).model_dump())

    def phi(self, z: np.ndarray) -> np.ndarray:
        """phi(z), the uneven sigmoid of Eq. 15 (units of u)."""
        a, b = self.a, self.b
        c0 = abs(a - b) / np.sqrt(4.0 * a * b)
        s = z + c0
        return 0.5 * ((a + b) * s / np.sqrt(1.0 + s * s) + (a - b))

    def compiled(self) -> np.ndarray:
        names = ("k", "d", "ratio", "epsilon", "a", "b", "h", "c1_alpha", "c2_alpha")
        return law_params(OLFATI_SABER, **{name: getattr(self, name) for name in names})

    def __call__(self, nb: Neighbourhood) -> np.ndarray:
        """Desired u_i/m_i, (B, N, 3) m/s^2."""
        eps = self.epsilon
        r = self.ratio * self.d
        r_a = sigma_norm(np.float64(r * r), eps)
        d_a = sigma_norm(np.float64(self.d * self.d), eps)
        z2 = np.einsum("bnkd,bnkd->bnk", nb.p, nb.p)
        z = sigma_norm(z2, eps)
        inside = nb.present & (z2 < r * r)
        phi_a = np.where(inside, bump(z / r_a, self.h) * self.phi(z - d_a), 0.0)
        # n_ij = (q_j - q_i)/sqrt(1 + eps |.|^2), and q_j - q_i = -p
        n = -nb.p / np.sqrt(1.0 + eps * z2)[..., None]
        a_ij = np.where(inside, bump(z / r_a, self.h), 0.0)
        grad = np.einsum("bnk,bnkd->bnd", phi_a, n)
        consensus = np.einsum("bnk,bnkd->bnd", a_ij, -nb.w)  # p_j - p_i = -w
        return self.c1_alpha * grad + self.c2_alpha * consensus - self.k * (nb.v - nb.v_target)

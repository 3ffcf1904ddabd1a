"""``reynolds``: separation, alignment and cohesion (Reynolds, 1987), with migration to v*.

C. W. Reynolds, "Flocks, herds and schools: a distributed behavioral
model", SIGGRAPH 1987. Over the sensed neighbours j within each rule's
radius, with p_ij = x_i - x_j and n_s, n_a, n_c the counts in range:

    separation  s_i = sum_{|p_ij| < r_s} p_ij / |p_ij|^2           (1/m; away, stronger when close)
    alignment   l_i = mean_{|p_ij| < r_a} (v_j - v_i)              (m/s)
    cohesion    h_i = mean_{|p_ij| < r_c} (x_j - x_i)              (m)
    u_i/m_i = w_s s_i + w_a l_i + w_c h_i - k (v_i - v*)

Weights carry the units that make each term an acceleration: w_s in
m^2/s^2, w_a in 1/s, w_c in 1/s^2. Reynolds gives the rules, not numbers;
the defaults are ours, scaled to a 1 m security distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field

from swarmfield.config.types import StrictModel
from swarmfield.laws.base import Law
from swarmfield.laws.kernels import REYNOLDS, law_params
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["Reynolds"]


class Rule(StrictModel):
    weight: Annotated[float, Field(ge=0)]
    radius: Annotated[float, Field(gt=0)]


class ReynoldsParams(StrictModel):
    """``controller.params`` of ``reynolds``: one {weight, radius} per rule."""

    separation: Rule = Rule(weight=20.0, radius=3.0)
    alignment: Rule = Rule(weight=1.0, radius=6.0)
    cohesion: Rule = Rule(weight=0.2, radius=6.0)


@dataclass(frozen=True)
class Reynolds(Law):
    """The three rules plus migration; weights and radii fixed (see module docstring)."""

    k: float
    separation: tuple[float, float] = (20.0, 3.0)
    alignment: tuple[float, float] = (1.0, 6.0)
    cohesion: tuple[float, float] = (0.2, 6.0)

    Params = ReynoldsParams
    senses = "neighbourhood"

    @classmethod
    def from_scenario(cls, scn, params: ReynoldsParams | None = None) -> Reynolds:
        """Build from the ``controller`` section (``params``: :class:`ReynoldsParams`)."""
        params = params or ReynoldsParams()
        rules = {
            name: (getattr(params, name).weight, getattr(params, name).radius)
            for name in ("separation", "alignment", "cohesion")
        }
        return cls(k=scn.controller.k, **rules)

    def compiled(self) -> np.ndarray:
        (ws, rs), (wa, ra), (wc, rc) = self.separation, self.alignment, self.cohesion
        return law_params(
            REYNOLDS,
            k=self.k,
            w_separation=ws,
            r_separation=rs,
            w_alignment=wa,
            r_alignment=ra,
            w_cohesion=wc,
            r_cohesion=rc,
        )

    def __call__(self, nb: Neighbourhood) -> np.ndarray:
        """Desired u_i/m_i, (B, N, 3) m/s^2."""
        d2 = np.einsum("bnkd,bnkd->bnk", nb.p, nb.p)
        (ws, rs), (wa, ra), (wc, rc) = self.separation, self.alignment, self.cohesion
        near = nb.present & (d2 < rs * rs)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(near & (d2 > 0), 1.0 / d2, 0.0)
        sep = np.einsum("bnk,bnkd->bnd", inv, nb.p)
        u = ws * sep - self.k * (nb.v - nb.v_target)
        for weight, radius, rel in ((wa, ra, -nb.w), (wc, rc, -nb.p)):
            inr = (nb.present & (d2 < radius * radius)).astype(np.float64)
            count = inr.sum(axis=2)
            mean = np.einsum("bnk,bnkd->bnd", inr, rel) / np.maximum(count, 1.0)[..., None]
            u = u + weight * mean
        return u

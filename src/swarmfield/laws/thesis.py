"""The thesis's control law (Eqs. 2.16 and 2.46), vectorised over agents.

For agent i with nearest neighbour j and nearest obstacle o,

    V_i = V_a (1 + k_r V_r(D_ij) + k_o V_o(B_io))                  (Eq. 2.44)
    V_a = |v_i - v*|^2 / 2                                          (Eq. 2.12)

and imposing dV_i/dt = -k |v_i - v*|^2 (Eq. 2.15) gives

    u_i/m_i = -(2k + k_r dV_r/dt + k_o dV_o/dt)
              / (2 (1 + k_r V_r + k_o V_o)) (v_i - v*)              (Eq. 2.46)

The time derivatives use the exact chain rule (reading R1, docs/method.md):

    q_ij = |x_i - x_j|^2 - c_i^2,     D_ij = q_ij^2
    dD_ij/dt = 4 q_ij (x_i - x_j).(v_i - v_j)
    dV_r/dt  = V_r'(D_ij) dD_ij/dt

The thesis writes 4 (x_i - x_j) sqrt(D_ij) for dD/dx_i (Eq. 2.26), which
equals the exact 4 q_ij (x_i - x_j) only while q_ij >= 0, i.e. outside the
security sphere. Inside it the thesis's form has the wrong sign; we use the
exact one everywhere, so that Eq. 2.15 holds there too. Obstacles are fixed
(v_o = 0) and use b_i in place of c_i (Eq. 2.47); Eq. 2.53's (x_i - x_j) is
read as (x_i - x_o) (reading R2, docs/method.md).

The law changes the gain along (v_i - v*) only, never the direction
(reading R9, docs/method.md).

The law meets the contract of :mod:`swarmfield.laws.base` and is registered
as ``thesis`` by :mod:`swarmfield.catalogue`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.laws.base import Law, LawOutput, Observation
from swarmfield.laws.potentials import PotentialFamily
from swarmfield.registry import POTENTIALS

#: Gain used where Eq. 2.46 is singular (see :class:`ThesisLaw`), 1/s.
SINGULAR_GAIN = 1e200

__all__ = [
    "SINGULAR_GAIN",
    "ThesisLaw",
    "potential_settings",
    "repulsion",
    "attractive_potential",
]


def attractive_potential(v: np.ndarray, v_target: np.ndarray) -> np.ndarray:
    """V_a = |v - v*|^2 / 2 (Eq. 2.12); (B, N), m^2/s^2."""
    e = v - v_target
    return 0.5 * np.einsum("...k,...k->...", e, e)


def repulsion(
    family: PotentialFamily,
    p: int,
    x: np.ndarray,
    v: np.ndarray,
    x_other: np.ndarray,
    v_other: np.ndarray,
    clearance: np.ndarray,
    present: np.ndarray,
    printed: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """V(D) and dV/dt for a pair, with the exact chain rule (or, if ``printed``, Eq. 2.26 as printed).

    Parameters
    ----------
    family, p : the potential family and its integer exponent.
    x, v : (B, N, 3) own position (m) and velocity (m/s).
    x_other, v_other : (B, N, 3) the other's (neighbour's or obstacle's).
    clearance : (B, N) c_i or b_i, m.
    present : (B, N) bool; where false both outputs are 0.
    printed : use 4 sqrt(D) = 4 |q| in place of 4 q in dD/dt, as the thesis
        prints it (reading R1, docs/method.md). The two agree outside the sphere.

    Returns
    -------
    V, dV_dt : (B, N) arrays.
    """
    r = x - x_other
    q = np.einsum("...k,...k->...", r, r) - clearance**2
    D = q * q
    dD_dt = 4.0 * (np.abs(q) if printed else q) * np.einsum("...k,...k->...", r, v - v_other)
    with np.errstate(invalid="ignore", over="ignore"):
        # inf * 0 only on the sphere of a singular family: the law handles it.
        V = family.value(D, p)
        dV = family.derivative(D, p) * dD_dt
    return np.where(present, V, 0.0), np.where(present, dV, 0.0)


@dataclass(frozen=True)
class ThesisLaw(Law):
    """Eq. 2.46 with chosen families; gains fixed at construction.

    Parameters
    ----------
    k : float, 1/s
        Attractive gain of Eq. 2.15.
    repulsive, k_r, p : family, gain and exponent of V_r (Eq. 2.18).
    obstacle, k_o, s : family, gain and exponent of V_o (Eq. 2.47).
    chain_rule : ``"exact"`` (default) or ``"printed"`` (Eq. 2.26 as printed;
        differs from the exact one only inside the security sphere).
    """

    k: float
    repulsive: PotentialFamily
    k_r: float
    p: int
    obstacle: PotentialFamily
    k_o: float
    s: int
    chain_rule: str = "exact"

    senses = "nearest"
    potentials = True  # compare's ``thesis:<family>``; a bare ``thesis`` names no family (default_potential None)
    has_lyapunov = True
    fused = True

    @classmethod
    def check(cls, scn) -> None:
        ctl = scn.controller
        if ctl.neighbours is not None and ctl.safety == "none" and ctl.neighbours != 1:
            raise ScenarioError(
                "controller.neighbours",
                "the thesis law senses its nearest neighbour only (1), unless a safety filter uses more",
            )

    @classmethod
    def from_scenario(cls, scn, params=None) -> ThesisLaw:
        ctl = scn.controller
        return cls(k=ctl.k, chain_rule=ctl.chain_rule, **potential_settings(ctl))

    def __call__(self, obs: Observation) -> LawOutput:
        printed = self.chain_rule == "printed"
        V_r, dV_r = repulsion(self.repulsive, self.p, obs.x, obs.v, obs.x_j, obs.v_j, obs.c, obs.has_j, printed)
        zero_v = np.zeros_like(obs.x_o)
        V_o, dV_o = repulsion(self.obstacle, self.s, obs.x, obs.v, obs.x_o, zero_v, obs.b, obs.has_o, printed)
        shape = 1.0 + self.k_r * V_r + self.k_o * V_o
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            gain = (2.0 * self.k + self.k_r * dV_r + self.k_o * dV_o) / (2.0 * shape)
        # The gradient family is singular on the security sphere (D = 0):
        # V_r = inf and the gain is inf/inf. The command there is unbounded;
        # we take it as a huge gain toward v*, which saturation turns into
        # the bound along -(v_i - v*). Only exact hits (D == 0 or overflow)
        # take this branch.
        gain = np.nan_to_num(gain, nan=SINGULAR_GAIN, posinf=SINGULAR_GAIN, neginf=-SINGULAR_GAIN)
        e = obs.v - obs.v_target
        V_a = 0.5 * np.einsum("...k,...k->...", e, e)
        return LawOutput(
            acceleration=-gain[..., None] * e,
            V=V_a * shape,
            V_r=V_r,
            V_o=V_o,
            dV_r=dV_r,
            dV_o=dV_o,
        )


def potential_settings(ctl) -> dict:
    """The potentials a ``controller`` section names: families, gains and exponents (absent: none)."""
    rep, obs = ctl.repulsive, ctl.obstacle
    return dict(
        repulsive=POTENTIALS.get(rep.type if rep else "none", "controller.repulsive.type"),
        k_r=rep.gain if rep else 0.0,
        p=rep.p if rep else 1,
        obstacle=POTENTIALS.get(obs.type if obs else "none", "controller.obstacle.type"),
        k_o=obs.gain if obs else 0.0,
        s=obs.p if obs else 1,
    )

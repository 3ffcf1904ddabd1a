"""A decentralized control-barrier-function safety filter for double integrators.

``controller.safety: cbf`` puts this filter between any law and the
saturation (nominal law -> safety filter -> saturation, as in Robotarium's
barrier certificates). Each agent, alone, with what it senses:

For every sensed neighbour j, with p = x_i - x_j, w = v_i - v_j and the
pair's security distance c = max(c_i, c_j) (plus ``margin``),

    h = |p|^2 - c^2,   h' = 2 p.w,   h'' = 2 |w|^2 + 2 p.(a_i - a_j).

h has relative degree two in the accelerations. The exponential CBF
(Nguyen and Sreenath, 2016) asks  h'' + k1 h' + k0 h >= 0,  i.e.

    2 p.(a_i - a_j) >= -beta,   beta = 2 |w|^2 + k1 h' + k0 h.

The pair shares it (``share`` = 1/2, reciprocal, as in Wang, Ames and
Egerstedt's barrier certificates): agent i imposes on itself

    -2 p.a_i <= share * beta,

and j, seeing -p, imposes the same on itself, so that the sum is the whole
constraint when both filter and both sense each other. With a static
obstacle o (p = x_i - x_o, w = v_i, clearance b_i) the agent takes all of
it (share 1). With k1 = 2 lam and k0 = lam^2 (``rate`` lam), h'' + k1 h' +
k0 h >= 0 keeps h >= 0 for all time from any start with h >= 0 and
h' + lam h >= 0.

Each agent then solves  min |a - a_nom|^2  subject to its constraints and
|a| <= u_max/m_i, exactly (:mod:`swarmfield.smallqp`). When they cannot all
be met, the agent is counted *infeasible* at that instant (recorded, see
:func:`swarmfield.metrics.infeasible_count`) and the filter falls back, never
silently:

1. the constraints without the bound are solved, and that command is
   scaled into the bound along its own direction (Eq. 2.40);
2. if even the constraints alone conflict, the nominal command is kept
   (and saturated as usual).

The guarantee is only as good as its assumptions: both agents of a pair
must sense each other (a k-nearest set is not always symmetric) and the
problem must stay feasible; the metrics report when it does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sensing import Neighbourhood
from .smallqp import solve_batch

__all__ = ["CBFFilter", "cbf_constraints", "SAFETY_FILTERS"]


def cbf_constraints(nb: Neighbourhood, k0: float, k1: float, share: float, margin: float = 0.0):
    """Each agent's constraints A a_i <= b, one row per sensed neighbour, then one per obstacle.

    Returns
    -------
    A : (B, N, K + M, 3), 1/s^0 (units of m: 2 p)
    b : (B, N, K + M), m^2/s^2
    used : (B, N, K + M) bool, rows in force (sensed neighbours; all obstacles)
    """
    p, w = nb.p, nb.w
    c = nb.c_pair + margin
    h = np.einsum("bnkd,bnkd->bnk", p, p) - c * c
    dh = 2.0 * np.einsum("bnkd,bnkd->bnk", p, w)
    beta = 2.0 * np.einsum("bnkd,bnkd->bnk", w, w) + k1 * dh + k0 * h
    A_n = -2.0 * p
    b_n = np.where(nb.present, share * beta, np.inf)
    M = nb.p_o.shape[2]
    if M == 0:
        return A_n, b_n, nb.present
    po = nb.p_o
    vo = nb.v[:, :, None, :]
    bo = (nb.b + margin)[..., None]
    ho = np.einsum("bnmd,bnmd->bnm", po, po) - bo * bo
    dho = 2.0 * np.einsum("bnmd,bnmd->bnm", po, np.broadcast_to(vo, po.shape))
    beta_o = 2.0 * np.einsum("bnd,bnd->bn", nb.v, nb.v)[..., None] + k1 * dho + k0 * ho
    A = np.concatenate([A_n, -2.0 * po], axis=2)
    b = np.concatenate([b_n, beta_o], axis=2)
    used = np.concatenate([nb.present, np.ones(ho.shape, dtype=bool)], axis=2)
    return A, b, used


@dataclass(frozen=True)
class CBFFilter:
    """The filter of the module docstring, gains fixed.

    Parameters
    ----------
    rate : lam, 1/s; k1 = 2 lam, k0 = lam^2 (a double pole at -lam).
    share : the part of each pair's constraint an agent takes on itself (1/2: reciprocal).
    margin : added to every security distance and clearance, m.
    """

    rate: float = 2.0
    share: float = 0.5
    margin: float = 0.0

    def __call__(self, desired: np.ndarray, nb: Neighbourhood):
        """Filter ``desired`` (B, N, 3), m/s^2.

        Returns
        -------
        acceleration : (B, N, 3) within the bound where feasible.
        filtered : (B, N) bool, the command was changed.
        infeasible : (B, N) bool, the constraints and the bound could not all be met.
        """
        A, b, used = cbf_constraints(nb, self.rate**2, 2.0 * self.rate, self.share, self.margin)
        B, N = desired.shape[:2]
        L = B * N
        bound = np.broadcast_to(nb.max_acceleration, (B, N)).reshape(L)
        u, status = solve_batch(A.reshape(L, -1, 3), b.reshape(L, -1), used.reshape(L, -1), bound,
                                desired.reshape(L, 3))  # fmt: skip
        status = status.reshape(B, N)
        return u.reshape(B, N, 3), status != 0, status >= 2


#: ``controller.safety`` names (``none`` is no filter).
SAFETY_FILTERS = {"cbf": CBFFilter}

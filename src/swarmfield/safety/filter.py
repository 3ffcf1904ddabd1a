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

Agent i imposes on itself

    -2 p.a_i <= share * beta.

With ``share`` = 1/2 the pair splits it (reciprocal, as in Wang, Ames and
Egerstedt's barrier certificates): j, seeing -p, imposes the same on
itself, and the two halves sum to the whole constraint, but only while both
can take their half. In a jam one of them cannot (it is blocked on its
other side) and the pair fails; we measured that on the crossing lattices
(docs/comparison.md). The default is therefore ``share`` = 1: each agent
takes the whole constraint as if its neighbour did nothing, more
conservative, and safe whenever the neighbour's own acceleration does not
close the gap. With a static
obstacle o (p = x_i - x_o, w = v_i, clearance b_i) the agent takes all of
it (share 1). With k1 = 2 lam and k0 = lam^2 (``rate`` lam), h'' + k1 h' +
k0 h >= 0 keeps h >= 0 for all time from any start with h >= 0 and
h' + lam h >= 0.

Each agent then solves  min |a - a_nom|^2  subject to its constraints and
|a| <= u_max/m_i, exactly (:mod:`swarmfield.safety.smallqp`). When they cannot all
be met, the agent is counted *infeasible* at that instant (recorded, see
:func:`swarmfield.metrics.motion.infeasible_count`) and the filter falls back, never
silently: with ``fallback: stop`` or ``least`` (the default, which in the
``backup`` form weighs blends of braking and the nominal command) it brakes at its bound; with
``drop`` the least urgent constraint (the largest h, the farthest
neighbour or obstacle) is dropped, and then the next, until the rest and
the bound can be met (with every constraint dropped, the bound alone can),
the nearest threats thus the last given up.

The guarantee is only as good as its assumptions: both agents of a pair
must sense each other (a k-nearest set is not always symmetric) and the
problem must stay feasible; the metrics report when it does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.registry import SAFETY_FORMS
from swarmfield.safety.backup import backup_filter
from swarmfield.safety.backup_indexed import backup_filter_indexed
from swarmfield.safety.pairwise import pairwise_filter_indexed
from swarmfield.safety.response import check_response, response_margin
from swarmfield.safety.robust import RobustBounds, error_radii, reach_radius, robust_bounds
from swarmfield.safety.smallqp import solve_batch
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["CBFFilter", "PairwiseForm", "BackupForm", "cbf_constraints"]


def _rows(form, p, w, c, bound_sum, share, rate):
    """Constraint rows -p.a_i <= b (or -2p.a_i for the exponential form) for pairs (..., K, 3).

    Returns the normals, offsets and the barrier value h (the fallback's urgency).
    """
    pw = np.einsum("...d,...d->...", p, w)
    ww = np.einsum("...d,...d->...", w, w)
    if form == "exponential":
        h = np.einsum("...d,...d->...", p, p) - c * c
        beta = 2.0 * ww + 2.0 * rate * (2.0 * pw) + rate * rate * h  # k1 = 2 lam, k0 = lam^2
        return -2.0 * p, share * beta, h
    d = np.sqrt(np.einsum("...d,...d->...", p, p))
    d_safe = np.maximum(d, 1e-12)
    ddot = pw / d_safe
    # Distance that relative braking at bound_sum needs; clamped at the sphere, where h = ddot.
    stop = np.sqrt(2.0 * bound_sum * np.maximum(d - c, 1e-9))
    h = stop + ddot
    with np.errstate(invalid="ignore"):
        beta = d * (rate * h + bound_sum * ddot / stop) + ww - ddot * ddot
    return -p, share * beta, h


def cbf_constraints(nb: Neighbourhood, form: str, rate: float, share: float, margin: float = 0.0):
    """Each agent's constraints A a_i <= b, one row per sensed neighbour, then one per obstacle.

    Parameters
    ----------
    form : ``"braking"`` or ``"exponential"`` (module docstring).
    rate : gamma (braking) or lam (exponential), 1/s.
    share : the exponential form's share; the braking form splits each pair
        in proportion to the two bounds, u_max_i / (u_max_i + u_max_j).
    margin : added to every security distance and clearance, m.

    Returns
    -------
    A : (B, N, K + M, 3), m
    b : (B, N, K + M), m^2/s^2
    used : (B, N, K + M) bool, rows in force (sensed neighbours; all obstacles)
    h : (B, N, K + M) barrier values (m^2 or m/s; smaller is more urgent)
    """
    ai = nb.max_acceleration[..., None]
    bound_sum = ai + nb.max_acceleration_j
    pair_share = share if form == "exponential" else ai / bound_sum
    A_n, b_n, h_n = _rows(form, nb.p, nb.w, nb.c_pair + margin, bound_sum, pair_share, rate)
    # An unbounded pair can always stop in time: no row.
    used_n = nb.present & np.isfinite(bound_sum)
    M = nb.p_o.shape[2]
    if M == 0:
        return A_n, np.where(used_n, b_n, np.inf), used_n, h_n
    vo = np.broadcast_to(nb.v[:, :, None, :], nb.p_o.shape)
    bo = np.broadcast_to((nb.b + margin)[..., None], nb.p_o.shape[:3])
    ao = np.broadcast_to(ai, nb.p_o.shape[:3])
    po = nb.p_o
    if nb.obstacle_radius is not None:
        # A sphere is its centre with the clearance plus its radius; a vertical cylinder its axis
        # (the horizontal parts only): exact barriers, where the nearest surface point is not.
        flat = np.where(nb.obstacle_vertical[:, None], [1.0, 1.0, 0.0], 1.0)  # (M, 3)
        po = nb.p_oc * flat
        vo = vo * flat
        bo = bo + nb.obstacle_radius
    A_o, b_o, h_o = _rows(form, po, vo, bo, ao, 1.0, rate)  # a static obstacle: the agent does it all
    used_o = np.broadcast_to(np.isfinite(ao), h_o.shape)
    A = np.concatenate([A_n, A_o], axis=2)
    b = np.concatenate([np.where(used_n, b_n, np.inf), np.where(used_o, b_o, np.inf)], axis=2)
    return A, b, np.concatenate([used_n, used_o], axis=2), np.concatenate([h_n, h_o], axis=2)


class PairwiseForm:
    """The ``braking`` and ``exponential`` forms: one row per pair, solved exactly, with a fallback.

    A form is called as ``form(desired, nb, gains)`` with the filter's gains (a
    :class:`CBFFilter`) and returns ``(acceleration, filtered, infeasible)``; its
    ``check(scn)`` raises where a scenario does not suit it.
    """

    def __init__(self, kind: str):
        self.kind = kind

    def check(self, scn) -> None:
        """The pairwise forms take any scenario."""

    def __call__(self, desired: np.ndarray, nb: Neighbourhood, gains: CBFFilter):
        if gains.neighbours is not None:
            nb = nb.first(gains.neighbours)  # the pairwise forms guard their k nearest
        A, b, used, h = cbf_constraints(nb, self.kind, gains.rate, gains.share, gains.margin)
        B, N = desired.shape[:2]
        L = B * N
        bound = np.broadcast_to(nb.max_acceleration, (B, N)).reshape(L)
        u, status, _ = solve_batch(
            A.reshape(L, -1, 3),
            b.reshape(L, -1),
            used.reshape(L, -1),
            bound,
            desired.reshape(L, 3),
            urgency=h.reshape(L, -1),
        )
        status = status.reshape(B, N)
        u = u.reshape(B, N, 3)
        if gains.fallback != "drop":  # least, too: no braking trajectory here to weigh blends on
            u = _stop_where_infeasible(u, status, nb.v, nb.max_acceleration)
        return u, status != 0, status == 2

    def indexed(self, desired, x, v, index, c, max_acceleration, b, obstacles, gains):
        """The form from the agents' arrays and neighbour indices, rows made in place
        (:func:`~swarmfield.safety.pairwise.pairwise_filter_indexed`); exact sensing of point obstacles."""
        if gains.neighbours is not None:
            index = np.ascontiguousarray(index[..., : gains.neighbours])
        u, status = pairwise_filter_indexed(
            self.kind, desired, x, v, index, c, max_acceleration, b, obstacles, gains.rate, gains.share, gains.margin
        )
        if gains.fallback != "drop":  # least, too: no braking trajectory here to weigh blends on
            u = _stop_where_infeasible(u, status, v, max_acceleration)
        return u, status != 0, status == 2


def _stop_where_infeasible(u, status, v, max_acceleration):
    """The emergency stop: where the problem was infeasible, brake at the bound against the own velocity."""
    B, N = status.shape
    speed = np.sqrt(np.einsum("bnk,bnk->bn", v, v))
    brake = -v * (np.broadcast_to(max_acceleration, (B, N)) / np.maximum(speed, 1e-300))[..., None]
    brake = np.where((speed > 0)[..., None], brake, 0.0)
    return np.where((status == 2)[..., None], brake, u)


@dataclass(frozen=True)
class CBFFilter:
    """The filter of the module docstring, gains fixed.

    Parameters
    ----------
    form : a registered form (:data:`swarmfield.registry.SAFETY_FORMS`): ``"backup"``
        (the default, :mod:`swarmfield.safety.backup`), ``"braking"`` or ``"exponential"``.
    rate : 1/s; gamma of the braking form, lam of the exponential one
        (k1 = 2 lam, k0 = lam^2, a double pole at -lam).
    share : the exponential form's share of each pair constraint (1: all; 1/2: reciprocal).
    margin : added to every security distance and clearance, m.
    fallback : ``"drop"``, ``"stop"`` or ``"least"`` (module docstring); the pairwise forms
        brake for ``least``, the ``backup`` form weighs its blends (:func:`~swarmfield.safety.backup.least_violating`).
    period : the period T the command is held over, s; needed by the
        ``backup`` form, which ignores ``rate`` and ``share``.
    robust : the sensing errors the ``backup`` form covers (:mod:`swarmfield.safety.robust`),
        or None (perfect sensing assumed).
    neighbours : k, the nearest neighbours always guarded; the ``backup`` form also guards every
        neighbour within its pair's reach (:mod:`swarmfield.safety.coverage`), the pairwise forms
        only these. None: every neighbour it is given.
    """

    form: str = "backup"
    rate: float = 2.0
    share: float = 1.0
    margin: float = 0.0
    fallback: str = "least"
    period: float | None = None
    robust: RobustBounds | None = None
    neighbours: int | None = None

    @classmethod
    def check(cls, scn) -> None:
        """The form's own checks of ``scn``."""
        SAFETY_FORMS.get(scn.controller.cbf.form, "controller.cbf.form").check(scn)
        check_response(scn)

    @classmethod
    def from_scenario(cls, scn) -> CBFFilter:
        """The filter that ``scn.controller`` describes, held over the sample period (else dt)."""
        ctl = scn.controller
        gains = ctl.cbf.model_dump(exclude={"neighbours", "robust", "jam", "max_speed", "capacity", "vehicle"})
        k = ctl.cbf.neighbours if ctl.cbf.capacity is None else min(ctl.cbf.neighbours, ctl.cbf.capacity)
        period = ctl.sample_period or scn.dt
        if ctl.cbf.vehicle is not None:  # the declared vehicle response widens every pair (safety.response)
            bound = scn.swarm.max_acceleration
            a = float(max(bound) if isinstance(bound, list) else bound)
            gains["margin"] += response_margin(ctl.cbf.vehicle, a, ctl.cbf.max_speed, period)
        return cls(**gains, period=period, robust=robust_bounds(scn), neighbours=k)

    def __call__(self, desired: np.ndarray, nb: Neighbourhood):
        """Filter ``desired`` (B, N, 3), m/s^2.

        Returns
        -------
        acceleration : (B, N, 3) within the bound where feasible.
        filtered : (B, N) bool, the command was changed.
        infeasible : (B, N) bool, the constraints and the bound could not all be met.
        """
        return SAFETY_FORMS.get(self.form, "controller.cbf.form")(desired, nb, self)


class BackupForm:
    """The ``backup`` form as a registered filter form (see :class:`~swarmfield.safety.filter.PairwiseForm`)."""

    def check(self, scn) -> None:
        """The form brakes at the bound: every agent needs one."""
        if scn.swarm.max_acceleration is None:
            raise ScenarioError("swarm.max_acceleration", "the backup safety filter brakes at the bound: give one")

    def __call__(self, desired: np.ndarray, nb: Neighbourhood, gains):
        reach = errors = None
        if gains.robust is not None:
            reach = reach_radius(nb, gains.robust, gains.period)
            errors = error_radii(nb, gains.robust)
        u, status = backup_filter(
            desired, nb, gains.period, gains.margin, fallback=gains.fallback, reach=reach,
            guard_first=gains.neighbours, errors=errors,
        )  # fmt: skip
        return u, status != 0, status == 2

    def indexed(self, desired, x, v, index, c, max_acceleration, b, obstacles, gains):
        """The form from the agents' arrays and neighbour indices (:func:`backup_filter_indexed`);
        exact sensing only (``gains.robust`` None)."""
        u, status = backup_filter_indexed(
            desired, x, v, index, c, max_acceleration, b, obstacles, gains.period, gains.margin,
            fallback=gains.fallback, guard_first=gains.neighbours,
        )  # fmt: skip
        return u, status != 0, status == 2

"""The robust form of the ``backup`` safety filter: what bounded sensing errors can hide.

With imperfect sensing (:mod:`swarmfield.sensing.perception`) agent i plans from a copy of
neighbour j's state that is off by a measurement error and ``age`` seconds old. The filter
is told bounds (``sensing.bounds``): each component of the position error within
``position`` (m), of the velocity error within ``velocity`` (m/s), an information age it
acts on of at most ``latency`` (s), and j's acceleration within its declared bound a_j. The
neighbour's true braking trajectory then lies within a distance R of the one the agent
computes, for every tau >= 0 (``docs/laws.md``, "The robust filter", derives it):

    e_p = sqrt(3) position,   e_v = sqrt(3) velocity           (a bound per axis, three axes)
    r_v = e_v + a_j age                                         (its velocity now)
    r_p = e_p + (|v_j| + e_v) age + a_j age^2 / 2               (its position now, as received)
    r_p = e_p + e_v age + a_j age^2 / 2                         (with ``predict``: x_j + v_j age)
    R   = r_p + (S / a_j + T) r_v,   S = |v_j| + r_v            (braking is (S/a + T)-Lipschitz in v)

with |v_j| the received speed and T the control period. The backup filter
(:mod:`swarmfield.safety.backup`) then checks each agent's own part of the pair condition
against the worst true offset within R of the one it computed
(:func:`swarmfield.safety.braking.keeps_robust`): each agent makes its own part true for the
real pair whatever its neighbour's copy says, so the two need not agree. With perfect
sensing R = 0 and the filter is the one of :mod:`swarmfield.safety.backup`, unchanged.

Assumptions, stated: the errors stay within the bounds (a Gaussian error does so only with
the confidence of :meth:`swarmfield.config.conditions.Sensing.declared_bounds`); an agent's
own state and the obstacle map are exact (an own position error belongs in ``position``,
which bounds the error of the relative position; own velocity error is not covered); every
vehicle's acceleration is within its bound (point masses in still air: wind and vehicle
lags are not covered); the agents sample in step, with the same period.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from swarmfield.errors import SwarmfieldWarning
from swarmfield.sensing.neighbourhood import Neighbourhood

__all__ = ["RobustBounds", "BoundConfidenceWarning", "robust_bounds", "reach_radius", "error_radii", "exceedance"]


class BoundConfidenceWarning(SwarmfieldWarning):
    """A Gaussian sensing error can exceed the bound the robust filter relies on."""


def exceedance(bound: float, sigma: float) -> float:
    """The probability that one component of a Gaussian error of standard deviation ``sigma``
    exceeds ``bound`` in magnitude: erfc(bound / (sigma sqrt 2))."""
    return 0.0 if sigma == 0 else math.erfc(bound / (sigma * math.sqrt(2.0)))


@dataclass(frozen=True)
class RobustBounds:
    """The errors the robust filter covers: per component position (m), velocity (m/s), and the
    largest age of information it acts on (s; inf: any, the margin growing with it)."""

    position: float
    velocity: float
    latency: float = math.inf


def robust_bounds(scn) -> RobustBounds | None:
    """The bounds ``scn``'s filter is robust to, or None where it runs the plain form.

    ``controller.cbf.robust`` unset means on whenever the backup form meets a ``sensing`` block
    with some error (:attr:`swarmfield.config.scenario.Scenario.robust_filter`).
    """
    if not scn.robust_filter:
        return None
    sensing = scn.sensing
    pos, vel, lat = sensing.declared_bounds()
    if sensing.noise == "gaussian":
        for what, bound, sigma in (
            ("position", pos, sensing.position_noise),
            ("velocity", vel, sensing.velocity_noise),
        ):
            if sigma > 0:
                warnings.warn(
                    f"sensing.bounds.{what}: a Gaussian error of {sigma:g} exceeds the bound {bound:g} with "
                    f"probability {exceedance(bound, sigma):.2g} per component and draw; the robust filter's "
                    "guarantee holds only at that confidence (noise: uniform is bounded)",
                    BoundConfidenceWarning,
                    stacklevel=2,
                )
    return RobustBounds(pos, vel, math.inf if lat is None else lat)


def error_radii(nb: Neighbourhood, bounds: RobustBounds) -> tuple[np.ndarray, np.ndarray]:
    """r_p and r_v (B, N, K), m and m/s: how far each neighbour's true current position and
    velocity can be from the sensed ones (the module docstring's formulas; 0 where absent)."""
    age = (
        np.zeros(nb.present.shape[:2] + (1,))
        if nb.age is None
        else np.broadcast_to(nb.age, nb.present.shape[:2])[..., None]
    )
    a_j = nb.max_acceleration_j
    e_p = math.sqrt(3.0) * bounds.position
    e_v = math.sqrt(3.0) * bounds.velocity
    s_j = np.sqrt(np.einsum("bnkd,bnkd->bnk", nb.v_j, nb.v_j))
    r_v = e_v + a_j * age
    drift = e_v if nb.predicted else s_j + e_v  # what the speed can carry it over the age
    r_p = e_p + drift * age + 0.5 * a_j * age * age
    return np.where(nb.present, r_p, 0.0), np.where(nb.present, r_v, 0.0)


def reach_radius(nb: Neighbourhood, bounds: RobustBounds, period: float) -> np.ndarray:
    """R (B, N, K), m: how far each neighbour's true braking trajectory can be from the sensed one.

    The module docstring gives the formula; ``nb.age`` (None: 0) is each agent's information age.
    """
    B, N, K = nb.present.shape
    age = np.zeros((B, N, 1)) if nb.age is None else np.broadcast_to(nb.age, (B, N))[..., None]
    a_j = nb.max_acceleration_j
    e_p = math.sqrt(3.0) * bounds.position
    e_v = math.sqrt(3.0) * bounds.velocity
    s_j = np.sqrt(np.einsum("bnkd,bnkd->bnk", nb.v_j, nb.v_j))
    r_v = e_v + a_j * age
    drift = e_v if nb.predicted else s_j + e_v  # what the speed can carry it over the age
    r_p = e_p + drift * age + 0.5 * a_j * age * age
    R = r_p + ((s_j + r_v) / a_j + period) * r_v
    return np.where(nb.present, R, 0.0)

"""The minimum safe start radius r_min (thesis Table 2.1, reading R6, docs/method.md).

A ring scenario is run from every radius of a grid (all radii together, as
one batch of independent swarms). r_min is the smallest grid radius r such
that every grid radius >= r is free of security violations; safety is not
assumed to be monotone in r, and the whole curve of minimum distance
against radius is returned with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.errors import ScenarioError
from swarmfield.studies.execute import run_here
from swarmfield.studies.plan import plan_over

__all__ = ["RminResult", "rmin", "parse_radii", "r_min_from_curve", "r_min_lower_bound"]

#: The start-radius axis of a ring scenario.
RADIUS = "swarm.formation.ring.radius"


@dataclass(frozen=True)
class RminResult:
    """Outcome of an r_min search.

    Attributes
    ----------
    radii : (R,) grid radii, m, increasing.
    min_distance : (R,) minimum pairwise distance of each run, m.
    violation : (R,) bool, whether each run broke the security distance.
    r_min : smallest safe radius (see the module doc), or None when the
        largest radius of the grid is itself unsafe.
    """

    radii: np.ndarray
    min_distance: np.ndarray
    violation: np.ndarray
    r_min: float | None

    def to_dict(self) -> dict:
        return {
            "r_min": self.r_min,
            "radii": self.radii.tolist(),
            "min_distance": self.min_distance.tolist(),
            "violation": self.violation.tolist(),
        }


#: The most radii a grid may have.
MAX_RADII = 10_000


def parse_radii(text: str) -> np.ndarray:
    """``START:STOP:STEP`` (m, STOP included when on the grid) to an array of radii."""
    parts = text.split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise ScenarioError("--radii", f"expected START:STOP:STEP in m, got {text!r}") from None
    if not all(np.isfinite([start, stop, step])):
        raise ScenarioError("--radii", "START, STOP and STEP must be finite")
    if start <= 0:
        raise ScenarioError("--radii", f"START must be positive, got {start}")
    if step <= 0:
        raise ScenarioError("--radii", f"STEP must be positive, got {step}")
    if stop < start:
        raise ScenarioError("--radii", f"STOP ({stop}) must not be below START ({start})")
    span = (stop - start) / step  # inf or a huge number for a tiny or subnormal step
    if not span < MAX_RADII:
        raise ScenarioError("--radii", f"STEP {step:g} gives far more than the {MAX_RADII:,} radii a grid may have")
    count = int(np.floor(span + 1e-9)) + 1
    if count > MAX_RADII:
        raise ScenarioError("--radii", f"{count:,} radii is too many (at most {MAX_RADII:,})")
    # Built from integers so that 7.4 is 7.4 and not 7.3999999.
    return np.round(start + step * np.arange(count), 12)


def r_min_from_curve(radii: np.ndarray, violation: np.ndarray) -> float | None:
    """Smallest radius from which every larger grid radius is safe (None if the largest is unsafe)."""
    order = np.argsort(radii)
    radii, violation = np.asarray(radii)[order], np.asarray(violation)[order]
    if violation[-1]:
        return None
    bad = np.flatnonzero(violation)
    return float(radii[0] if len(bad) == 0 else radii[bad[-1] + 1])


def rmin(scn: Scenario, radii: np.ndarray, progress=None) -> RminResult:
    """Run ``scn`` (which must use a ``ring`` formation) from every radius in ``radii``.

    A study over ``swarm.formation.ring.radius`` (:func:`~swarmfield.studies.plan.plan_over`), run
    in this process: the runs share batches, and each is the run ``swarmfield run`` makes at that
    radius (``swarmfield sweep`` of the same axis gives the same rows). ``progress``: advanced by
    runs as the batches finish.
    """
    ring = scn.swarm.formation.ring if scn.swarm.formation is not None else None
    if ring is None or scn.swarm.formation.groups is not None:
        raise ScenarioError("swarm.formation", "r_min needs a ring formation")
    radii = np.asarray(radii, dtype=np.float64)
    rows = run_here(
        plan_over(scn, {RADIUS: [float(r) for r in radii]}),
        metrics=("min_distance", "security_violation"),
        progress=progress,
    )
    failed = next((r for r in rows if r["status"] != "ok"), None)
    if failed is not None:
        raise ScenarioError(RADIUS, f"the run at {failed[RADIUS]:g} m failed: {failed['message']}")
    dmin = np.array([np.inf if r["min_distance"] is None else r["min_distance"] for r in rows])
    viol = np.array([bool(r["security_violation"]) for r in rows])
    return RminResult(radii=radii, min_distance=dmin, violation=viol, r_min=r_min_from_curve(radii, viol))


def r_min_lower_bound(speed: float, security_distance: float, max_acceleration: float, count: int) -> dict:
    """Physical lower bounds on r_min for a ring flying inward (docs/laws.md), m.

    ``any_motion``: v0 sqrt(c/A), for any controls with |a_i| <= A, in 3-D.
    ``symmetric_planar``: v0 sqrt(2 rho_c/A), rho_c = c/(2 sin(pi/N)), for ring-symmetric planar motions.
    ``radial_braking``: rho_c + v0^2/(2A), what pure radial braking needs (not a bound: turning does better).
    """
    v0, c, A = float(speed), float(security_distance), float(max_acceleration)
    if min(v0, c, A) <= 0 or count < 2:
        raise ValueError("speed, security distance and bound must be positive, and count >= 2")
    rho_c = c / (2.0 * np.sin(np.pi / count))
    return {
        "any_motion": v0 * np.sqrt(c / A),
        "symmetric_planar": v0 * np.sqrt(2.0 * rho_c / A),
        "radial_braking": rho_c + v0 * v0 / (2.0 * A),
    }

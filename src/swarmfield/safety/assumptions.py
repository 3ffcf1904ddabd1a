"""Whether a start lies inside the ``backup`` filter's stated assumptions (``docs/laws.md``).

The filter's guarantee (no pair closer than its security distance, no agent closer to an
obstacle than its clearance) holds from a start in the safe set, under stated bounds. A run that
violates a distance from a start *inside* them is a real break of the filter; one from a start
*outside* them is not (braking alone cannot save a start already inside the braking-distance
cone). :func:`start_assumptions` says which, and why, for one scenario and its start: what
``swarmfield falsify`` writes beside each counterexample.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from swarmfield.registry import VEHICLES
from swarmfield.safety.backup import TOLERANCE
from swarmfield.safety.braking import braking_gap

__all__ = ["start_assumptions"]


def start_assumptions(scn, x: np.ndarray, v: np.ndarray) -> tuple[bool, list[str]]:
    """``(inside, reasons)`` for scenario ``scn`` started at ``x``, ``v`` (N, 3): inside the filter's
    stated assumptions, or outside them and every reason found (first the setup, then the start)."""
    ctl, swarm = scn.controller, scn.swarm
    why: list[str] = []
    if ctl.safety == "none":
        return False, ["no safety filter (controller.safety: none): no guarantee is stated"]
    if ctl.cbf.form != "backup":
        why.append(f"controller.cbf.form {ctl.cbf.form}: the guarantee is the backup form's")
    if swarm.max_acceleration is None:
        why.append("no swarm.max_acceleration: the filter brakes at a bound")
    vehicles = swarm.vehicle if isinstance(swarm.vehicle, list) else [swarm.vehicle]
    if any(not VEHICLES.get(veh.type, "swarm.vehicle").identity for veh in vehicles):
        why.append("a vehicle model other than a point mass: the guarantee is for double integrators")
    if scn.faults:
        why.append("faults: a faulty agent does not run the filter")
    if getattr(scn, "wind", None):
        why.append("wind: accelerations beyond the commanded bound")
    sensing = scn.sensing
    if sensing is not None and sensing.imperfect and not scn.robust_filter:
        why.append("imperfect sensing behind the plain (non-robust) filter")
    elif sensing is not None and scn.robust_filter:
        pos, vel, _ = sensing.declared_bounds()
        if sensing.noise == "gaussian" and (sensing.position_noise > 0 or sensing.velocity_noise > 0):
            why.append("Gaussian sensing errors: the declared bounds hold with a probability, not always")
        elif pos < sensing.position_noise or vel < sensing.velocity_noise:
            why.append("sensing.bounds below the uniform noise: the robust form covers only what is declared")
    if ctl.cbf.fallback == "drop":
        why.append("controller.cbf.fallback: drop leaves lost pairs to the nominal law")
    rng = swarm.sensing_range
    if rng is not None and ctl.cbf.max_speed is None:
        why.append("a finite swarm.sensing_range without controller.cbf.max_speed: the shortfall cannot be detected")
    if why and ctl.cbf.form != "backup":
        return False, why
    x = np.asarray(x, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    N = len(x)
    speed = np.linalg.norm(v, axis=1)
    if ctl.cbf.max_speed is not None and speed.max(initial=0.0) > ctl.cbf.max_speed:
        k = int(np.argmax(speed))
        why.append(f"agent {k} starts at {speed[k]:.3g} m/s, above controller.cbf.max_speed {ctl.cbf.max_speed:g}")
    if swarm.max_acceleration is None:
        return False, why
    T = ctl.sample_period or scn.dt
    a = np.broadcast_to(np.asarray(swarm.max_acceleration, dtype=np.float64), (N,))
    c = np.broadcast_to(np.asarray(swarm.security_distance, dtype=np.float64), (N,))
    margin = ctl.cbf.margin
    worst = (math.inf, -1, -1)
    # each braking trajectory stays within s (s/a + T) of its start (it stops by s/a + T): pairs
    # farther apart than both of those and c are certainly apart and need no exact gap
    stop = speed * (speed / a + T)
    radius = 2.0 * float(stop.max(initial=0.0)) + float(c.max(initial=0.0)) + margin
    pairs = cKDTree(x).query_pairs(radius * (1.0 + 1e-9) + 1e-9, output_type="ndarray") if N > 1 else np.zeros((0, 2))
    for i, j in np.asarray(pairs, dtype=np.int64).reshape(-1, 2):
        i, j = (int(i), int(j)) if i < j else (int(j), int(i))
        cij = max(c[i], c[j]) + margin
        if np.linalg.norm(x[i] - x[j]) - (stop[i] + stop[j]) > cij:
            continue
        gap = braking_gap(x[i] - x[j], v[i], a[i], v[j], a[j], T, TOLERANCE / 2)
        if gap - cij < worst[0] or (gap - cij == worst[0] and (i, j) < worst[1:]):
            worst = (gap - cij, i, j)
    if worst[0] < 0.0:  # the gap is a lower bound (to TOLERANCE / 2): "inside" is certain
        h, i, j = worst
        why.append(
            f"start outside the safe set: agents {i} and {j} braking at once come {-h:.3g} m inside their "
            "security distance (braking alone cannot keep them apart)"
        )
    return not why, why

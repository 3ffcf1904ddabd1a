"""Operator commands: a timeline of target velocities, waypoints and formation changes, and how the swarm answered each.

``commands: [{at: 0, velocity: [5, 0, 0]}, {at: converged, waypoint: {position: [200, 50, 0], speed: 5}}, ...]``

Each command takes over at its trigger, as the entries of ``targets`` do
(``at``: a time in s, the first sample t_n >= at, or ``converged``: the first
sample at which max_i |v_i - v*_i|^2 <= eps under the command then active,
and the formation shape in force is held to its tolerance);
``targets`` entries take the same three forms. A command gives one of

``velocity``
    one target velocity v* for all (m/s);
``groups``
    one per ``swarm.formation.groups`` entry;
``waypoint: {position, speed, slow_radius}``
    migration to a point p: each agent's target velocity is
    v*_i = speed (p - x_i) / max(|p - x_i|, slow_radius), toward p at
    ``speed`` and slowing down linearly within ``slow_radius`` of it, so that
    the swarm gathers around p (the repulsion keeps it apart). v*_i is
    computed from the agent's own position at each step and held over it
    (under a formation's slots, from its estimate of the formation's centre,
    :mod:`swarmfield.formation`);

and may add (or, after the first, give alone, keeping the motion target)

``formation``
    the shape the ``formation`` law holds from then on: a formation change.

:func:`command_response` gives, per command: its onset, the re-alignment
time (from the onset until max_i |v_i - v*_i|^2 <= eps holds to the end of
the command), the overshoot (velocity commands after the first: the largest
excursion past the new target along the change, as a fraction of the
change), the violating pairs and the control effort during the command;
under a formation shape also the formation time (from the onset until the
formation error is within the shape's tolerance to the end of the command)
and the formation error at the command's last sample (m).
"""

from __future__ import annotations

import numpy as np

__all__ = ["waypoint_velocity", "current_targets", "target_velocities", "command_kind", "command_response"]


def waypoint_velocity(x: np.ndarray, position, speed: float, slow_radius: float) -> np.ndarray:
    """v*_i for a waypoint (module docstring); ``x`` (..., 3) m -> (..., 3) m/s."""
    r = np.asarray(position, dtype=np.float64) - x
    d = np.sqrt(np.einsum("...k,...k->...", r, r))
    return speed * r / np.maximum(d, slow_radius)[..., None]


def current_targets(scn, targets: np.ndarray, tidx: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Every swarm's v* now: (B, 1, 3) for one velocity for all, else (B, N, 3); ``x`` (B, N, 3)."""
    if targets.ndim == 2:
        return targets[tidx][:, None, :]
    out = targets[tidx].copy()
    if scn.has_waypoints:
        for b, k in enumerate(tidx):
            wp = scn.targets[int(k)].waypoint
            if wp is not None:
                out[b] = waypoint_velocity(x[b], wp.position, wp.speed, wp.slow_radius)
    return out


def target_velocities(result) -> np.ndarray:
    """v*_i at every recorded sample, (S, N, 3) m/s (from the record: waypoint targets need positions;
    under a formation's slots, at each agent's estimate of the formation's centre)."""
    scn = result.scenario
    tidx = result.target_index
    if result.targets.ndim == 2:
        return np.broadcast_to(result.targets[tidx][:, None, :], result.velocities.shape)
    out = result.targets[tidx].copy()
    if scn is not None and scn.has_waypoints:
        plan = getattr(result, "formation", None)
        for k, tgt in enumerate(scn.targets):
            if tgt.waypoint is not None:
                at = tidx == k
                wp = tgt.waypoint
                x = result.positions[at]
                if plan is not None and np.isfinite(plan.slots[k]).all():
                    x = x - plan.slots[k]
                out[at] = waypoint_velocity(x, wp.position, wp.speed, wp.slow_radius)
    return out


def _velocity_error(result, k: int, samples: slice) -> np.ndarray:
    """max_i |v_i - v*_i|^2 under entry k at the given samples (whichever entry was in force), (S',)."""
    tgt = result.scenario.targets[k]
    v = result.velocities[samples]
    if tgt.waypoint is not None:
        x = result.positions[samples]
        plan = getattr(result, "formation", None)
        if plan is not None and np.isfinite(plan.slots[k]).all():
            x = x - plan.slots[k]
        wp = tgt.waypoint
        vstar = waypoint_velocity(x, wp.position, wp.speed, wp.slow_radius)
    else:
        vstar = result.targets[k] if result.targets.ndim == 2 else result.targets[k][None]
    e = v - vstar
    err = np.einsum("snk,snk->sn", e, e)
    return np.where(np.isnan(err), 0.0, err).max(axis=1) if err.shape[1] else np.zeros(len(v))


def command_kind(scn, k: int) -> str:
    """What entry k of the timeline (or of ``targets``) gives: ``velocity``, ``groups``, ``waypoint``,
    ``formation``, or a motion target and a formation (``velocity+formation``)."""
    entry = scn.commands[k] if scn.commands else scn.targets[k]
    return "+".join(key for key in ("velocity", "groups", "waypoint", "formation") if getattr(entry, key) is not None)


def command_response(result) -> list[dict]:
    """Per command (or target entry), what followed it; see the module docstring. Needs the whole record."""
    scn = result.scenario
    entries = scn.targets
    vstar = target_velocities(result)
    eps = result.convergence_tolerance
    a = np.sqrt(np.einsum("snk,snk->sn", result.acceleration, result.acceleration))
    x, c = result.positions, result.security_distance
    out = []
    plan = getattr(result, "formation", None)
    for k, tgt in enumerate(entries):
        kind = command_kind(scn, k)
        on = np.flatnonzero(result.target_index == k)
        if not len(on):
            out.append({"index": k, "kind": kind, "onset": None, "realignment_time": None, "overshoot": None,
                        "violating_pairs": [], "effort": None, "formation_time": None, "formation_error": None})  # fmt: skip
            continue
        s0, s1 = int(on[0]), int(on[-1])
        onset = float(result.t[s0])
        window = slice(s0, s1 + 1)
        # "to the end of the command": up to the sample at which the next one took over, judged under this one
        judged = slice(s0, min(s1 + 2, len(result.t)))
        err = _velocity_error(result, k, judged)
        ok = err <= eps
        bad = np.flatnonzero(~ok)
        realign = None if not ok[-1] else (0.0 if not len(bad) else float(result.t[s0 + bad[-1] + 1] - onset))
        overshoot = None
        if tgt.waypoint is None and k > 0 and entries[k - 1].waypoint is None:
            change = vstar[s0] - result.targets[k - 1]  # (N, 3): the previous v* broadcast or per agent
            size = np.sqrt(np.einsum("nk,nk->n", change, change))
            moved = size > 0
            if moved.any():
                u = change[moved] / size[moved, None]
                e = result.velocities[window] - vstar[window]
                past = np.einsum("snk,nk->sn", e[:, moved], u) / size[moved]
                overshoot = float(max(0.0, np.nanmax(past)))
        pairs = []
        if x.shape[1] >= 2:
            from .metrics import _closest_compiled

            bad = _closest_compiled(np.ascontiguousarray(x[window]), np.ascontiguousarray(c, dtype=np.float64))[3]
            pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(bad, 1)))]
        t = result.t[window]
        aw = a[window]
        effort = float(np.mean(np.sum(0.5 * (aw[1:] + aw[:-1]) * np.diff(t)[:, None], axis=0))) if len(t) > 1 else 0.0
        shaped = None
        if plan is not None and result.complete and plan.has_shape[k]:
            from .formation import shape_error

            shaped = shape_error(result.positions[judged], np.full(judged.stop - s0, k), plan)
        formed = None if shaped is None else shaped <= plan.tolerance[k]
        off = None if formed is None else np.flatnonzero(~formed)
        formation_time = None if formed is None or not formed[-1] else \
            (0.0 if not len(off) else float(result.t[s0 + off[-1] + 1] - onset))  # fmt: skip
        out.append({"index": k, "kind": kind, "onset": onset, "realignment_time": realign, "overshoot": overshoot,
                    "violating_pairs": pairs, "effort": effort, "formation_time": formation_time,
                    "formation_error": None if shaped is None else float(shaped[-1])})  # fmt: skip
    return out

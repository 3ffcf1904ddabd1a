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
    :mod:`swarmfield.laws.shapes`);

and may add (or, after the first, give alone, keeping the motion target)

``formation``
    the shape the ``formation`` law holds from then on: a formation change.

:func:`swarmfield.metrics.commands.command_response` gives, per command: its onset, the re-alignment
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

__all__ = ["waypoint_velocity", "entry_velocity", "current_targets", "target_velocities", "command_kind"]


def waypoint_velocity(x: np.ndarray, position, speed: float, slow_radius: float) -> np.ndarray:
    """v*_i for a waypoint (module docstring); ``x`` (..., 3) m -> (..., 3) m/s."""
    r = np.asarray(position, dtype=np.float64) - x
    d = np.sqrt(np.einsum("...k,...k->...", r, r))
    return speed * r / np.maximum(d, slow_radius)[..., None]


def entry_velocity(scn, targets: np.ndarray, plan, k: int, x: np.ndarray, ids=None) -> np.ndarray:
    """v* under entry k of the targets (or commands) at positions ``x`` (..., N, 3), m/s; broadcastable
    to ``x``. A waypoint is read at x, or under slots at x - r_i (the formation's centre as each agent
    estimates it); ``ids`` maps the rows of ``x`` to agents (None: in agent order)."""
    wp = scn.targets[k].waypoint
    if wp is not None:
        if plan is not None and np.isfinite(plan.slots[k]).all():
            x = x - (plan.slots[k] if ids is None else plan.slots[k][ids])
        return waypoint_velocity(x, wp.position, wp.speed, wp.slow_radius)
    if targets.ndim == 2:
        return targets[k][None]
    return targets[k] if ids is None else targets[k][ids]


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
                out[at] = entry_velocity(scn, result.targets, plan, k, result.positions[at])
    return out


def command_kind(scn, k: int) -> str:
    """What entry k of the timeline (or of ``targets``) gives: ``velocity``, ``groups``, ``waypoint``,
    ``formation``, or a motion target and a formation (``velocity+formation``)."""
    entry = scn.commands[k] if scn.commands else scn.targets[k]
    return "+".join(key for key in ("velocity", "groups", "waypoint", "formation") if getattr(entry, key) is not None)

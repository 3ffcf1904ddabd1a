"""Operator commands: a timeline of target velocities and waypoints, and how the swarm answered each.

``commands: [{at: 0, velocity: [5, 0, 0]}, {at: converged, waypoint: {position: [200, 50, 0], speed: 5}}, ...]``

Each command takes over at its trigger, as the entries of ``targets`` do
(``at``: a time in s, the first sample t_n >= at, or ``converged``: the first
sample at which max_i |v_i - v*_i|^2 <= eps under the command then active);
``targets`` entries take the same three forms. A command is one of

``velocity``
    one target velocity v* for all (m/s);
``groups``
    one per ``swarm.formation.groups`` entry;
``waypoint: {position, speed, slow_radius}``
    migration to a point p: each agent's target velocity is
    v*_i = speed (p - x_i) / max(|p - x_i|, slow_radius), toward p at
    ``speed`` and slowing down linearly within ``slow_radius`` of it, so that
    the swarm gathers around p (the repulsion keeps it apart). v*_i is
    computed from the agent's own position at each step and held over it.

:func:`command_response` gives, per command: its onset, the re-alignment
time (from the onset until max_i |v_i - v*_i|^2 <= eps holds to the end of
the command), the overshoot (velocity commands after the first: the largest
excursion past the new target along the change, as a fraction of the
change), the violating pairs and the control effort during the command.
"""

from __future__ import annotations

import numpy as np

__all__ = ["waypoint_velocity", "current_targets", "target_velocities", "command_response"]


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
    """v*_i at every recorded sample, (S, N, 3) m/s (from the record: waypoint targets need positions)."""
    scn = result.scenario
    tidx = result.target_index
    if result.targets.ndim == 2:
        return np.broadcast_to(result.targets[tidx][:, None, :], result.velocities.shape)
    out = result.targets[tidx].copy()
    if scn is not None and scn.has_waypoints:
        for k, tgt in enumerate(scn.targets):
            if tgt.waypoint is not None:
                at = tidx == k
                wp = tgt.waypoint
                out[at] = waypoint_velocity(result.positions[at], wp.position, wp.speed, wp.slow_radius)
    return out


def command_response(result) -> list[dict]:
    """Per command (or target entry), what followed it; see the module docstring. Needs the whole record."""
    scn = result.scenario
    entries = scn.targets
    vstar = target_velocities(result)
    e = result.velocities - vstar
    err = np.einsum("snk,snk->sn", e, e)
    err = np.where(np.isnan(err), 0.0, err).max(axis=1) if err.shape[1] else np.zeros(len(result.t))
    eps = result.convergence_tolerance
    a = np.sqrt(np.einsum("snk,snk->sn", result.acceleration, result.acceleration))
    x, c = result.positions, result.security_distance
    out = []
    for k, tgt in enumerate(entries):
        kind = "velocity" if tgt.velocity is not None else ("groups" if tgt.groups is not None else "waypoint")
        on = np.flatnonzero(result.target_index == k)
        if not len(on):
            out.append({"index": k, "kind": kind, "onset": None, "realignment_time": None, "overshoot": None,
                        "violating_pairs": [], "effort": None})  # fmt: skip
            continue
        s0, s1 = int(on[0]), int(on[-1])
        onset = float(result.t[s0])
        window = slice(s0, s1 + 1)
        ok = err[window] <= eps
        bad = np.flatnonzero(~ok)
        realign = None if not ok[-1] else (0.0 if not len(bad) else float(result.t[s0 + bad[-1] + 1] - onset))
        overshoot = None
        if kind != "waypoint" and k > 0 and entries[k - 1].waypoint is None:
            change = vstar[s0] - result.targets[k - 1]  # (N, 3): the previous v* broadcast or per agent
            size = np.sqrt(np.einsum("nk,nk->n", change, change))
            moved = size > 0
            if moved.any():
                u = change[moved] / size[moved, None]
                past = np.einsum("snk,nk->sn", e[window][:, moved], u) / size[moved]
                overshoot = float(max(0.0, np.nanmax(past)))
        pairs = []
        if x.shape[1] >= 2:
            from .metrics import _closest_compiled

            bad = _closest_compiled(np.ascontiguousarray(x[window]), np.ascontiguousarray(c, dtype=np.float64))[3]
            pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(bad, 1)))]
        t = result.t[window]
        aw = a[window]
        effort = float(np.mean(np.sum(0.5 * (aw[1:] + aw[:-1]) * np.diff(t)[:, None], axis=0))) if len(t) > 1 else 0.0
        out.append({"index": k, "kind": kind, "onset": onset, "realignment_time": realign, "overshoot": overshoot,
                    "violating_pairs": pairs, "effort": effort})  # fmt: skip
    return out

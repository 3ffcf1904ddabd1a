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

__all__ = ["waypoint_velocity", "entry_velocity", "current_targets", "target_velocities", "command_kind", "command_response",
           "OnlineCommandResponse"]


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


def _velocity_error(result, k: int, samples: slice) -> np.ndarray:
    """max_i |v_i - v*_i|^2 under entry k at the given samples (whichever entry was in force), (S',)."""
    v = result.velocities[samples]
    vstar = entry_velocity(result.scenario, result.targets, getattr(result, "formation", None), k,
                           result.positions[samples])  # fmt: skip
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


class OnlineCommandResponse:
    """:func:`command_response` accumulated step by step, for runs that keep only part of the record.

    The simulator folds in every sample (through
    :class:`~swarmfield.metrics.OnlineMetrics`); the numbers are those of
    :func:`command_response` on the whole record, except ``violating_pairs``,
    which lists the nearest-neighbour pairs found closer than their
    security distance (a subset of the offline list, as for the run's own
    ``violating_pairs``). Arrays are in the simulator's internal agent order;
    ``ids`` maps internal index -> agent index.
    """

    def __init__(self, scn, plan, B: int, N: int, targets: np.ndarray, eps: float, dt: float):
        K = len(scn.targets)
        self.scn, self.plan, self.targets, self.eps, self.dt, self.N = scn, plan, targets, eps, dt, N
        self.onset = np.full((B, K), -1)  # first sample under command k
        self.judged = np.full((B, K), -1)  # last sample judged under k (its own, then the take-over sample)
        self.bad_v = np.full((B, K), -1)  # last judged sample with the velocity not realigned
        self.bad_shape = np.full((B, K), -1)  # ... with the shape not held
        self.last_v_ok = np.zeros((B, K), dtype=bool)
        self.shape_end = np.full((B, K), np.nan)
        self.effort = np.zeros((B, K))
        self.overshoot = np.full((B, K), -np.inf)
        self.pairs: list[list[np.ndarray]] = [[np.zeros(0, dtype=np.int64) for _ in range(K)] for _ in range(B)]
        self.prev_a = None
        self.prev_tidx = None

    def _vstar(self, k: int, b: int, x: np.ndarray, ids) -> np.ndarray:
        """v* under entry k for swarm b's agents at positions ``x`` (N, 3), internal order."""
        return entry_velocity(self.scn, self.targets, self.plan, k, x, ids)

    def _judge(self, b: int, k: int, n: int, x, v, nearest_d, ids, err=None) -> None:
        """Sample n judged under entry k; ``err``: max_i |v_i - v*_i|^2 if already known."""
        if err is None:
            e = v - self._vstar(k, b, x, ids)
            ee = np.einsum("nk,nk->n", e, e)
            err = np.max(np.where(np.isnan(ee), 0.0, ee), initial=0.0)
        ok = bool(err <= self.eps)
        if not ok:
            self.bad_v[b, k] = n
        self.last_v_ok[b, k] = ok
        if self.plan is not None and self.plan.has_shape[k]:
            shape = _shape_error_now(self.plan, k, x, nearest_d, ids)
            if not shape <= self.plan.tolerance[k]:
                self.bad_shape[b, k] = n
            self.shape_end[b, k] = shape
        self.judged[b, k] = n

    def update(self, n: int, x, v, anorm, tidx, err, d, j, inside, ids=None) -> None:
        """Fold in sample n (internal order), from what :class:`~swarmfield.metrics.OnlineMetrics` has
        computed: |a_i| (B, N), max_i |v_i - v*_i|^2 under the command in force (B,), each agent's
        true nearest neighbour j and its distance d (B, N), and ``inside``: d < c_i (B, N)."""
        entries = self.scn.targets
        for b in range(x.shape[0]):
            k = int(tidx[b])
            if self.onset[b, k] < 0:
                self.onset[b, k] = n
                if k > 0:  # the take-over sample ends the command before: judged under it
                    self._judge(b, k - 1, n, x[b], v[b], d[b], ids)
            self._judge(b, k, n, x[b], v[b], d[b], ids, err[b])
            if self.prev_tidx is not None and self.prev_tidx[b] == k:
                self.effort[b, k] += 0.5 * self.dt * float(np.sum(self.prev_a[b] + anorm[b]))
            if k > 0 and entries[k].waypoint is None and entries[k - 1].waypoint is None:
                now = np.broadcast_to(self._vstar(k, b, x[b], ids), v[b].shape)
                change = now - self._vstar(k - 1, b, x[b], ids)
                size = np.sqrt(np.einsum("nk,nk->n", change, change))
                moved = size > 0
                if moved.any():
                    e = (v[b] - now)[moved]
                    past = np.einsum("nk,nk->n", e, change[moved] / size[moved, None]) / size[moved]
                    self.overshoot[b, k] = max(self.overshoot[b, k], float(np.nanmax(past, initial=-np.inf)))
            if inside is not None and inside[b].any():
                p = np.flatnonzero(inside[b])
                q = j[b, p]
                if ids is not None:
                    p, q = ids[p], ids[q]
                keys = np.minimum(p, q).astype(np.int64) * self.N + np.maximum(p, q)
                self.pairs[b][k] = np.union1d(self.pairs[b][k], keys)
        self.prev_a, self.prev_tidx = anorm, np.asarray(tidx).copy()

    def permute(self, perm: np.ndarray) -> None:
        """The simulator reordered its agents: new internal k is old internal perm[k]."""
        if self.prev_a is not None:
            self.prev_a = self.prev_a[:, perm]

    def summary(self, b: int) -> list[dict]:
        """Per command, as :func:`command_response` gives it."""
        out = []
        dt = self.dt
        for k in range(len(self.scn.targets)):
            kind = command_kind(self.scn, k)
            s0 = int(self.onset[b, k])
            if s0 < 0:
                out.append({"index": k, "kind": kind, "onset": None, "realignment_time": None, "overshoot": None,
                            "violating_pairs": [], "effort": None, "formation_time": None, "formation_error": None})  # fmt: skip
                continue
            bad = int(self.bad_v[b, k])
            realign = None if not self.last_v_ok[b, k] else (0.0 if bad < 0 else (bad + 1 - s0) * dt)
            shaped = self.plan is not None and self.plan.has_shape[k]
            bad_s = int(self.bad_shape[b, k])
            held = shaped and self.bad_shape[b, k] != self.judged[b, k]
            formation_time = None if not held else (0.0 if bad_s < 0 else (bad_s + 1 - s0) * dt)
            over = self.overshoot[b, k]
            out.append({"index": k, "kind": kind, "onset": s0 * dt + 0.0, "realignment_time": realign,
                        "overshoot": None if not np.isfinite(over) else max(0.0, float(over)),
                        "violating_pairs": [(int(q // self.N), int(q % self.N)) for q in self.pairs[b][k]],
                        "effort": float(self.effort[b, k] / self.N) if self.N else 0.0,
                        "formation_time": formation_time,
                        "formation_error": float(self.shape_end[b, k]) if shaped else None})  # fmt: skip
        return out


def _shape_error_now(plan, k: int, x: np.ndarray, nearest_d: np.ndarray, ids) -> float:
    """The formation error under entry k of one swarm's positions ``x`` (N, 3), internal order, m."""
    from .formation import shape_error

    if np.isfinite(plan.spacing[k]):  # from the true nearest-neighbour distances already at hand
        dev = np.abs(nearest_d - plan.spacing[k])
        return float(np.max(np.where(np.isfinite(dev), dev, -np.inf), initial=0.0))
    slots = plan.slots[k] if ids is None else plan.slots[k][ids]
    one = type(plan)(slots=slots[None], spacing=plan.spacing[k:k + 1], tolerance=plan.tolerance[k:k + 1])
    return float(shape_error(x[None], np.zeros(1, dtype=np.int64), one)[0])

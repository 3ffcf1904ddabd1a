"""Vehicle models: how a commanded acceleration becomes the vehicle's motion.

The controller (law, filter, saturation) commands an acceleration a_c
(m/s^2, ground frame) for each agent. The vehicle model (``swarm.vehicle``,
one for the swarm or one per formation group) turns it into the rate of the
agent's state. The state is x (position, m), v (ground velocity, m/s: what
the agent and its neighbours sense) and s (a velocity setpoint, m/s, used by
the multirotor only). With a wind w (:mod:`swarmfield.wind`) the air
velocity is v - w.

``point_mass`` (the thesis's)
    x' = v,  v' = a_c.

``multirotor``: an autopilot that tracks a velocity setpoint
    The command moves the setpoint, the vehicle follows it with time
    constant tau (the usual first-order model of a velocity loop):

        s' = a_c   (no growth of |s_h| beyond v_h,max, nor |s_z| beyond v_z,max)
        v' = (s - v) / tau,  the horizontal part scaled to |v'_h| <= a_h,max,
             the vertical part clipped to |v'_z| <= a_z,max.

    A step of the setpoint gives v(t) = s (1 - exp(-t / tau)) below the
    acceleration limits. The velocity loop tracks ground velocity, so a
    constant wind does not move it; gusts push it and it recovers.

``fixed_wing``: kinematic, in the air frame (v_a = v - w)
    With horizontal air speed V_h, heading unit e_h, its left normal n_h
    and climb rate v_az:

        along track   V_h' = clip(a_c.e_h, +-a_max), and no faster than
                      v_max nor slower than v_min (it cannot stop or hover);
        turn          psi' = clip(a_c.n_h / V_h, +-g tan(phi_max) / V_h)
                      (a coordinated turn at bank angle phi_max at most);
        climb         v_az' = clip(a_c.z, +-a_max), |v_az| <= climb rate.

        v_a' = V_h' e_h + psi' V_h n_h + v_az' z,  v' = v_a' (+ the wind's change).

    A turn at the rate limit is a circle of radius V_h^2 / (g tan phi_max).

The integrator can overshoot a fixed wing's speed and climb limits within
a step (by at most a_max dt); each step ends with the air velocity put back
inside them (:func:`project_envelope`). Gusts, added after, may take it out
again, as a real gust does.

Whenever a limit changes what was commanded (a clip, a scaling, a speed
bound), the agent is *limited* at that instant; the metrics count it
(:func:`swarmfield.metrics.limited_count`). The multirotor's lag alone is
its dynamics, not a limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["VehicleArrays", "build_vehicles", "vehicle_rates", "project_envelope", "KINDS", "GRAVITY"]

#: m/s^2, for the bank-angle limit of a coordinated turn.
GRAVITY = 9.80665
KINDS = {"point_mass": 0, "multirotor": 1, "fixed_wing": 2}


@dataclass(frozen=True)
class VehicleArrays:
    """Per-agent vehicle parameters, (N,) each; NaN where they do not apply.

    kind : int8, :data:`KINDS`. Multirotor: tau (s), vh_max, vz_max (m/s),
    ah_max, az_max (m/s^2). Fixed wing: v_min, v_max (m/s, air speed),
    turn (g tan(phi_max), m/s^2: the largest lateral acceleration),
    climb_max (m/s), a_max (m/s^2, along track and vertical).
    """

    kind: np.ndarray
    tau: np.ndarray
    vh_max: np.ndarray
    vz_max: np.ndarray
    ah_max: np.ndarray
    az_max: np.ndarray
    v_min: np.ndarray
    v_max: np.ndarray
    turn: np.ndarray
    climb_max: np.ndarray
    a_max: np.ndarray

    def has(self, name: str) -> bool:
        return bool(np.any(self.kind == KINDS[name]))


def build_vehicles(specs: list, sizes: list[int]) -> VehicleArrays:
    """Per-agent arrays from one vehicle spec per group (``sizes`` agents each)."""
    N = int(sum(sizes))
    nan = np.full(N, np.nan)
    cols = {name: nan.copy() for name in VehicleArrays.__dataclass_fields__ if name != "kind"}
    kind = np.zeros(N, dtype=np.int8)
    start = 0
    for spec, size in zip(specs, sizes):
        sl = slice(start, start + size)
        start += size
        kind[sl] = KINDS[spec.type]
        if spec.type == "multirotor":
            cols["tau"][sl] = spec.tau
            cols["vh_max"][sl] = spec.max_horizontal_speed
            cols["vz_max"][sl] = spec.max_vertical_speed
            cols["ah_max"][sl] = spec.max_horizontal_acceleration
            cols["az_max"][sl] = spec.max_vertical_acceleration
        elif spec.type == "fixed_wing":
            cols["v_min"][sl] = spec.min_airspeed
            cols["v_max"][sl] = spec.max_airspeed
            cols["turn"][sl] = GRAVITY * np.tan(np.radians(spec.max_bank_angle))
            cols["climb_max"][sl] = spec.max_climb_rate
            cols["a_max"][sl] = spec.max_acceleration
    return VehicleArrays(kind=kind, **cols)


def _clip(value, bound):
    out = np.clip(value, -bound, bound)
    return out, out != value


def _multirotor(a, v, s, veh: VehicleArrays):
    """(v', s', limited) of the multirotor model, (B, N, 3) and (B, N)."""
    s_dot = a.copy()
    limited = np.zeros(a.shape[:2], dtype=bool)
    # Anti-windup: the setpoint does not grow past the speed limits.
    sh = s[..., :2]
    sh_norm = np.sqrt(np.einsum("bnk,bnk->bn", sh, sh))
    radial = np.einsum("bnk,bnk->bn", a[..., :2], sh) / np.maximum(sh_norm, 1e-300)
    out_h = (sh_norm >= veh.vh_max) & (radial > 0)
    s_dot[..., :2] -= np.where(out_h[..., None], radial[..., None] * sh / np.maximum(sh_norm, 1e-300)[..., None], 0.0)
    out_z = ((s[..., 2] >= veh.vz_max) & (a[..., 2] > 0)) | ((s[..., 2] <= -veh.vz_max) & (a[..., 2] < 0))
    s_dot[..., 2] = np.where(out_z, 0.0, s_dot[..., 2])
    limited |= out_h | out_z
    # The setpoint as the autopilot takes it (clipped), then first-order tracking.
    scale_h = np.minimum(1.0, veh.vh_max / np.maximum(sh_norm, 1e-300))
    s_used = np.concatenate([sh * scale_h[..., None], np.clip(s[..., 2:], -veh.vz_max[..., None], veh.vz_max[..., None])],
                            axis=-1)  # fmt: skip
    v_dot = (s_used - v) / veh.tau[..., None]
    ah = np.sqrt(np.einsum("bnk,bnk->bn", v_dot[..., :2], v_dot[..., :2]))
    over_h = ah > veh.ah_max
    v_dot[..., :2] *= np.where(over_h, veh.ah_max / np.maximum(ah, 1e-300), 1.0)[..., None]
    v_dot[..., 2], over_z = _clip(v_dot[..., 2], veh.az_max)
    limited |= over_h | over_z | (scale_h < 1.0)
    return v_dot, s_dot, limited


def _fixed_wing(a, v_air, veh: VehicleArrays):
    """(v', limited) of the kinematic fixed wing, air frame."""
    vh = v_air[..., :2]
    Vh = np.maximum(np.sqrt(np.einsum("bnk,bnk->bn", vh, vh)), 1e-9)
    e = vh / Vh[..., None]
    n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
    V = np.sqrt(Vh * Vh + v_air[..., 2] ** 2)
    a_t, lim_t = _clip(np.einsum("bnk,bnk->bn", a[..., :2], e), veh.a_max)
    slow = (V <= veh.v_min) & (a_t < 0)
    fast = (V >= veh.v_max) & (a_t > 0)
    a_t = np.where(slow | fast, 0.0, a_t)
    lat, lim_n = _clip(np.einsum("bnk,bnk->bn", a[..., :2], n), veh.turn)
    a_z, lim_z = _clip(a[..., 2], veh.a_max)
    climb = ((v_air[..., 2] >= veh.climb_max) & (a_z > 0)) | ((v_air[..., 2] <= -veh.climb_max) & (a_z < 0))
    a_z = np.where(climb, 0.0, a_z)
    v_dot = np.concatenate([a_t[..., None] * e + lat[..., None] * n, a_z[..., None]], axis=-1)
    return v_dot, lim_t | slow | fast | lim_n | lim_z | climb


def vehicle_rates(a: np.ndarray, v: np.ndarray, s: np.ndarray, wind: np.ndarray, veh: VehicleArrays):
    """The state's rates under commands ``a`` (B, N, 3), m/s^2.

    Parameters
    ----------
    a : commanded accelerations (after the saturation).
    v : ground velocities, m/s; s : multirotor setpoints, m/s (ignored for other kinds).
    wind : (B, N, 3) or broadcastable, the wind at each agent now, m/s.
    veh : the per-agent parameters.

    Returns
    -------
    v_dot, s_dot : (B, N, 3); limited : (B, N) bool.
    """
    v_dot = np.array(a, dtype=np.float64, copy=True)
    s_dot = np.zeros_like(v_dot)
    limited = np.zeros(v_dot.shape[:2], dtype=bool)
    if veh.has("multirotor"):
        m = veh.kind == KINDS["multirotor"]
        vd, sd, lim = _multirotor(a[:, m], v[:, m], s[:, m], _select(veh, m))
        v_dot[:, m], s_dot[:, m], limited[:, m] = vd, sd, lim
    if veh.has("fixed_wing"):
        f = veh.kind == KINDS["fixed_wing"]
        w = np.broadcast_to(wind, v.shape)
        vd, lim = _fixed_wing(a[:, f], v[:, f] - w[:, f], _select(veh, f))
        v_dot[:, f], limited[:, f] = vd, lim
    return v_dot, s_dot, limited


def _select(veh: VehicleArrays, mask: np.ndarray) -> VehicleArrays:
    return VehicleArrays(**{name: getattr(veh, name)[mask] for name in VehicleArrays.__dataclass_fields__})


def project_envelope(v: np.ndarray, wind: np.ndarray, veh: VehicleArrays) -> np.ndarray:
    """Ground velocities (B, N, 3) with every fixed wing's air velocity put inside its envelope:
    |v_az| <= climb rate, then the horizontal air speed scaled so that v_min <= |v_a| <= v_max."""
    if not veh.has("fixed_wing"):
        return v
    f = veh.kind == KINDS["fixed_wing"]
    w = np.broadcast_to(wind, v.shape)[:, f]
    va = v[:, f] - w
    vz = np.clip(va[..., 2], -veh.climb_max[f], veh.climb_max[f])
    vh = va[..., :2]
    Vh = np.sqrt(np.einsum("bnk,bnk->bn", vh, vh))
    lo = np.sqrt(np.maximum(veh.v_min[f] ** 2 - vz**2, 0.0))
    hi = np.sqrt(veh.v_max[f] ** 2 - vz**2)
    target = np.clip(Vh, lo, hi)
    scale = np.where(Vh > 0, target / np.maximum(Vh, 1e-300), 1.0)
    out = v.copy()
    out[:, f] = np.concatenate([vh * scale[..., None], vz[..., None]], axis=-1) + w
    return out

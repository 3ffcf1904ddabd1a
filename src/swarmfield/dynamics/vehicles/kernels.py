"""The built-in vehicle models compiled: one per-agent function each, scalars in and out, run in parallel over agents.

The numpy forms (each model's ``rates`` and ``project``, :mod:`swarmfield.dynamics.vehicles`) stay
the reference; the tests hold these to them to 1e-12 (``tests/dynamics/test_vehicle_kernels.py``),
limits and the flags of :func:`~swarmfield.dynamics.vehicles.base.vehicle_rates` included. Each
built-in model has a :attr:`~swarmfield.dynamics.vehicles.base.VehicleModel.kernel_code` and lays its
columns out in a row of :data:`WIDTH` floats in the order of its ``columns``:

- 0 ``point_mass``: none (v' = a_c);
- 1 ``multirotor``: tau, vh_max, vz_max, ah_max, az_max;
- 2 ``fixed_wing``: v_min, v_max, turn, climb_max, a_max.

A swarm with a model of a user's (no code) runs the numpy forms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.runtime import PARALLEL_FROM, kernel_array

__all__ = ["WIDTH", "POINT_MASS", "MULTIROTOR", "FIXED_WING", "rates_compiled", "project_compiled"]

#: Parameters per agent in the table the kernels read.
WIDTH = 5
POINT_MASS, MULTIROTOR, FIXED_WING = 0, 1, 2


@njit(cache=True, inline="always")
def _clip(x, bound):  # pragma: no cover - compiled
    return min(max(x, -bound), bound)


@njit(cache=True)
def _multirotor(a, v, s, p, vd, sd):  # pragma: no cover - compiled
    """The multirotor's (v', s') into vd, sd (3,); whether a limit changed the command."""
    tau, vh_max, vz_max, ah_max, az_max = p[0], p[1], p[2], p[3], p[4]
    sd[0], sd[1], sd[2] = a[0], a[1], a[2]
    # anti-windup: the setpoint does not grow past the speed limits
    sh_norm = math.sqrt(s[0] * s[0] + s[1] * s[1])
    m = max(sh_norm, 1e-300)
    radial = (a[0] * s[0] + a[1] * s[1]) / m
    out_h = sh_norm >= vh_max and radial > 0.0
    if out_h:
        sd[0] -= radial * s[0] / m
        sd[1] -= radial * s[1] / m
    out_z = (s[2] >= vz_max and a[2] > 0.0) or (s[2] <= -vz_max and a[2] < 0.0)
    if out_z:
        sd[2] = 0.0
    # the setpoint as the autopilot takes it (clipped), then first-order tracking
    scale_h = min(1.0, vh_max / m)
    vd[0] = (s[0] * scale_h - v[0]) / tau
    vd[1] = (s[1] * scale_h - v[1]) / tau
    vd[2] = (_clip(s[2], vz_max) - v[2]) / tau
    ah = math.sqrt(vd[0] * vd[0] + vd[1] * vd[1])
    over_h = ah > ah_max
    if over_h:
        f = ah_max / max(ah, 1e-300)
        vd[0] *= f
        vd[1] *= f
    z = _clip(vd[2], az_max)
    over_z = z != vd[2]
    vd[2] = z
    return out_h or out_z or over_h or over_z or scale_h < 1.0


@njit(cache=True)
def _fixed_wing(a, v, w, p, vd):  # pragma: no cover - compiled
    """The fixed wing's v' into vd (3,), in the air frame; whether a limit changed the command."""
    v_min, v_max, turn, climb_max, a_max = p[0], p[1], p[2], p[3], p[4]
    x, y, z = v[0] - w[0], v[1] - w[1], v[2] - w[2]
    Vh = max(math.sqrt(x * x + y * y), 1e-9)
    e0, e1 = x / Vh, y / Vh
    n0, n1 = -e1, e0
    V = math.sqrt(Vh * Vh + z * z)
    along = a[0] * e0 + a[1] * e1
    a_t = _clip(along, a_max)
    lim_t = a_t != along
    slow = V <= v_min and a_t < 0.0
    fast = V >= v_max and a_t > 0.0
    if slow or fast:
        a_t = 0.0
    side = a[0] * n0 + a[1] * n1
    lat = _clip(side, turn)
    lim_n = lat != side
    a_z = _clip(a[2], a_max)
    lim_z = a_z != a[2]
    climb = (z >= climb_max and a_z > 0.0) or (z <= -climb_max and a_z < 0.0)
    if climb:
        a_z = 0.0
    vd[0] = a_t * e0 + lat * n0
    vd[1] = a_t * e1 + lat * n1
    vd[2] = a_z
    return lim_t or slow or fast or lim_n or lim_z or climb


@njit(cache=True, inline="always")
def _rates_of_agent(k, state, model, vd, sd, limited):  # pragma: no cover - compiled
    """Row k's (v', s', limited): ``state`` (a, v, s, w) rows, ``model`` (code, table).

    The written arrays come one by one: in a parallel loop, writes through a tuple of arrays were
    lost (numba 0.68, measured against the numpy forms)."""
    a, v, s, w = state
    code, table = model
    i = k % code.shape[0]  # the agent within its swarm: the B swarms share the per-agent table
    c = code[i]
    sd[k, 0] = sd[k, 1] = sd[k, 2] = 0.0
    if c == MULTIROTOR:
        limited[k] = _multirotor(a[k], v[k], s[k], table[i], vd[k], sd[k])
    elif c == FIXED_WING:
        limited[k] = _fixed_wing(a[k], v[k], w[k], table[i], vd[k])
    else:
        vd[k, 0], vd[k, 1], vd[k, 2] = a[k, 0], a[k, 1], a[k, 2]
        limited[k] = False


@njit(cache=True, parallel=True)
def _rates_parallel(state, model, vd, sd, limited):  # pragma: no cover - compiled
    for k in prange(state[0].shape[0]):
        _rates_of_agent(np.int64(k), state, model, vd, sd, limited)


@njit(cache=True)
def _rates_serial(state, model, vd, sd, limited):  # pragma: no cover - compiled
    for k in range(state[0].shape[0]):
        _rates_of_agent(k, state, model, vd, sd, limited)


@njit(cache=True, inline="always")
def _projected_agent(k, v, w, code, table, out):  # pragma: no cover - compiled
    """A fixed wing's |v_az| <= climb rate, then its horizontal air speed into [v_min, v_max]."""
    i = k % code.shape[0]
    if code[i] != FIXED_WING:
        out[k, 0], out[k, 1], out[k, 2] = v[k, 0], v[k, 1], v[k, 2]
        return
    p = table[i]
    v_min, v_max, climb_max = p[0], p[1], p[3]
    x, y = v[k, 0] - w[k, 0], v[k, 1] - w[k, 1]
    vz = _clip(v[k, 2] - w[k, 2], climb_max)
    Vh = math.sqrt(x * x + y * y)
    lo = math.sqrt(max(v_min * v_min - vz * vz, 0.0))
    hi = math.sqrt(v_max * v_max - vz * vz)
    target = min(max(Vh, lo), hi)
    scale = target / max(Vh, 1e-300) if Vh > 0.0 else 1.0
    out[k, 0] = x * scale + w[k, 0]
    out[k, 1] = y * scale + w[k, 1]
    out[k, 2] = vz + w[k, 2]


@njit(cache=True, parallel=True)
def _project_parallel(v, w, code, table, out):  # pragma: no cover - compiled
    for k in prange(v.shape[0]):
        _projected_agent(np.int64(k), v, w, code, table, out)


@njit(cache=True)
def _project_serial(v, w, code, table, out):  # pragma: no cover - compiled
    for k in range(v.shape[0]):
        _projected_agent(k, v, w, code, table, out)


def _rows(arr, shape) -> np.ndarray:
    """``arr`` broadcast to ``shape`` (B, N, 3) as contiguous (B N, 3) float64 rows."""
    return kernel_array(arr, np.float64, shape).reshape(-1, 3)


def rates_compiled(a, v, s, wind, code: np.ndarray, table: np.ndarray):
    """(v', s', limited) of every agent, (B, N, 3) twice and (B, N), for ``code`` (N,) and ``table`` (N, WIDTH).

    The same contract as :func:`~swarmfield.dynamics.vehicles.base.vehicle_rates`; ``wind`` is (3,)
    or (B, N, 3).
    """
    B, N = a.shape[:2]
    L = B * N
    vd, sd = np.empty((L, 3)), np.empty((L, 3))
    limited = np.empty(L, dtype=np.bool_)
    kernel = _rates_parallel if L >= PARALLEL_FROM else _rates_serial
    state = (_rows(a, a.shape), _rows(v, a.shape), _rows(s, a.shape), _rows(wind, a.shape))
    kernel(state, (code, table), vd, sd, limited)
    return vd.reshape(B, N, 3), sd.reshape(B, N, 3), limited.reshape(B, N)


def project_compiled(v, wind, code: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Ground velocities (B, N, 3) with every fixed wing's put back in its envelope (the others unchanged)."""
    B, N = v.shape[:2]
    out = np.empty((B * N, 3))
    kernel = _project_parallel if B * N >= PARALLEL_FROM else _project_serial
    kernel(_rows(v, v.shape), _rows(wind, v.shape), code, table, out)
    return out.reshape(B, N, 3)

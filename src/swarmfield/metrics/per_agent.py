"""The per-agent quantities of a block of samples, compiled: what several metrics read at every
agent and every sample (:class:`~swarmfield.metrics.sample.Samples`).

At 10^6 agents the numpy forms of these cost more than a step of the law: each makes (S, B, N, 3)
temporaries (a gathered copy of every neighbour's position, a difference, its squares) before it
reduces them (docs/benchmarks.md, "On-the-fly metrics of a large swarm"). Each quantity here is
one pass over the agents, one agent per iteration, parallel over agents, on one thread below
:data:`~swarmfield.runtime.PARALLEL_FROM` agent-samples (:class:`~swarmfield.runtime.threads_for`:
a parallel region over a little work costs more than it saves; on one thread the region costs
about 2 us more than a serial loop, measured). Each has its numpy form beside it
(``*_reference``), which the tests hold it equal to: bit for bit for the distances and errors
(the same operations in the same order), and to the same verdicts for the Lyapunov check.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmfield.runtime import kernel_array, threads_for

__all__ = [
    "norms",
    "norms_reference",
    "nearest_distances",
    "nearest_distances_reference",
    "velocity_errors",
    "velocity_errors_reference",
    "lyapunov_increases",
    "lyapunov_increases_reference",
    "LYAPUNOV_FIELDS",
]


@njit(cache=True, inline="always")
def _nearest_one(m, x, nearest, out):  # pragma: no cover - compiled
    N = x.shape[1]
    ell = m // N
    i = m % N
    j = nearest[ell, i]
    if j < 0:
        out[ell, i] = np.inf
        return
    r0 = x[ell, i, 0] - x[ell, j, 0]
    r1 = x[ell, i, 1] - x[ell, j, 1]
    r2 = x[ell, i, 2] - x[ell, j, 2]
    d = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    out[ell, i] = d if d == d else np.inf  # a vanished agent (NaN) would hide every other from a minimum


@njit(cache=True, parallel=True)
def _nearest_all(x, nearest, out):  # pragma: no cover - compiled
    for m in prange(out.size):
        _nearest_one(np.int64(m), x, nearest, out)


def _rows(a: np.ndarray, tail: tuple, dtype=np.float64) -> np.ndarray:
    """``a`` (..., N) + tail as (L, N) + tail kernel rows of ``dtype`` (:func:`~swarmfield.runtime.kernel_array`)."""
    return kernel_array(a, dtype).reshape((-1, *a.shape[a.ndim - 1 - len(tail) :]))


def nearest_distances(x: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """|x_i - x_nearest(i)| for x (..., N, 3) and nearest (..., N) (-1: none): (..., N), inf where
    there is no neighbour and for a vanished agent (NaN)."""
    shape = nearest.shape
    rows, idx = _rows(x, (3,)), _rows(nearest, (), np.int64)
    out = np.empty(idx.shape)
    with threads_for(out.size):
        _nearest_all(rows, idx, out)
    return out.reshape(shape)


def nearest_distances_reference(x: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """:func:`nearest_distances` in numpy (the reference the tests hold the compiled form to)."""
    has = nearest >= 0
    j = np.where(has, nearest, 0)
    xj = np.take_along_axis(x, j[..., None], axis=-2)
    r = x - xj
    d = np.sqrt(r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1] + r[..., 2] * r[..., 2])
    return np.where(has & ~np.isnan(d), d, np.inf)


@njit(cache=True, inline="always")
def _norm_one(m, a, out):  # pragma: no cover - compiled
    N = a.shape[1]
    ell = m // N
    i = m % N
    out[ell, i] = np.sqrt(a[ell, i, 0] * a[ell, i, 0] + a[ell, i, 1] * a[ell, i, 1] + a[ell, i, 2] * a[ell, i, 2])


@njit(cache=True, parallel=True)
def _norm_all(a, out):  # pragma: no cover - compiled
    for m in prange(out.size):
        _norm_one(np.int64(m), a, out)


def norms(a: np.ndarray) -> np.ndarray:
    """|a_i| for a (..., N, 3): (..., N)."""
    rows = _rows(a, (3,))
    out = np.empty(rows.shape[:2])
    with threads_for(out.size):
        _norm_all(rows, out)
    return out.reshape(a.shape[:-1])


def norms_reference(a: np.ndarray) -> np.ndarray:
    """:func:`norms` in numpy."""
    return np.sqrt(a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1] + a[..., 2] * a[..., 2])


@njit(cache=True, inline="always")
def _error_one(m, v, vt, out):  # pragma: no cover - compiled
    N = v.shape[1]
    ell = m // N
    i = m % N
    k = i if vt.shape[1] > 1 else 0
    e0 = v[ell, i, 0] - vt[ell, k, 0]
    e1 = v[ell, i, 1] - vt[ell, k, 1]
    e2 = v[ell, i, 2] - vt[ell, k, 2]
    ee = e0 * e0 + e1 * e1 + e2 * e2
    out[ell, i] = ee if ee == ee else 0.0  # a vanished agent has no velocity to be in error


@njit(cache=True, parallel=True)
def _error_all(v, vt, out):  # pragma: no cover - compiled
    for m in prange(out.size):
        _error_one(np.int64(m), v, vt, out)


def velocity_errors(v: np.ndarray, v_target: np.ndarray) -> np.ndarray:
    """|v_i - v*_i|^2 for v (..., N, 3) and v_target (..., 1, 3) or (..., N, 3): (..., N), 0 for a
    vanished agent (NaN)."""
    shape = v.shape[:-1]
    rows = _rows(v, (3,))
    target = kernel_array(v_target, np.float64, (*shape[:-1], v_target.shape[-2], 3)).reshape(rows.shape[0], -1, 3)
    out = np.empty(rows.shape[:2])
    with threads_for(out.size):
        _error_all(rows, target, out)
    return out.reshape(shape)


def velocity_errors_reference(v: np.ndarray, v_target: np.ndarray) -> np.ndarray:
    """:func:`velocity_errors` in numpy."""
    e = v - v_target
    ee = e[..., 0] * e[..., 0] + e[..., 1] * e[..., 1] + e[..., 2] * e[..., 2]
    return np.where(np.isnan(ee), 0.0, ee)


@njit(cache=True, inline="always")
def _increase_one(m, prev, now, has_prev, rtol, out):  # pragma: no cover - compiled
    V, nbr, obs, tidx, noise, excluded = now
    pV, pnbr, pobs, ptidx, pnoise, pexcluded = prev
    N = V.shape[2]
    b = m // N
    i = m % N
    for k in range(0 if has_prev else 1, V.shape[0]):
        if k == 0:  # the step from the previous block's last sample
            V0, n0, o0, t0, z0, x0 = (
                pV[0, b, i],
                pnbr[0, b, i],
                pobs[0, b, i],
                ptidx[0, b],
                pnoise[0, b, i],
                pexcluded[0, b, i],
            )
        else:
            q = k - 1
            V0, n0, o0, t0, z0, x0 = (
                V[q, b, i],
                nbr[q, b, i],
                obs[q, b, i],
                tidx[q, b],
                noise[q, b, i],
                excluded[q, b, i],
            )
        if x0 or excluded[k, b, i] or n0 != nbr[k, b, i] or o0 != obs[k, b, i] or t0 != tidx[k, b]:
            continue
        allowed = rtol * abs(V0) + z0 + noise[k, b, i] + 1e-300
        if not V[k, b, i] - V0 <= allowed:  # NaN (an overflowed V) is not shown to decrease either
            out[b, i] = True
            return
    out[b, i] = False


@njit(cache=True, parallel=True)
def _increase_all(prev, now, has_prev, rtol, out):  # pragma: no cover - compiled
    for m in prange(out.size):
        _increase_one(np.int64(m), prev, now, has_prev, rtol, out)


#: The arrays of the Lyapunov check, in the kernels' order, and their types.
LYAPUNOV_FIELDS = (("V", np.float64), ("nbr", np.int64), ("obs", np.int64), ("tidx", np.int64),
                   ("noise", np.float64), ("excluded", np.bool_))  # fmt: skip


def lyapunov_increases(now: dict, prev: dict | None, rtol: float) -> np.ndarray:
    """(B, N): whether V_i rises beyond the allowed error over some step of the samples ``now``,
    the first step being from ``prev`` (the previous block's last sample) where given.

    ``now`` and ``prev`` map the names of :data:`LYAPUNOV_FIELDS` to (S, B, N) arrays (``tidx``:
    (S, B)); :class:`~swarmfield.metrics.lyapunov.Lyapunov` has the rule: a step is checked where
    the agent is excluded at neither end and its neighbour, obstacle and target are the same at both.
    """
    S, B, N = np.shape(now["V"])
    out = np.zeros((B, N), dtype=np.bool_)
    if S + (prev is not None) < 2:
        return out
    cur = tuple(kernel_array(now[k], t) for k, t in LYAPUNOV_FIELDS)
    before = cur if prev is None else tuple(kernel_array(prev[k], t) for k, t in LYAPUNOV_FIELDS)
    with threads_for(cur[0].size):  # the block's work (samples x agents), not its agents alone
        _increase_all(before, cur, prev is not None, float(rtol), out)
    return out


def lyapunov_increases_reference(now: dict, prev: dict | None, rtol: float) -> np.ndarray:
    """:func:`lyapunov_increases` in numpy."""
    both = now if prev is None else {k: np.concatenate([prev[k], a]) for k, a in now.items()}
    S, B, N = np.shape(both["V"])
    if S < 2:
        return np.zeros((B, N), dtype=bool)
    same = (
        ~both["excluded"][:-1]
        & ~both["excluded"][1:]
        & (both["nbr"][:-1] == both["nbr"][1:])
        & (both["obs"][:-1] == both["obs"][1:])
        & (both["tidx"][:-1] == both["tidx"][1:])[..., None]
    )
    V0, V1 = both["V"][:-1], both["V"][1:]
    with np.errstate(invalid="ignore", over="ignore"):  # an overflowed V (inf - inf) is not shown to decrease
        allowed = rtol * np.abs(V0) + both["noise"][:-1] + both["noise"][1:] + 1e-300
        return np.any(same & ~(V1 - V0 <= allowed), axis=0)

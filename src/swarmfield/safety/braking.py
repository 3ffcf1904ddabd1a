"""Braking trajectories of the ``backup`` filter form (:mod:`swarmfield.safety.backup`), compiled.

The backup command of agent i, held over one control period T, is u_b = -a_i v/|v| while
|v| >= a_i T and u_b = -v/T in the last period: :func:`braking_trajectory` traces it; the least
gap of two such trajectories is :func:`braking_gap`; :func:`keeps` checks a held command against
the pair condition on sampled trajectories with the interpolation errors taken off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "braking_trajectory",
    "braking_gap",
    "deviation_gain",
    "plan",
    "backup_gain",
    "progress",
    "braked_distance",
    "seg_dist",
    "curve",
    "held",
    "sample_times",
    "dot",
    "keeps",
    "keeps_robust",
    "held_period_keeps",
    "quad_min",
]


@njit(cache=True, inline="always")
def plan(s, a, T):  # pragma: no cover - compiled
    """Braking plan from speed s: full periods k, speed entering the last one, stop time."""
    k = math.floor(s / (a * T)) if s > 0.0 else 0.0
    sk = s - a * k * T
    if sk < 0.0:  # rounding at an exact multiple
        sk = 0.0
    t_stop = k * T + (T if sk > 0.0 else 0.0)
    return k, sk, t_stop


@njit(cache=True, inline="always")
def backup_gain(s, a, T):  # pragma: no cover - compiled
    """The backup command is u_b = -gain v: the bound against v (gain a/s) while s >= a T, and in
    the last period what stops it (1/T)."""
    return a / s if s >= a * T else 1.0 / T


@njit(cache=True, inline="always")
def progress(s, a, T, k, sk, tau):  # pragma: no cover - compiled
    """Distance travelled along the braking line after time tau."""
    t1 = k * T
    if tau <= t1:
        return s * tau - 0.5 * a * tau * tau
    phi_k = s * t1 - 0.5 * a * t1 * t1
    sig = min(tau - t1, T)
    return phi_k + sk * sig - 0.5 * (sk / T) * sig * sig


@njit(cache=True, inline="always")
def braked_distance(s, a, T):  # pragma: no cover - compiled
    """phi(s): how far the backup takes an agent at speed s before it stops."""
    k, sk, t_stop = plan(s, a, T)
    return progress(s, a, T, k, sk, t_stop)


@njit(cache=True)
def _trajectory(x, v, a, T, taus):  # pragma: no cover - compiled
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    k, sk, _ = plan(s, a, T)
    out = np.empty((len(taus), 3))
    for m in range(len(taus)):
        f = progress(s, a, T, k, sk, taus[m]) / s if s > 0.0 else 0.0
        for d in range(3):
            out[m, d] = x[d] + v[d] * f
    return out


def braking_trajectory(
    x: np.ndarray, v: np.ndarray, max_acceleration: float, period: float, taus: np.ndarray
) -> np.ndarray:
    """B(tau): where an agent at ``x`` (3,), m, with velocity ``v`` (3,), m/s,
    is at each time ``taus`` (T,), s, while it brakes with the backup command
    (bound ``max_acceleration``, m/s^2, held over ``period``, s). Returns (T, 3), m."""
    return _trajectory(
        np.asarray(x, float), np.asarray(v, float), float(max_acceleration), float(period), np.asarray(taus, float)
    )


@njit(cache=True, inline="always")
def seg_dist(q0, q1):  # pragma: no cover - compiled
    """Distance from the origin to the segment [q0, q1] (3-vectors as tuples)."""
    dx, dy, dz = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    dd = dx * dx + dy * dy + dz * dz
    t = 0.0
    if dd > 0.0:
        t = -(q0[0] * dx + q0[1] * dy + q0[2] * dz) / dd
        t = min(1.0, max(0.0, t))
    px, py, pz = q0[0] + t * dx, q0[1] + t * dy, q0[2] + t * dz
    return math.sqrt(px * px + py * py + pz * pz)


@njit(cache=True)
def _gap(p, vi, ai, vj, aj, T, tol):  # pragma: no cover - compiled
    """Lower bound on min_tau |B_i - B_j| for x_i - x_j = p; aj = 0 and vj = 0: a static point."""
    si = math.sqrt(vi[0] ** 2 + vi[1] ** 2 + vi[2] ** 2)
    sj = math.sqrt(vj[0] ** 2 + vj[1] ** 2 + vj[2] ** 2)
    ki, ski, ti = plan(si, ai, T)
    if sj > 0.0:
        kj, skj, tj = plan(sj, aj, T)
    else:
        kj, skj, tj = 0.0, 0.0, 0.0
    t_end = max(ti, tj)
    if t_end == 0.0:
        return math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2)
    curv = ai + (aj if sj > 0.0 else 0.0)
    n = int(math.ceil(t_end * math.sqrt(curv / (8.0 * tol))))
    n = min(max(n, 1), 4096)
    delta = t_end / n
    best = np.inf
    q0 = (p[0], p[1], p[2])
    for m in range(1, n + 1):
        tau = m * delta
        fi = progress(si, ai, T, ki, ski, tau) / si if si > 0.0 else 0.0
        fj = progress(sj, aj, T, kj, skj, tau) / sj if sj > 0.0 else 0.0
        q1 = (p[0] + vi[0] * fi - vj[0] * fj, p[1] + vi[1] * fi - vj[1] * fj, p[2] + vi[2] * fi - vj[2] * fj)
        best = min(best, seg_dist(q0, q1))
        q0 = q1
    return best - curv * delta * delta / 8.0


def braking_gap(
    p: np.ndarray, v_i: np.ndarray, a_i: float, v_j: np.ndarray, a_j: float, period: float, tolerance: float = 1e-3
) -> float:
    """A lower bound, within ``tolerance`` (m), on the closest approach of two
    agents (x_i - x_j = ``p``, m; velocities m/s; bounds m/s^2) that both brake
    with the backup command held over ``period`` (s). ``v_j = 0`` is a static point."""
    return float(
        _gap(
            np.asarray(p, float),
            np.asarray(v_i, float),
            float(a_i),
            np.asarray(v_j, float),
            float(a_j),
            float(period),
            float(tolerance),
        )
    )


@njit(cache=True)
def curve(x, v, a, T, taus, out):  # pragma: no cover - compiled
    """Braking trajectory from (x, v) sampled at the times ``taus`` (n + 1,) into out (n + 1, 3)."""
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    k, sk, _ = plan(s, a, T)
    for m in range(len(taus)):
        f = progress(s, a, T, k, sk, taus[m]) / s if s > 0.0 else 0.0
        for d in range(3):
            out[m, d] = x[d] + v[d] * f


@njit(cache=True)
def held(x, v, u, a, T, taus, out):  # pragma: no cover - compiled
    """u held for T, then the backup: sampled like :func:`curve`."""
    x1 = np.empty(3)
    v1 = np.empty(3)
    for d in range(3):
        x1[d] = x[d] + v[d] * T + 0.5 * u[d] * T * T
        v1[d] = v[d] + u[d] * T
    s1 = math.sqrt(v1[0] ** 2 + v1[1] ** 2 + v1[2] ** 2)
    k, sk, _ = plan(s1, a, T)
    for m in range(len(taus)):
        tau = taus[m]
        if tau <= T:
            for d in range(3):
                out[m, d] = x[d] + v[d] * tau + 0.5 * u[d] * tau * tau
        else:
            f = progress(s1, a, T, k, sk, tau - T) / s1 if s1 > 0.0 else 0.0
            for d in range(3):
                out[m, d] = x1[d] + v1[d] * f


@njit(cache=True)
def sample_times(T, t_end, h0, most):  # pragma: no cover - compiled
    """The times the filter samples at: the held period [0, T] in k1 = ceil(T/h0) equal steps
    (so that tau = T is a sample), then steps of h0 to t_end; at most ``most`` + 1 samples
    (h0 widened if need be). Returns (taus, k1, h): h the largest spacing."""
    k1 = max(int(math.ceil(T / h0 - 1e-9)), 1)
    if k1 >= most:  # a period far longer than the spacing: no room to align, plain equal steps
        n = most
        h = t_end / n
        taus = np.empty(n + 1)
        for m in range(n + 1):
            taus[m] = m * h
        return taus, 0, h
    rest = max(t_end - T, 0.0)
    n2 = int(math.ceil(rest / h0 - 1e-9))
    if k1 + n2 > most:
        n2 = most - k1
        h0 = rest / n2
    h1 = T / k1
    taus = np.empty(k1 + n2 + 1)
    for m in range(k1 + 1):
        taus[m] = m * h1
    for j in range(1, n2 + 1):
        taus[k1 + j] = T + j * h0
    return taus, k1, max(h0, h1)


@njit(cache=True, inline="always")
def dot(a, b):  # pragma: no cover - compiled
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def quad_min(a, b, c):  # pragma: no cover - compiled
    """The least of a + b t + c t^2 on [0, 1]."""
    g = min(a, a + b + c)
    if c > 0.0:
        t = -b / (2.0 * c)
        if 0.0 < t < 1.0:
            g = min(g, a + b * t + c * t * t)
    return g


@njit(cache=True)
def keeps(Q, D, c2, share, eq, ed, skip):  # pragma: no cover - compiled
    """Does q(tau).delta(tau) >= -share (|q|^2 - c^2) hold between every pair of samples?

    Q, D : (n + 1, 3) samples of q (the pair's offset on the braking
    trajectories) and delta (the agent's deviation from its own); both are
    linearly interpolated. The interpolation error of a C^1 curve with |f''| <= M is at
    most (M d^2 / 8) 4 t (1 - t) at the fraction t of a segment of length d: eq and ed are
    the largest values (t = 1/2), and the error vanishes at the samples, so the bound on
    each segment stays a quadratic in t, taken at its least. The first ``skip`` segments are
    certified otherwise (the held period, :func:`held_period_keeps`) and not checked.
    """
    n = Q.shape[0] - 1
    for m in range(skip, n):
        q0, q1, d0, d1 = Q[m], Q[m + 1], D[m], D[m + 1]
        dq = q1 - q0
        dd = d1 - d0
        # g(t) = q.delta + share |q|^2 - share c^2 along the interpolants, t in [0, 1]
        A = dot(q0, d0) + share * (dot(q0, q0) - c2)
        Bc = dot(q0, dd) + dot(dq, d0) + 2.0 * share * dot(q0, dq)
        C = dot(dq, dd) + share * dot(dq, dq)
        qn = math.sqrt(max(dot(q0, q0), dot(q1, q1)))
        dn = math.sqrt(max(dot(d0, d0), dot(d1, d1)))
        E = eq * dn + qn * ed + eq * ed + 2.0 * share * qn * eq
        if quad_min(A, Bc - 4.0 * E, C + 4.0 * E) < 0.0:
            return False
    return True


@njit(cache=True)
def keeps_robust(Q, D, c, share, eq, ed, R, skip):  # pragma: no cover - compiled
    """:func:`keeps` for a sensed offset Q that may be off the true one by up to R (m) at every tau.

    The true pair condition q.delta >= -share (|q|^2 - c^2), with |q| >= c (the set the filter
    keeps), follows from

        q^.delta - R |delta| + share (max(c, |q^| - R)^2 - c^2) >= 0,

    checked on each segment with lower bounds: q^.delta on the interpolants (a quadratic in t)
    less the interpolation errors (vanishing at the samples, as in :func:`keeps`); |delta| at
    most the interpolant's, (1 - t)|d0| + t|d1|, plus ed 4t(1 - t); |q^| at least the
    segment's distance to the origin less eq.
    """
    n = Q.shape[0] - 1
    for m in range(skip, n):
        q0, q1, d0, d1 = Q[m], Q[m + 1], D[m], D[m + 1]
        dq = q1 - q0
        dd = d1 - d0
        qn = math.sqrt(max(dot(q0, q0), dot(q1, q1)))
        n0 = math.sqrt(dot(d0, d0))
        n1 = math.sqrt(dot(d1, d1))
        dn = max(n0, n1)
        reach = max(c, seg_dist(q0, q1) - eq - R)
        A = dot(q0, d0) + share * (reach * reach - c * c) - R * n0
        Bc = dot(q0, dd) + dot(dq, d0) - R * (n1 - n0)
        C = dot(dq, dd)
        E = eq * dn + qn * ed + eq * ed + R * ed
        if quad_min(A, Bc - 4.0 * E, C + 4.0 * E) < 0.0:
            return False
    return True


@njit(cache=True)
def held_period_keeps(q0, w, beta, du, T, pair):  # pragma: no cover - compiled
    """The pair condition over the held period tau in [0, T], from the exact motion; ``pair`` is
    the pair's (share, c, m_lb, R).

    While the command u is held, q(tau) = q0 + w tau + beta tau^2 / 2 (beta the difference of
    the two braking commands) and delta(tau) = du tau^2 / 2 (du = u - u_b), so

        q.delta >= tau^2 / 2 (q0.du - T |w.du| - T^2 |beta.du| / 2 - R |du|) =: tau^2 kappa / 2,

    R covering a sensed q (:func:`keeps_robust`). With |q| >= max(c, m_lb - R) it holds if
    share (max(c, m_lb - R)^2 - c^2) + T^2 min(0, kappa) / 2 >= 0: a move that opens the gap
    passes from the boundary itself, where the interpolated test's error terms would not let
    it (agents at rest on the boundary could never leave it).
    """
    share, c, m_lb, R = pair
    kappa = dot(q0, du) - T * abs(dot(w, du)) - 0.5 * T * T * abs(dot(beta, du)) - R * math.sqrt(dot(du, du))
    reach = max(c, m_lb - R)
    return share * (reach * reach - c * c) + 0.5 * T * T * min(0.0, kappa) >= 0.0


def deviation_gain(speed: np.ndarray, max_acceleration: np.ndarray, period: float) -> np.ndarray:
    """kappa = T |v| / a + 2 T^2 (s^2): a command u held for one period keeps
    the agent, and then its braking trajectory, within kappa |u - u_b| (m) of
    the braking trajectory it had (module docstring)."""
    return period * speed / max_acceleration + 2.0 * period * period

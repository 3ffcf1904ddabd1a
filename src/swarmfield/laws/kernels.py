"""The neighbourhood laws, compiled (numba): one per-pair term and one finish per law, and the kernel
that runs them for every agent with the neighbours' states read in place (no gathered copies).

A law that has a compiled form says so by :meth:`compiled` (``(code, params)``, or None where it
cannot run compiled, e.g. a user's potential family). The kernel :func:`neighbourhood_law` takes
each agent's row of neighbour indices (``sensing.k_nearest``: nearest first, -1 unused) and
returns the desired u_i/m_i. Scalars in, scalars out, as the thesis's fused kernels
(:mod:`swarmfield.engine.fused_kernels`): handing arrays to the per-agent functions made numba's
code several times slower there.

The numpy laws (:mod:`swarmfield.laws.apf`, :mod:`~swarmfield.laws.flocking`,
:mod:`~swarmfield.laws.boids`, :mod:`~swarmfield.laws.formation`) are the reference; the tests
hold each compiled law equal to its reference to 1e-12 (``tests/laws/test_compiled_laws.py``).
"""

from __future__ import annotations

import math

from numba import njit, prange

from swarmfield.laws.potentials import Gaussian, Gradient, NoPotential, Sinusoidal
from swarmfield.registry import POTENTIALS

__all__ = [
    "family_code",
    "agent_law",
    "nearest_obstacle",
    "neighbourhood_law",
    "APF",
    "OLFATI_SABER",
    "REYNOLDS",
    "FORMATION",
    "SINGULAR",
]

#: The law codes of :func:`neighbourhood_law`.
APF, OLFATI_SABER, REYNOLDS, FORMATION = 1, 2, 3, 4

#: Gain used where a potential is singular (the thesis law's SINGULAR_GAIN), 1/s.
SINGULAR = 1e200

_CODES = {"none": (0, NoPotential), "gradient": (1, Gradient), "gaussian": (2, Gaussian), "sinusoidal": (3, Sinusoidal)}


def family_code(family) -> int | None:
    """Kernel code of a built-in family, or None for any other (user) family."""
    # only the built-in instance itself: a user may register a subclass, or replace a built-in name
    for name, (code, cls) in _CODES.items():
        if type(family) is cls and name in POTENTIALS and POTENTIALS.get(name) is family:
            return code
    return None


@njit(cache=True, inline="always")
def ipow(D, p):  # pragma: no cover - compiled
    """D^p for a small integer p >= 0 by multiplication: exact for p <= 2 like libm's pow, within
    an ulp or two above; far cheaper than pow."""
    out = 1.0
    for _ in range(p):
        out *= D
    return out


@njit(cache=True, inline="always")
def family(code, D, p):  # pragma: no cover - compiled
    """(V(D), dV/dD) of the built-in family ``code`` (:data:`_CODES`)."""
    if code == 0:
        return 0.0, 0.0
    if p == 1:  # the common case, without any power
        Dpm1 = 1.0
        Dp = D
    else:
        Dpm1 = ipow(D, p - 1)
        Dp = Dpm1 * D
    if code == 1:
        if D == 0.0:
            return math.inf, -math.inf
        return 1.0 / Dp, -p / (Dp * D)
    if code == 2:
        ex = math.exp(-Dp)
        return ex, -p * Dpm1 * ex
    Dp1 = 1.0 + Dp
    arg = 0.5 * math.pi / Dp1
    return math.sin(arg), -(0.5 * math.pi) * p * Dpm1 / (Dp1 * Dp1) * math.cos(arg)


@njit(cache=True, inline="always")
def _slope(code, p, r0, r1, r2, clearance):  # pragma: no cover - compiled
    """V'(D) 4 q for D = q^2, q = |r|^2 - clearance^2 (the gradient of V along r, divided by r);
    on a singular family's sphere -inf * 0 is taken as a huge outward slope (laws.apf)."""
    q = (r0 * r0 + r1 * r1 + r2 * r2) - clearance * clearance
    _, dV = family(code, q * q, p)
    s = dV * 4.0 * q
    if math.isnan(s):
        return -SINGULAR
    if s == math.inf:
        return SINGULAR
    if s == -math.inf:
        return -SINGULAR
    return s


@njit(cache=True, inline="always")
def _bump(z, h):  # pragma: no cover - compiled
    if z < h:
        return 1.0
    if z <= 1.0:
        return 0.5 * (1.0 + math.cos(math.pi * (z - h) / (1.0 - h)))
    return 0.0


@njit(cache=True, inline="always")
def _phi(z, a, b):  # pragma: no cover - compiled
    c0 = abs(a - b) / math.sqrt(4.0 * a * b)
    s = z + c0
    return 0.5 * ((a + b) * s / math.sqrt(1.0 + s * s) + (a - b))


@njit(cache=True, inline="always")
def _pair(code, prm, r0, r1, r2, w0, w1, w2, ci, si0, si1, si2, sj0, sj1, sj2, spacing):  # pragma: no cover
    """One sensed neighbour's terms: p = x_i - x_j, w = v_i - v_j, own c_i, slots r_i, r_j, spacing.

    Returns three vectors and two counts that :func:`_finish` turns into the command:
    APF (and formation's base): A = sum slope p. Olfati-Saber: A = sum phi_a n, C = sum a_ij (-w).
    Reynolds: A = sum p / |p|^2 (separation), C = sum -w (alignment, n1 of them), E = sum -p
    (cohesion, n2). Formation: C = sum w (alignment), E = sum shape error (slots: e_ij; spacing:
    (|p| - d) p/|p|, n2 of them).
    """
    a0 = a1 = a2 = c0 = c1 = c2 = e0 = e1 = e2 = 0.0
    n1 = n2 = 0.0
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    if code == APF or code == FORMATION:
        if prm[2] != 0.0:
            s = _slope(int(prm[1]), int(prm[3]), r0, r1, r2, ci)
            a0, a1, a2 = s * r0, s * r1, s * r2
        if code == FORMATION:
            c0, c1, c2 = w0, w1, w2
            if math.isfinite(si0):  # a slot shape
                e0 = r0 - (si0 - sj0)
                e1 = r1 - (si1 - sj1)
                e2 = r2 - (si2 - sj2)
            elif math.isfinite(spacing):
                dist = math.sqrt(d2)
                if dist <= prm[9] * spacing and dist > 0.0:
                    pull = dist - spacing
                    e0, e1, e2 = pull * (r0 / dist), pull * (r1 / dist), pull * (r2 / dist)
                    n2 = 1.0
    elif code == OLFATI_SABER:
        d, ratio, eps, h = prm[1], prm[2], prm[3], prm[6]
        r = ratio * d
        if d2 < r * r:
            r_a = (math.sqrt(1.0 + eps * (r * r)) - 1.0) / eps
            d_a = (math.sqrt(1.0 + eps * (d * d)) - 1.0) / eps
            z = (math.sqrt(1.0 + eps * d2) - 1.0) / eps
            rho = _bump(z / r_a, h)
            phi_a = rho * _phi(z - d_a, prm[4], prm[5])
            root = math.sqrt(1.0 + eps * d2)
            a0, a1, a2 = phi_a * (-r0 / root), phi_a * (-r1 / root), phi_a * (-r2 / root)
            c0, c1, c2 = rho * -w0, rho * -w1, rho * -w2
    else:  # REYNOLDS
        rs, ra, rc = prm[2], prm[4], prm[6]
        if d2 < rs * rs and d2 > 0.0:
            inv = 1.0 / d2
            a0, a1, a2 = inv * r0, inv * r1, inv * r2
        if d2 < ra * ra:
            c0, c1, c2 = -w0, -w1, -w2
            n1 = 1.0
        if d2 < rc * rc:
            e0, e1, e2 = -r0, -r1, -r2
            n2 = 1.0
    return a0, a1, a2, c0, c1, c2, e0, e1, e2, n1, n2


@njit(cache=True, inline="always")
def nearest_obstacle(xi0, xi1, xi2, obst):  # pragma: no cover - compiled
    """The index of the point obstacle (M, 3) nearest to (xi0, xi1, xi2), ties to the lowest; -1 with none."""
    best = math.inf
    ob_i = -1
    for o in range(obst.shape[0]):
        r0 = xi0 - obst[o, 0]
        r1 = xi1 - obst[o, 1]
        r2 = xi2 - obst[o, 2]
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        if d2 < best:
            best = d2
            ob_i = o
    return ob_i


@njit(cache=True, inline="always")
def agent_law(code, prm, x, v, index, s, i, kcap, vt0, vt1, vt2, ci, bi, obst, slot, spacing, p):  # pragma: no cover
    """One agent's desired u_i/m_i and nearest obstacle: agent i of swarm ``s`` of the state ``x``,
    ``v`` (S, N, 3), its first ``kcap`` neighbours ``index[s, i]``; v* (vt0, vt1, vt2), own c_i and
    b_i, point obstacles ``obst`` (M, 3), slots ``slot[p]`` (N, 3) and the spacing of its swarm.

    Returns (u0, u1, u2, obstacle index). Inlined where it is called: the law kernel below and the
    batch loop of :mod:`swarmfield.engine.batch_kernels` run the same arithmetic, bit for bit.
    """
    M = obst.shape[0]
    xi0, xi1, xi2 = x[s, i, 0], x[s, i, 1], x[s, i, 2]
    vi0, vi1, vi2 = v[s, i, 0], v[s, i, 1], v[s, i, 2]
    si0, si1, si2 = slot[p, i, 0], slot[p, i, 1], slot[p, i, 2]
    A0 = A1 = A2 = C0 = C1 = C2 = E0 = E1 = E2 = 0.0
    n0 = n1 = n2 = 0.0
    for kk in range(kcap):
        j = index[s, i, kk]
        if j < 0:
            continue
        t = _pair(
            code,
            prm,
            xi0 - x[s, j, 0],
            xi1 - x[s, j, 1],
            xi2 - x[s, j, 2],
            vi0 - v[s, j, 0],
            vi1 - v[s, j, 1],
            vi2 - v[s, j, 2],
            ci,
            si0,
            si1,
            si2,
            slot[p, j, 0],
            slot[p, j, 1],
            slot[p, j, 2],
            spacing,
        )
        A0 += t[0]
        A1 += t[1]
        A2 += t[2]
        C0 += t[3]
        C1 += t[4]
        C2 += t[5]
        E0 += t[6]
        E1 += t[7]
        E2 += t[8]
        n0 += 1.0
        n1 += t[9]
        n2 += t[10]
    # obstacles: the nearest, and the potential force of every one
    ob_i = nearest_obstacle(xi0, xi1, xi2, obst)
    O0 = O1 = O2 = 0.0
    if (code == APF or code == FORMATION) and prm[5] != 0.0:
        for o in range(M):
            r0 = xi0 - obst[o, 0]
            r1 = xi1 - obst[o, 1]
            r2 = xi2 - obst[o, 2]
            sl = _slope(int(prm[4]), int(prm[6]), r0, r1, r2, bi)
            O0 += sl * r0
            O1 += sl * r1
            O2 += sl * r2
    k = prm[0]
    u0 = -k * (vi0 - vt0)
    u1 = -k * (vi1 - vt1)
    u2 = -k * (vi2 - vt2)
    if code == APF or code == FORMATION:
        u0 = u0 + -prm[2] * A0
        u1 = u1 + -prm[2] * A1
        u2 = u2 + -prm[2] * A2
        if M:
            u0 = u0 + -prm[5] * O0
            u1 = u1 + -prm[5] * O1
            u2 = u2 + -prm[5] * O2
        if code == FORMATION:
            count = max(n0, 1.0)
            k_p, k_a = prm[7], prm[8]
            align0, align1, align2 = -k_a * C0 / count, -k_a * C1 / count, -k_a * C2 / count
            if math.isfinite(si0):
                sh0, sh1, sh2 = -k_p * E0 / count, -k_p * E1 / count, -k_p * E2 / count
            else:
                near = max(n2, 1.0)
                sh0, sh1, sh2 = -k_p * E0 / near, -k_p * E1 / near, -k_p * E2 / near
            u0 = u0 + align0 + sh0
            u1 = u1 + align1 + sh1
            u2 = u2 + align2 + sh2
    elif code == OLFATI_SABER:
        c1a, c2a = prm[7], prm[8]
        u0 = c1a * A0 + c2a * C0 + u0
        u1 = c1a * A1 + c2a * C1 + u1
        u2 = c1a * A2 + c2a * C2 + u2
    else:  # REYNOLDS
        ws, wa, wc = prm[1], prm[3], prm[5]
        u0 = ws * A0 + u0 + wa * (C0 / max(n1, 1.0)) + wc * (E0 / max(n2, 1.0))
        u1 = ws * A1 + u1 + wa * (C1 / max(n1, 1.0)) + wc * (E1 / max(n2, 1.0))
        u2 = ws * A2 + u2 + wa * (C2 / max(n1, 1.0)) + wc * (E2 / max(n2, 1.0))
    return u0, u1, u2, ob_i


@njit(cache=True, parallel=True)
def neighbourhood_law(code, prm, x, v, vt, index, c, b, obst, slot, spacing, u, oidx):  # pragma: no cover
    """Desired u_i/m_i (B, N, 3) into ``u`` and the nearest obstacle (B, N) into ``oidx`` (-1: none).

    Parameters
    ----------
    code, prm : the law (:data:`APF` ... :data:`FORMATION`) and its float parameters (``compiled()``).
    x, v : (B, N, 3); vt : (B, 1, 3) or (B, N, 3) v*; index : (B, N, K) sensed neighbours.
    c, b : (B, N) security distance and obstacle clearance; obst : (M, 3) point obstacles.
    slot : (B, N, 3) formation slots (NaN under a spacing, or no formation); spacing : (B,) (NaN: none).
    """
    B, N, K = index.shape
    per_agent_target = vt.shape[1] > 1
    for m in prange(B * N):
        bb = m // N
        i = m % N
        row = i if per_agent_target else 0
        u0, u1, u2, ob_i = agent_law(
            code, prm, x, v, index, bb, i, K, vt[bb, row, 0], vt[bb, row, 1], vt[bb, row, 2], c[bb, i], b[bb, i],
            obst, slot, spacing[bb], bb,
        )  # fmt: skip
        oidx[bb, i] = ob_i
        u[bb, i, 0] = u0
        u[bb, i, 1] = u1
        u[bb, i, 2] = u2

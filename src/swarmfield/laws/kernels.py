"""The neighbourhood laws, compiled (numba): one per-pair term and one finish per law, and the kernel
that runs them for every agent with the neighbours' states read in place (no gathered copies).

A law that has a compiled form says so by :meth:`compiled`: its parameters as a record of
:data:`LAW_PARAMS` (:func:`law_params`; the ``law`` field is its code), or None where it cannot run
compiled, e.g. a user's potential family. The kernel :func:`neighbourhood_law` takes each agent's
row of neighbour indices (``sensing.k_nearest``: nearest first, -1 unused) and returns the desired
u_i/m_i. The per-agent functions take scalars and
tuples of scalars, as the thesis's fused kernels (:mod:`swarmfield.engine.fused_kernels`): handing
arrays to them made numba's code several times slower there. Each agent branches once on its law
(:func:`agent_law`), not once per pair.

Parameters travel as one record (a 1-element structured array, read as ``law[0].k``): each field
named, one compiled specialisation for every law, and in the measurement of
``benchmarks/kernel_records.py`` (``docs/benchmarks.md``) the same kernel time as a float array or
a named tuple, with a call about 1.2x a float array's and a third of a named tuple's. A record
scalar (``arr[0]``) cannot be passed to a parallel kernel (numba 0.68 fails to lower it), hence
the 1-element array. Arrays travel in plain tuples (``swarm``, ``shape``, ``out``), unpacked before
the parallel loop: numba's parallel region cannot take a tuple of arrays from outside it.

The numpy laws (:mod:`swarmfield.laws.apf`, :mod:`~swarmfield.laws.flocking`,
:mod:`~swarmfield.laws.boids`, :mod:`~swarmfield.laws.formation`) are the reference; the tests
hold each compiled law equal to its reference to 1e-12 (``tests/laws/test_compiled_laws.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmfield.laws.potentials import Gaussian, Gradient, NoPotential, Sinusoidal
from swarmfield.registry import POTENTIALS
from swarmfield.sensing.k_nearest import offer

__all__ = [
    "LAW_PARAMS",
    "law_params",
    "family_code",
    "agent_law",
    "saturated",
    "nearest_obstacle",
    "neighbourhood_law",
    "tracked_neighbourhood_law",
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

#: The compiled laws' parameters, one record (:func:`law_params`); each law reads its own fields.
LAW_PARAMS = np.dtype(
    [
        ("law", np.int64),  # APF ... FORMATION
        ("k", np.float64),  # navigation gain, 1/s
        # the potential laws (gradient_apf, and formation's base): family codes (family_code), gains, exponents
        ("family", np.int64),
        ("k_r", np.float64),
        ("p", np.int64),
        ("obstacle_family", np.int64),
        ("k_o", np.float64),
        ("s", np.int64),
        # formation: shape and alignment gains, the spacing's interaction range as a multiple of it
        ("k_p", np.float64),
        ("k_a", np.float64),
        ("spacing_ratio", np.float64),
        # olfati_saber (Algorithm 2): spacing d, range r = ratio d, sigma-norm epsilon, phi's a, b,
        # the bump's h, the gradient's and the consensus's gains
        ("d", np.float64),
        ("ratio", np.float64),
        ("epsilon", np.float64),
        ("a", np.float64),
        ("b", np.float64),
        ("h", np.float64),
        ("c1_alpha", np.float64),
        ("c2_alpha", np.float64),
        # reynolds: (weight, radius) of separation, alignment, cohesion
        ("w_separation", np.float64),
        ("r_separation", np.float64),
        ("w_alignment", np.float64),
        ("r_alignment", np.float64),
        ("w_cohesion", np.float64),
        ("r_cohesion", np.float64),
    ],
    align=True,
)


def law_params(law: int = 0, **fields) -> np.ndarray:
    """A 1-element :data:`LAW_PARAMS` array: the law's code and the fields it reads (others 0)."""
    rec = np.zeros(1, dtype=LAW_PARAMS)
    rec["law"] = law
    for name, value in fields.items():
        rec[name] = value  # an unknown name raises ValueError: no field is silently dropped
    return rec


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
def family_slope(code, D, p):  # pragma: no cover - compiled
    """dV/dD of the built-in family ``code``: :func:`family`'s arithmetic without V, which a force
    does not need."""
    if code == 0:
        return 0.0
    if p == 1:
        Dpm1 = 1.0
        Dp = D
    else:
        Dpm1 = ipow(D, p - 1)
        Dp = Dpm1 * D
    if code == 1:
        if D == 0.0:
            return -math.inf
        return -p / (Dp * D)
    if code == 2:
        # exp underflows to exactly 0 below -745.2: skipping the call there gives the same zero
        ex = 0.0 if Dp > 746.0 else math.exp(-Dp)
        return -p * Dpm1 * ex
    Dp1 = 1.0 + Dp
    arg = 0.5 * math.pi / Dp1
    return -(0.5 * math.pi) * p * Dpm1 / (Dp1 * Dp1) * math.cos(arg)


@njit(cache=True, inline="always")
def _slope(code, p, r0, r1, r2, clearance):  # pragma: no cover - compiled
    """V'(D) 4 q for D = q^2, q = |r|^2 - clearance^2 (the gradient of V along r, divided by r);
    on a singular family's sphere -inf * 0 is taken as a huge outward slope (laws.apf)."""
    q = (r0 * r0 + r1 * r1 + r2 * r2) - clearance * clearance
    dV = family_slope(code, q * q, p)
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
def potential_pair(pr, r0, r1, r2, ci):  # pragma: no cover - compiled
    """The repulsive potential's term of one neighbour at offset r = x_i - x_j (gradient_apf and
    formation's base): slope(r) r, with zero gain none."""
    if pr.k_r == 0.0:
        return 0.0, 0.0, 0.0
    s = _slope(pr.family, pr.p, r0, r1, r2, ci)
    return s * r0, s * r1, s * r2


@njit(cache=True, inline="always")
def olfati_saber_pair(pr, r_a, d_a, r, w):  # pragma: no cover - compiled
    """Algorithm 2's terms of one neighbour at offset r, relative velocity w: the gradient term
    phi_a n_ij and the consensus term a_ij (-w), zero beyond the range. r_a and d_a: the sigma-norms
    of the range and of d (the agent's, computed once)."""
    r0, r1, r2 = r
    w0, w1, w2 = w
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    eps = pr.epsilon
    rr = pr.ratio * pr.d
    if not d2 < rr * rr:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    z = (math.sqrt(1.0 + eps * d2) - 1.0) / eps
    rho = _bump(z / r_a, pr.h)
    phi_a = rho * _phi(z - d_a, pr.a, pr.b)
    root = math.sqrt(1.0 + eps * d2)
    return phi_a * (-r0 / root), phi_a * (-r1 / root), phi_a * (-r2 / root), rho * -w0, rho * -w1, rho * -w2


@njit(cache=True, inline="always")
def sigma_norms(pr):  # pragma: no cover - compiled
    """(r_a, d_a): Algorithm 2's sigma-norms of its range r = ratio d and of d."""
    eps = pr.epsilon
    r = pr.ratio * pr.d
    return (math.sqrt(1.0 + eps * (r * r)) - 1.0) / eps, (math.sqrt(1.0 + eps * (pr.d * pr.d)) - 1.0) / eps


@njit(cache=True, inline="always")
def reynolds_pair(pr, r0, r1, r2, w):  # pragma: no cover - compiled
    """Reynolds's terms of one neighbour: separation p/|p|^2, alignment -w (and whether counted),
    cohesion -p (and whether counted), each within its radius."""
    w0, w1, w2 = w
    a0 = a1 = a2 = c0 = c1 = c2 = e0 = e1 = e2 = 0.0
    n1 = n2 = 0.0
    d2 = r0 * r0 + r1 * r1 + r2 * r2
    rs, ra, rc = pr.r_separation, pr.r_alignment, pr.r_cohesion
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
def formation_shape_pair(pr, r0, r1, r2, slot_i, slot_j, spacing):  # pragma: no cover - compiled
    """The formation's shape error of one neighbour: under slots r - (r_i - r_j); under a spacing d,
    (|r| - d) r/|r| within ``spacing_ratio`` d (then counted); else zero. Returns (e0, e1, e2, counted)."""
    si0, si1, si2 = slot_i
    if math.isfinite(si0):  # a slot shape
        sj0, sj1, sj2 = slot_j
        return r0 - (si0 - sj0), r1 - (si1 - sj1), r2 - (si2 - sj2), 0.0
    if math.isfinite(spacing):
        dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if dist <= pr.spacing_ratio * spacing and dist > 0.0:
            pull = dist - spacing
            return pull * (r0 / dist), pull * (r1 / dist), pull * (r2 / dist), 1.0
    return 0.0, 0.0, 0.0, 0.0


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
def obstacle_force(pr, xi, obst, bi):  # pragma: no cover - compiled
    """Sum over the point obstacles of the obstacle potential's slope(r) r (zero gain: none)."""
    xi0, xi1, xi2 = xi
    O0 = O1 = O2 = 0.0
    if pr.k_o != 0.0:
        for o in range(obst.shape[0]):
            r0 = xi0 - obst[o, 0]
            r1 = xi1 - obst[o, 1]
            r2 = xi2 - obst[o, 2]
            sl = _slope(pr.obstacle_family, pr.s, r0, r1, r2, bi)
            O0 += sl * r0
            O1 += sl * r1
            O2 += sl * r2
    return O0, O1, O2


@njit(cache=True, inline="always")
def potential_law(pr, x, v, nbrs, at, own, obst, slot):  # pragma: no cover - compiled
    """gradient_apf's command of one agent (formation with ``pr.law == FORMATION``): see :func:`agent_law`."""
    index, kcap = nbrs
    s, i, p = at
    vt0, vt1, vt2, ci, bi, spacing = own
    xi0, xi1, xi2 = x[s, i, 0], x[s, i, 1], x[s, i, 2]
    vi0, vi1, vi2 = v[s, i, 0], v[s, i, 1], v[s, i, 2]
    formation = pr.law == FORMATION
    slot_i = (slot[p, i, 0], slot[p, i, 1], slot[p, i, 2])
    slots = math.isfinite(slot_i[0])
    A0 = A1 = A2 = C0 = C1 = C2 = E0 = E1 = E2 = 0.0
    n0 = n2 = 0.0
    for kk in range(kcap):
        j = index[s, i, kk]
        if j < 0:
            continue
        r0, r1, r2 = xi0 - x[s, j, 0], xi1 - x[s, j, 1], xi2 - x[s, j, 2]
        a0, a1, a2 = potential_pair(pr, r0, r1, r2, ci)
        A0 += a0
        A1 += a1
        A2 += a2
        if formation:
            C0 += vi0 - v[s, j, 0]
            C1 += vi1 - v[s, j, 1]
            C2 += vi2 - v[s, j, 2]
            slot_j = (slot[p, j, 0], slot[p, j, 1], slot[p, j, 2]) if slots else slot_i
            e0, e1, e2, counted = formation_shape_pair(pr, r0, r1, r2, slot_i, slot_j, spacing)
            E0 += e0
            E1 += e1
            E2 += e2
            n2 += counted
        n0 += 1.0
    O0, O1, O2 = obstacle_force(pr, (xi0, xi1, xi2), obst, bi)
    k = pr.k
    u0 = -k * (vi0 - vt0) + -pr.k_r * A0
    u1 = -k * (vi1 - vt1) + -pr.k_r * A1
    u2 = -k * (vi2 - vt2) + -pr.k_r * A2
    if obst.shape[0]:
        u0 = u0 + -pr.k_o * O0
        u1 = u1 + -pr.k_o * O1
        u2 = u2 + -pr.k_o * O2
    if formation:
        count = max(n0, 1.0)
        k_p, k_a = pr.k_p, pr.k_a
        align0, align1, align2 = -k_a * C0 / count, -k_a * C1 / count, -k_a * C2 / count
        near = count if slots else max(n2, 1.0)
        sh0, sh1, sh2 = -k_p * E0 / near, -k_p * E1 / near, -k_p * E2 / near
        u0 = u0 + align0 + sh0
        u1 = u1 + align1 + sh1
        u2 = u2 + align2 + sh2
    return u0, u1, u2


@njit(cache=True, inline="always")
def olfati_saber_law(pr, x, v, nbrs, at, own):  # pragma: no cover - compiled
    """Algorithm 2's command of one agent: see :func:`agent_law`."""
    index, kcap = nbrs
    s, i, _ = at
    vt0, vt1, vt2 = own[0], own[1], own[2]
    xi0, xi1, xi2 = x[s, i, 0], x[s, i, 1], x[s, i, 2]
    vi0, vi1, vi2 = v[s, i, 0], v[s, i, 1], v[s, i, 2]
    r_a, d_a = sigma_norms(pr)
    A0 = A1 = A2 = C0 = C1 = C2 = 0.0
    for kk in range(kcap):
        j = index[s, i, kk]
        if j < 0:
            continue
        r = (xi0 - x[s, j, 0], xi1 - x[s, j, 1], xi2 - x[s, j, 2])
        w = (vi0 - v[s, j, 0], vi1 - v[s, j, 1], vi2 - v[s, j, 2])
        a0, a1, a2, c0, c1, c2 = olfati_saber_pair(pr, r_a, d_a, r, w)
        A0 += a0
        A1 += a1
        A2 += a2
        C0 += c0
        C1 += c1
        C2 += c2
    k, c1a, c2a = pr.k, pr.c1_alpha, pr.c2_alpha
    u0 = c1a * A0 + c2a * C0 + -k * (vi0 - vt0)
    u1 = c1a * A1 + c2a * C1 + -k * (vi1 - vt1)
    u2 = c1a * A2 + c2a * C2 + -k * (vi2 - vt2)
    return u0, u1, u2


@njit(cache=True, inline="always")
def reynolds_law(pr, x, v, nbrs, at, own):  # pragma: no cover - compiled
    """Reynolds's command of one agent: see :func:`agent_law`."""
    index, kcap = nbrs
    s, i, _ = at
    vt0, vt1, vt2 = own[0], own[1], own[2]
    xi0, xi1, xi2 = x[s, i, 0], x[s, i, 1], x[s, i, 2]
    vi0, vi1, vi2 = v[s, i, 0], v[s, i, 1], v[s, i, 2]
    A0 = A1 = A2 = C0 = C1 = C2 = E0 = E1 = E2 = 0.0
    n1 = n2 = 0.0
    for kk in range(kcap):
        j = index[s, i, kk]
        if j < 0:
            continue
        w = (vi0 - v[s, j, 0], vi1 - v[s, j, 1], vi2 - v[s, j, 2])
        t = reynolds_pair(pr, xi0 - x[s, j, 0], xi1 - x[s, j, 1], xi2 - x[s, j, 2], w)
        A0 += t[0]
        A1 += t[1]
        A2 += t[2]
        C0 += t[3]
        C1 += t[4]
        C2 += t[5]
        E0 += t[6]
        E1 += t[7]
        E2 += t[8]
        n1 += t[9]
        n2 += t[10]
    k, ws, wa, wc = pr.k, pr.w_separation, pr.w_alignment, pr.w_cohesion
    u0 = ws * A0 + -k * (vi0 - vt0) + wa * (C0 / max(n1, 1.0)) + wc * (E0 / max(n2, 1.0))
    u1 = ws * A1 + -k * (vi1 - vt1) + wa * (C1 / max(n1, 1.0)) + wc * (E1 / max(n2, 1.0))
    u2 = ws * A2 + -k * (vi2 - vt2) + wa * (C2 / max(n1, 1.0)) + wc * (E2 / max(n2, 1.0))
    return u0, u1, u2


@njit(cache=True, inline="always")
def agent_law(law, x, v, nbrs, at, own, obst, slot):  # pragma: no cover - compiled
    """One agent's desired u_i/m_i and nearest obstacle.

    ``law``: a :data:`LAW_PARAMS` array; agent ``at`` = (s, i, p) is agent i of swarm s of the state
    ``x``, ``v`` (S, N, 3), p its swarm's row of ``slot``; ``nbrs`` = (index, kcap): its first kcap
    neighbours index[s, i]; ``own`` = (v*_0, v*_1, v*_2, c_i, b_i, spacing of its swarm); point
    obstacles ``obst`` (M, 3), slots ``slot`` (P, N, 3) (NaN: none). Returns (u0, u1, u2, obstacle
    index). Inlined where it is called: the law kernel below and the batch loop of
    :mod:`swarmfield.engine.batch_kernels` run the same arithmetic, bit for bit. One branch per
    agent on the law, then that law's loop over its neighbours.
    """
    pr = law[0]
    s, i, _ = at
    ob_i = nearest_obstacle(x[s, i, 0], x[s, i, 1], x[s, i, 2], obst)
    if pr.law == OLFATI_SABER:
        u0, u1, u2 = olfati_saber_law(pr, x, v, nbrs, at, own)
    elif pr.law == REYNOLDS:
        u0, u1, u2 = reynolds_law(pr, x, v, nbrs, at, own)
    else:  # APF or FORMATION
        u0, u1, u2 = potential_law(pr, x, v, nbrs, at, own, obst, slot)
    return u0, u1, u2, ob_i


@njit(cache=True, inline="always")
def saturated(u0, u1, u2, lim, component):  # pragma: no cover - compiled
    """(a0, a1, a2, active): :func:`~swarmfield.safety.saturation.saturate_norm` (or, with
    ``component``, :func:`~swarmfield.safety.saturation.saturate_component`) of one command."""
    if component:
        a0 = lim if u0 > lim else (-lim if u0 < -lim else u0)
        a1 = lim if u1 > lim else (-lim if u1 < -lim else u1)
        a2 = lim if u2 > lim else (-lim if u2 < -lim else u2)
        return a0, a1, a2, (abs(u0) > lim) | (abs(u1) > lim) | (abs(u2) > lim)
    norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if not norm > lim:
        return u0, u1, u2, False
    if math.isinf(norm):  # |u|^2 overflowed or u is infinite: its direction (saturation.direction)
        if math.isinf(u0) or math.isinf(u1) or math.isinf(u2):
            u0 = math.copysign(1.0, u0) if math.isinf(u0) else 0.0
            u1 = math.copysign(1.0, u1) if math.isinf(u1) else 0.0
            u2 = math.copysign(1.0, u2) if math.isinf(u2) else 0.0
        big = max(abs(u0), abs(u1), abs(u2))
        w0, w1, w2 = u0 / big, u1 / big, u2 / big
        nw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        return w0 / nw * lim, w1 / nw * lim, w2 / nw * lim, True
    sc = lim / norm
    return u0 * sc, u1 * sc, u2 * sc, True


@njit(cache=True, parallel=True)
def neighbourhood_law(law, swarm, index, shape, out):  # pragma: no cover - compiled
    """Desired u_i/m_i (B, N, 3) into ``out[0]`` and the nearest obstacle (B, N) into ``out[1]`` (-1: none).

    The saturation stays numpy's (:func:`~swarmfield.safety.saturation.saturate_norm`): its norm sums
    the squares in einsum's order, which a scalar sum here would not match bit for bit.

    Parameters
    ----------
    law : a :data:`LAW_PARAMS` array (the law's ``compiled()``).
    swarm : (x, v, vt, c, b, obst): x, v (B, N, 3); vt (B, 1, 3) or (B, N, 3) v*; c, b (B, N)
        security distance and obstacle clearance; obst (M, 3) point obstacles.
    index : (B, N, K) sensed neighbours.
    shape : (slot, spacing): (B, N, 3) formation slots (NaN under a spacing, or no formation), (B,) (NaN: none).
    """
    x, v, vt, c, b, obst = swarm
    slot, spacing = shape
    u, oidx = out
    B, N, K = index.shape
    per_agent_target = vt.shape[1] > 1
    for m in prange(B * N):
        bb = m // N
        i = m % N
        row = i if per_agent_target else 0
        own = (vt[bb, row, 0], vt[bb, row, 1], vt[bb, row, 2], c[bb, i], b[bb, i], spacing[bb])
        u0, u1, u2, ob_i = agent_law(law, x, v, (index, K), (bb, i, bb), own, obst, slot)
        oidx[bb, i] = ob_i
        u[bb, i, 0] = u0
        u[bb, i, 1] = u1
        u[bb, i, 2] = u2


@njit(cache=True, parallel=True)
def tracked_neighbourhood_law(law, swarm, tracked, shape, out):  # pragma: no cover - compiled
    """:func:`neighbourhood_law` of one swarm (B = 1) with each agent's K nearest found in the same
    pass among its candidates of a :class:`~swarmfield.sensing.k_nearest.KNearestTracker`, written into
    ``index`` (1, N, K) as the tracker's own query writes them (the same answer, bit for bit).

    ``tracked`` = (offsets, lst, rank, R2, x_b, u_ref, index, moved): the candidate lists (CSR), the
    tie-break rank, the squared range, the positions at the build and a common translation u_ref; per
    chunk c of agents ``moved[c]`` gets (max_i |x_i - x_b,i - u_ref|, the sum of x_i - x_b,i): the
    caller keeps the answer only if that largest move is within the tracker's bound (any common
    translation serves, :class:`~swarmfield.sensing.k_nearest.KNearestTracker`), else it builds again.
    """
    x, v, vt, c, b, obst = swarm
    offsets, lst, rank, R2, x_b, u_ref, index, moved = tracked
    slot, spacing = shape
    u, oidx = out
    N, K = index.shape[1], index.shape[2]
    best = index[0]
    per_agent_target = vt.shape[1] > 1
    chunks = moved.shape[0]
    for ch in prange(chunks):
        dist, near = np.empty((1, K)), np.empty((1, K), dtype=np.int64)
        largest = s0 = s1 = s2 = 0.0
        for i in range(ch * N // chunks, (ch + 1) * N // chunks):
            xi0, xi1, xi2 = x[0, i, 0], x[0, i, 1], x[0, i, 2]
            d0, d1, d2 = xi0 - x_b[i, 0], xi1 - x_b[i, 1], xi2 - x_b[i, 2]
            s0 += d0
            s1 += d1
            s2 += d2
            e0, e1, e2 = d0 - u_ref[0], d1 - u_ref[1], d2 - u_ref[2]
            largest = max(largest, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2))
            for q in range(K):
                dist[0, q] = math.inf
                near[0, q] = -1
            for m in range(offsets[i], offsets[i + 1]):
                j = lst[m]
                r0 = xi0 - x[0, j, 0]
                r1 = xi1 - x[0, j, 1]
                r2 = xi2 - x[0, j, 2]
                offer(r0 * r0 + r1 * r1 + r2 * r2, j, rank, dist, near, 0, K)
            for q in range(K):
                best[i, q] = -1 if dist[0, q] > R2 else near[0, q]
            row = i if per_agent_target else 0
            own = (vt[0, row, 0], vt[0, row, 1], vt[0, row, 2], c[0, i], b[0, i], spacing[0])
            u0, u1, u2, ob_i = agent_law(law, x, v, (index, K), (0, i, 0), own, obst, slot)
            oidx[0, i] = ob_i
            u[0, i, 0] = u0
            u[0, i, 1] = u1
            u[0, i, 2] = u2
        moved[ch, 0] = largest
        moved[ch, 1] = s0
        moved[ch, 2] = s1
        moved[ch, 3] = s2

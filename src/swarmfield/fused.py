"""A fused, compiled evaluation of the thesis's closed loop (numba).

Same mathematics as the reference path (:class:`~swarmfield.simulate.ClosedLoop`
with :class:`~swarmfield.law.ThesisLaw` and brute-force search), in one
loop per agent: nearest neighbour by all pairs (ties to the lowest index),
nearest obstacle, Eq. 2.46 with the exact chain rule, then Eq. 2.40. It
supports the built-in potential families only; a user-registered family
runs on the reference path. It agrees with the reference to rounding
(held to 1e-12 relative by ``tests/test_fused.py``), not bit for bit.

Select it with ``controller.engine: fused``; ``auto`` (the default) picks
it whenever it applies.
"""

from __future__ import annotations

import math

import numpy as np

from .law import SINGULAR_GAIN, LawOutput
from .potentials import Gaussian, Gradient, NoPotential, POTENTIALS, Sinusoidal

try:  # numba is a dependency, but the reference path must not need it.
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "family_code", "FusedThesisLoop"]

_CODES = {"none": (0, NoPotential), "gradient": (1, Gradient), "gaussian": (2, Gaussian), "sinusoidal": (3, Sinusoidal)}


def family_code(family) -> int | None:
    """Kernel code of a built-in family, or None for any other (user) family."""
    entry = _CODES.get(getattr(family, "name", ""))
    if entry is None or type(family) is not entry[1] or POTENTIALS.get(family.name) is not family:
        return None
    return entry[0]


if HAVE_NUMBA:

    @njit(cache=True, inline="always")
    def _family(code, D, p):
        if code == 0:
            return 0.0, 0.0
        if code == 1:
            if D == 0.0:
                return math.inf, -math.inf
            return 1.0 / D**p, -p / D ** (p + 1)
        if code == 2:
            ex = math.exp(-(D**p))
            return ex, -p * D ** (p - 1) * ex
        Dp1 = 1.0 + D**p
        arg = 0.5 * math.pi / Dp1
        return math.sin(arg), -(0.5 * math.pi) * p * D ** (p - 1) / Dp1**2 * math.cos(arg)

    @njit(cache=True)
    def _closed_loop(x, v, vt, c, b, bound, obst, rep, k_r, p, ob, k_o, s, k,
                     a, active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo):  # fmt: skip
        B, N, _ = x.shape
        M = obst.shape[0]
        for bb in range(B):
            for i in range(N):
                xi0, xi1, xi2 = x[bb, i, 0], x[bb, i, 1], x[bb, i, 2]
                vi0, vi1, vi2 = v[bb, i, 0], v[bb, i, 1], v[bb, i, 2]
                # nearest neighbour, strict < keeps the lowest index on ties
                best = math.inf
                jb = -1
                for j in range(N):
                    if j == i:
                        continue
                    r0 = xi0 - x[bb, j, 0]
                    r1 = xi1 - x[bb, j, 1]
                    r2 = xi2 - x[bb, j, 2]
                    d2 = r0 * r0 + r1 * r1 + r2 * r2
                    if d2 < best:
                        best = d2
                        jb = j
                nbr[bb, i] = jb
                vr = 0.0
                dvr = 0.0
                if jb >= 0:
                    r0 = xi0 - x[bb, jb, 0]
                    r1 = xi1 - x[bb, jb, 1]
                    r2 = xi2 - x[bb, jb, 2]
                    q = (r0 * r0 + r1 * r1 + r2 * r2) - c[bb, i] ** 2
                    D = q * q
                    dD = 4.0 * q * (r0 * (vi0 - v[bb, jb, 0]) + r1 * (vi1 - v[bb, jb, 1]) + r2 * (vi2 - v[bb, jb, 2]))
                    vr, dvdD = _family(rep, D, p)
                    dvr = dvdD * dD
                best = math.inf
                ob_i = -1
                for o in range(M):
                    r0 = xi0 - obst[o, 0]
                    r1 = xi1 - obst[o, 1]
                    r2 = xi2 - obst[o, 2]
                    d2 = r0 * r0 + r1 * r1 + r2 * r2
                    if d2 < best:
                        best = d2
                        ob_i = o
                oidx[bb, i] = ob_i
                vo = 0.0
                dvo = 0.0
                if ob_i >= 0:
                    r0 = xi0 - obst[ob_i, 0]
                    r1 = xi1 - obst[ob_i, 1]
                    r2 = xi2 - obst[ob_i, 2]
                    q = (r0 * r0 + r1 * r1 + r2 * r2) - b[bb, i] ** 2
                    D = q * q
                    dD = 4.0 * q * (r0 * vi0 + r1 * vi1 + r2 * vi2)
                    vo, dvdD = _family(ob, D, s)
                    dvo = dvdD * dD
                shape = 1.0 + k_r * vr + k_o * vo
                gain = (2.0 * k + k_r * dvr + k_o * dvo) / (2.0 * shape)
                if math.isnan(gain) or gain == math.inf:
                    gain = SINGULAR_GAIN
                elif gain == -math.inf:
                    gain = -SINGULAR_GAIN
                e0 = vi0 - vt[bb, 0]
                e1 = vi1 - vt[bb, 1]
                e2 = vi2 - vt[bb, 2]
                u0 = -gain * e0
                u1 = -gain * e1
                u2 = -gain * e2
                desired[bb, i, 0] = u0
                desired[bb, i, 1] = u1
                desired[bb, i, 2] = u2
                norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
                lim = bound[bb, i]
                if norm > lim:
                    sc = lim / norm
                    active[bb, i] = True
                else:
                    sc = 1.0
                    active[bb, i] = False
                a[bb, i, 0] = u0 * sc
                a[bb, i, 1] = u1 * sc
                a[bb, i, 2] = u2 * sc
                V[bb, i] = 0.5 * (e0 * e0 + e1 * e1 + e2 * e2) * shape
                Vr[bb, i] = vr
                Vo[bb, i] = vo
                dVr[bb, i] = dvr
                dVo[bb, i] = dvo


if HAVE_NUMBA:

    @njit(cache=True)
    def _rk_step(x, v, vt, c, b, bound, obst, rep, k_r, p, ob, k_o, s, k, A, bw, dt, a0):  # pragma: no cover
        """One explicit Runge-Kutta step of the closed loop, law re-evaluated at every stage."""
        B, N, _ = x.shape
        S = bw.shape[0]
        kx = np.empty((S, B, N, 3))
        kv = np.empty((S, B, N, 3))
        kx[0] = v
        kv[0] = a0
        active = np.empty((B, N), dtype=np.bool_)
        nbr = np.empty((B, N), dtype=np.int64)
        oidx = np.empty((B, N), dtype=np.int64)
        desired = np.empty((B, N, 3))
        V = np.empty((B, N))
        Vr = np.empty((B, N))
        Vo = np.empty((B, N))
        dVr = np.empty((B, N))
        dVo = np.empty((B, N))
        xs = np.empty((B, N, 3))
        vs = np.empty((B, N, 3))
        for st in range(1, S):
            xs[:] = x
            vs[:] = v
            for j in range(st):
                w = dt * A[st, j]
                if w != 0.0:
                    xs += w * kx[j]
                    vs += w * kv[j]
            kx[st] = vs
            _closed_loop(xs, vs, vt, c, b, bound, obst, rep, k_r, p, ob, k_o, s, k,
                         kv[st], active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo)  # fmt: skip
        x_out = x.copy()
        v_out = v.copy()
        for j in range(S):
            w = dt * bw[j]
            if w != 0.0:
                x_out += w * kx[j]
                v_out += w * kv[j]
        return x_out, v_out


class FusedThesisLoop:
    """Drop-in for :class:`~swarmfield.simulate.ClosedLoop` (thesis law, brute force).

    Parameters
    ----------
    law : ThesisLaw with built-in families.
    security_distance, obstacle_clearance, max_acceleration : (B, N)
    obstacles : (M, 3)
    """

    def __init__(self, law, security_distance, obstacle_clearance, max_acceleration, obstacles):
        self.law = law
        self.codes = (family_code(law.repulsive), family_code(law.obstacle))
        if None in self.codes or not HAVE_NUMBA:
            raise ValueError("the fused engine needs numba and built-in potential families")
        self.c = np.ascontiguousarray(security_distance, dtype=np.float64)
        self.b = np.ascontiguousarray(obstacle_clearance, dtype=np.float64)
        self.bound = np.ascontiguousarray(max_acceleration, dtype=np.float64)
        self.obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 3)

    def evaluate(self, x, v, v_target):
        """Same contract as :meth:`ClosedLoop.evaluate`."""
        from .simulator import Evaluation

        x = np.ascontiguousarray(x)
        v = np.ascontiguousarray(v)
        B, N, _ = x.shape
        vt = np.ascontiguousarray(np.broadcast_to(v_target, (B, 1, 3))[:, 0, :])
        a = np.empty((B, N, 3))
        desired = np.empty((B, N, 3))
        active = np.empty((B, N), dtype=np.bool_)
        nbr = np.empty((B, N), dtype=np.int64)
        oidx = np.empty((B, N), dtype=np.int64)
        V, Vr, Vo, dVr, dVo = (np.empty((B, N)) for _ in range(5))
        law = self.law
        _closed_loop(x, v, vt, self.c, self.b, self.bound, self.obstacles,
                     self.codes[0], float(law.k_r), int(law.p), self.codes[1], float(law.k_o), int(law.s),
                     float(law.k), a, active, nbr, oidx, desired, V, Vr, Vo, dVr, dVo)  # fmt: skip
        out = LawOutput(acceleration=desired, V=V, V_r=Vr, V_o=Vo, dV_r=dVr, dV_o=dVo)
        return Evaluation(a, active, nbr, oidx, out)

    def advance(self, method, t, y, dt, v_target, applied):
        """One step of ``method`` (a Butcher table) from state ``y`` (2, B, N, 3).

        ``applied`` is the acceleration at (t, y), the first stage.
        """
        B = y.shape[1]
        vt = np.ascontiguousarray(np.broadcast_to(v_target, (B, 1, 3))[:, 0, :])
        A = np.array(method.A, dtype=np.float64).reshape(method.stages, method.stages)
        bw = np.array(method.b, dtype=np.float64)
        law = self.law
        x, v = _rk_step(np.ascontiguousarray(y[0]), np.ascontiguousarray(y[1]), vt, self.c, self.b,
                        self.bound, self.obstacles, self.codes[0], float(law.k_r), int(law.p),
                        self.codes[1], float(law.k_o), int(law.s), float(law.k), A, bw, float(dt),
                        np.ascontiguousarray(applied))  # fmt: skip
        return np.stack([x, v])

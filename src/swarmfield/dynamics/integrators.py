"""Fixed-step explicit Runge-Kutta integrators, stored as Butcher tables.

An integrator advances y' = f(t, y) by one step h. Each method is its
Butcher table (A, b, c) as data; :class:`ExplicitRungeKutta` does the work.
Register a new table in :data:`swarmfield.registry.INTEGRATORS`; the scenario key
``integrator`` names it.

The control law is re-evaluated at every stage, so RK4 integrates the
closed loop in continuous time (the control is a function of the state,
not a held sample). For a sampled controller see ``controller.sample_period``
in :mod:`swarmfield.engine.run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["ExplicitRungeKutta", "RK4", "EULER"]

Rhs = Callable[[float, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class ExplicitRungeKutta:
    """An explicit Runge-Kutta method given by its Butcher table.

    Contract for a table: ``A`` is strictly lower triangular (s, s),
    ``b`` (s,) sums to 1, and ``c`` (s,) equals the row sums of ``A``.

    Parameters
    ----------
    name : str
    A, b, c : Butcher table.
    order : int
        Classical order of accuracy (for documentation and tests).
    """

    name: str
    A: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    c: tuple[float, ...]
    order: int

    @property
    def stages(self) -> int:
        return len(self.b)

    def step(self, rhs: Rhs, t: float, y: np.ndarray, h: float, f0: np.ndarray | None = None) -> np.ndarray:
        """Advance ``y`` (any shape, float64) from ``t`` by ``h`` (s).

        ``f0``, if given, is ``rhs(t, y)`` already computed by the caller
        (the simulator evaluates the law at t_n for its diagnostics anyway);
        it must be exactly that value, so the result does not change.
        """
        if self.chained:
            return self._step_chained(rhs, t, y, h, f0)
        return self._step_general(rhs, t, y, h, f0)

    @property
    def chained(self) -> bool:
        """Whether each stage reads only the one before (A has only a subdiagonal: RK4, Euler)."""
        return all(a == 0.0 for i, row in enumerate(self.A) for j, a in enumerate(row) if j != i - 1)

    def _step_chained(self, rhs: Rhs, t: float, y: np.ndarray, h: float, f0: np.ndarray | None) -> np.ndarray:
        """:meth:`_step_general`'s numbers, bit for bit (the same operations in the same order), with
        each stage added into the sum as soon as it is made and then dropped: one stage held at a
        time instead of all of them (an RK4 step's numpy peak halved: 288 to 144 B per agent)."""
        out = y
        k = None
        for i in range(self.stages):
            if i == 0 and f0 is not None:
                k = f0
            else:
                a = self.A[i][i - 1] if i else 0.0
                yi = y + (h * a) * k if a != 0.0 else y
                k = None  # the last stage is in yi and in the sum now: dropped before the next is made
                k = rhs(t + self.c[i] * h, yi)
                del yi
            bi = self.b[i]
            if bi != 0.0:
                if out is y:
                    out = y + (h * bi) * k
                else:
                    out += (h * bi) * k  # out is this step's own array
        return out

    def _step_general(self, rhs: Rhs, t: float, y: np.ndarray, h: float, f0: np.ndarray | None) -> np.ndarray:
        ks: list[np.ndarray] = []
        for i in range(self.stages):
            if i == 0 and f0 is not None:
                ks.append(f0)
                continue
            yi = y
            for j, a in enumerate(self.A[i][:i]):
                if a != 0.0:
                    yi = yi + (h * a) * ks[j]
            ks.append(rhs(t + self.c[i] * h, yi))
        out = y
        for bi, k in zip(self.b, ks):
            if bi != 0.0:
                out = out + (h * bi) * k
        return out


RK4 = ExplicitRungeKutta(
    name="rk4",
    A=((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
    b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
    c=(0.0, 0.5, 0.5, 1.0),
    order=4,
)

EULER = ExplicitRungeKutta(name="euler", A=((0.0,),), b=(1.0,), c=(0.0,), order=1)

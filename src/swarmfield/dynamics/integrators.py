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

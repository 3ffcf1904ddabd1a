"""Repulsive potential families V(D) of the thesis (Sec. 2.3.2, 2.7).

A family is a scalar function of the squared-clearance measure

    D_ij = (|x_i - x_j|^2 - c_i^2)^2            (Eq. 2.18)

(or B_io for obstacles, Eq. 2.47) with an integer exponent p >= 1. The
control law only needs the value V(D) and the derivative dV/dD; the chain
rule to positions and time lives in :mod:`swarmfield.laws.thesis`.

Built-in families
-----------------
``gradient``    V = 1 / D^p                     (Eq. 2.22), dV/dD = -p / D^(p+1)
``gaussian``    V = exp(-D^p)                   (Eq. 2.30), Eq. 2.32
``sinusoidal``  V = sin((pi/2) / (1 + D^p))     (Eq. 2.35), Eq. 2.36
``none``        V = 0                           (no repulsion: Q-guidance, Eq. 2.17)

Adding a family
---------------
Subclass :class:`PotentialFamily` and register an instance under a name in
:data:`swarmfield.registry.POTENTIALS`; the name is then valid in a scenario file::

    import numpy as np
    from swarmfield.laws.potentials import PotentialFamily
    from swarmfield.registry import POTENTIALS

    class InverseLog(PotentialFamily):
        def value(self, D, p):
            return 1.0 / np.log1p(D**p)
        def derivative(self, D, p):
            Dp = D**p
            return -p * D**(p - 1) / ((1 + Dp) * np.log1p(Dp) ** 2)

    POTENTIALS.register("inverse_log", InverseLog())

A family must satisfy the thesis's conditions (Eqs. 2.19-2.21): maximal at
D = 0, decreasing in D, vanishing as D -> infinity. They are not checked.

From the command line, a family in an installed package is found through
the entry-point group ``swarmfield.potentials`` (``name = "module:Class"``
in that package's ``pyproject.toml``), registered under its entry-point name
the first time a name is not found.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "PotentialFamily",
    "Gradient",
    "Gaussian",
    "Sinusoidal",
    "NoPotential",
]


class PotentialFamily:
    """A repulsive potential V(D; p) and its derivative dV/dD.

    Implementers supply :meth:`value` and :meth:`derivative`; both take an
    array ``D`` (dimensionless in the thesis's reading, m^4 in SI) of any
    shape, with ``D >= 0``, and an integer exponent ``p >= 1``, and return an
    array of the same shape. They must be pure and vectorised.
    """

    def value(self, D: np.ndarray, p: int) -> np.ndarray:
        """V(D; p), shape of ``D``."""
        raise NotImplementedError

    def derivative(self, D: np.ndarray, p: int) -> np.ndarray:
        """dV/dD at ``D``, shape of ``D``."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<potential {type(self).__name__}>"


class Gradient(PotentialFamily):
    """V = D^-p (Eq. 2.22). Unbounded at D = 0: the control grows without limit."""

    def value(self, D, p):
        with np.errstate(divide="ignore"):
            return 1.0 / D**p

    def derivative(self, D, p):
        with np.errstate(divide="ignore"):
            return -p / D ** (p + 1)


class Gaussian(PotentialFamily):
    """V = exp(-D^p) (Eq. 2.30, after Gazi and Passino); dV/dD of Eq. 2.32."""

    def value(self, D, p):
        return np.exp(-(D**p))

    def derivative(self, D, p):
        return -p * D ** (p - 1) * np.exp(-(D**p))


class Sinusoidal(PotentialFamily):
    """V = sin((pi/2)/(1 + D^p)) (Eq. 2.35); dV/dD of Eq. 2.36."""

    def value(self, D, p):
        return np.sin(0.5 * np.pi / (1.0 + D**p))

    def derivative(self, D, p):
        Dp1 = 1.0 + D**p
        return -(0.5 * np.pi) * p * D ** (p - 1) / Dp1**2 * np.cos(0.5 * np.pi / Dp1)


class NoPotential(PotentialFamily):
    """V = 0: no repulsion. With it the law is Battin's Q-guidance (Eq. 2.17)."""

    def value(self, D, p):
        return np.zeros_like(D)

    def derivative(self, D, p):
        return np.zeros_like(D)

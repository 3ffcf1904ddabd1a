"""The contract every control law meets, and what a law sees and returns.

A law is a class registered in :data:`swarmfield.registry.LAWS` under the name a
scenario's ``controller.law`` gives. Its contract, for implementers:

1. ``Params``: the pydantic model (a :class:`~swarmfield.config.types.StrictModel`)
   of ``controller.params``, or None for a law that takes none. The scenario's
   checks validate ``controller.params`` with it, naming the field in errors.
2. ``senses``: ``"nearest"`` (the thesis's view: called with an :class:`Observation`
   of the nearest neighbour and obstacle, it returns a :class:`LawOutput`) or
   ``"neighbourhood"`` (called with a :class:`~swarmfield.sensing.neighbourhood.Neighbourhood`
   of the k nearest, it returns the desired accelerations, (B, N, 3)).
3. ``check(scn)``: the law's own checks of a scenario beyond ``Params`` (raise
   :class:`~swarmfield.errors.ScenarioError`); the default checks nothing.
4. ``from_scenario(scn, params)``: the law with its gains fixed, from the
   scenario and the validated ``params`` (None when the scenario gives none).
   A law holds no state: what changes during a run arrives with each call.
5. ``compiled()`` (optional): the parameters of its compiled form in
   :mod:`swarmfield.laws.kernels`, a :data:`~swarmfield.laws.kernels.LAW_PARAMS` record
   (:func:`~swarmfield.laws.kernels.law_params`, its ``law`` field the code), or None (the
   default) to run the numpy law.
6. ``holds_command(params)`` (optional): True for a law solved once per step whose command is held
   through the step (a velocity-level method such as ORCA), False (the default) for a loop closed
   at every integrator stage.
6b. ``direct(x, v, v_target, c, b, k, radius) -> (u, index)`` (optional, a method): the law's own
   evaluation from the state alone, its k nearest within ``radius`` found by itself (``orca``: the
   cell list at any N), which the engine takes where nothing else needs the neighbourhood's arrays
   (no imperfect sensing, faults, shaped obstacles, jams, formation or filter); it must give what
   the law gives on the loop's neighbourhood, and :func:`~swarmfield.testing.check_law` holds it to
   that. None (the default): the loop's search and the law's call.

What a law is, declared instead of named (the engine, the metrics and every study read these,
never the law's name; :func:`swarmfield.testing.check_law` runs a law through the contract):

7. ``potentials``: the law reads ``controller.repulsive`` and ``controller.obstacle`` (potential
   families); ``compare`` and ``degrade`` then take ``name:<family>``. ``default_potential``: the
   family a bare name selects, or None where a family must be named (``thesis``).
8. ``has_lyapunov``: the law has the thesis's V_i (Eq. 2.44) and Eq. 2.15 applies on the plant it
   was derived for (the ``lyapunov_nonincreasing`` metric and the potential figure).
9. ``fused``: the law runs on the compiled nearest-neighbour path (:mod:`swarmfield.engine.fused`);
   only :class:`~swarmfield.laws.thesis.ThesisLaw` has one. Counted on the class that declares it
   (a subclass with its own equation runs on the numpy path until it declares its own).
10. ``needs_formation``: the law holds a shape, which the first target entry's ``formation`` gives.
11. ``dims``: the dimensions it supports (2: every position, velocity and target in z = 0).
12. ``unavailable()``: why the law cannot run here (an optional dependency missing), or None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

__all__ = ["Law", "Observation", "LawOutput", "runs_fused"]


class Law:
    """Base of the law classes (see the module docstring for the contract)."""

    Params: ClassVar[Any] = None
    senses: ClassVar[str] = "neighbourhood"
    potentials: ClassVar[bool] = False
    default_potential: ClassVar[str | None] = None
    has_lyapunov: ClassVar[bool] = False
    fused: ClassVar[bool] = False
    needs_formation: ClassVar[bool] = False
    dims: ClassVar[tuple[int, ...]] = (2, 3)
    direct: ClassVar[Any] = None  # or a method (the module docstring, 6b)

    @classmethod
    def unavailable(cls) -> str | None:
        """Why the law cannot run in this environment (say, an optional package missing), or None."""
        return None

    @classmethod
    def check(cls, scn) -> None:
        """Raise :class:`~swarmfield.errors.ScenarioError` where ``scn`` does not suit the law."""

    @classmethod
    def from_scenario(cls, scn, params) -> Law:
        """The law for ``scn`` with gains fixed; ``params``: a validated ``Params`` or None."""
        raise NotImplementedError(f"{cls.__name__} does not say how it is built from a scenario")

    @classmethod
    def holds_command(cls, params) -> bool:
        """Whether the command is computed once per step and held through it (see the module doc)."""
        return False

    def compiled(self) -> np.ndarray | None:
        """The law's compiled form (:mod:`swarmfield.laws.kernels`): its parameters as a
        :data:`~swarmfield.laws.kernels.LAW_PARAMS` record, or None where it has none (this
        default) or cannot (a user's potential family)."""
        return None


def runs_fused(law) -> bool:
    """Whether ``law`` (a class or an instance) runs on the fused path: ``fused`` declared by its own class."""
    cls = law if isinstance(law, type) else type(law)
    return bool(vars(cls).get("fused", False))


@dataclass(frozen=True)
class Observation:
    """What each agent knows at one instant. All arrays are float64.

    Attributes
    ----------
    x, v : (B, N, 3)
        Own position (m) and velocity (m/s).
    v_target : (B, 1, 3) or (B, N, 3)
        Target velocity v* (m/s).
    x_j, v_j : (B, N, 3)
        Position and velocity of the nearest neighbour; arbitrary where
        ``has_j`` is false.
    has_j : (B, N) bool
        Whether the agent has a neighbour.
    c : (B, N) or broadcastable
        Own security distance c_i (m).
    x_o : (B, N, 3)
        Position of the nearest obstacle (obstacles are static).
    has_o : (B, N) bool
    b : (B, N) or broadcastable
        Own obstacle clearance b_i (m).
    """

    x: np.ndarray
    v: np.ndarray
    v_target: np.ndarray
    x_j: np.ndarray
    v_j: np.ndarray
    has_j: np.ndarray
    c: np.ndarray
    x_o: np.ndarray
    has_o: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class LawOutput:
    """A law's desired acceleration and its diagnostics.

    Attributes
    ----------
    acceleration : (B, N, 3)
        Desired (unsaturated) u_i/m_i, m/s^2.
    V : (B, N)
        The agent's Lyapunov function V_i (Eq. 2.44), m^2/s^2.
    V_r, V_o : (B, N)
        Repulsive and obstacle potentials (dimensionless).
    dV_r, dV_o : (B, N)
        Their time derivatives along the motion, 1/s.
    """

    acceleration: np.ndarray
    V: np.ndarray
    V_r: np.ndarray
    V_o: np.ndarray
    dV_r: np.ndarray
    dV_o: np.ndarray

"""The closed-loop contract, the values a step is given, and the numpy reference loop.

One evaluation of the closed loop, for every agent of every swarm at once
(design.md, "shape of one step"):

1. ``neighbour = search.nearest(x)``, ``obstacle = nearest_point(x, obstacles)``
2. ``out = law(Observation(...))``            desired u_i/m_i, V_i, ...
3. ``a, active = saturate(out.acceleration, u_max/m)``   (Eq. 2.40)

and one step, ``y = integrator.step(rhs, t, y, dt)``, all agents together.

A loop holds only what is fixed for the run (the law, the per-agent
parameters, the obstacles). What changes during the run arrives with each
call as a :class:`StepInput`: the time, the target velocity in force and the
target index of each swarm. Every loop (this reference, the sensed loop of
:mod:`swarmfield.engine.sensed`, the compiled ones of :mod:`swarmfield.engine.fused`)
meets :class:`Loop`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from swarmfield.laws.base import LawOutput, Observation
from swarmfield.safety.saturation import saturate_norm
from swarmfield.sensing.neighbours import nearest_point

__all__ = ["Evaluation", "Block", "StepInput", "Loop", "ClosedLoop", "closed_loop_rhs"]


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of a closed loop at a state (all (B, N[, 3])).

    ``applied`` is the command after the filter and the saturation,
    ``active`` where the bound was active, ``neighbour``/``obstacle`` the
    nearest sensed ones (-1: none), ``law`` the nominal law's output;
    ``filtered`` (the safety filter changed the command) and ``infeasible``
    (its constraints and the bound could not all be met) are None without
    a filter; ``limited`` (a vehicle limit changed the command,
    :mod:`swarmfield.dynamics.vehicles`) is None for point masses; ``failsafe`` and
    ``info_age`` (s) are None with perfect sensing (:mod:`swarmfield.sensing.perception`);
    ``jammed`` (held by the filter for longer than the jam time, :mod:`swarmfield.safety.jams`)
    is None without jam detection; ``shortfall`` (the agent's sensing could not give every
    neighbour within reach and it braked, :mod:`swarmfield.safety.coverage`) is None where the
    filter does not guard by reach.
    """

    applied: np.ndarray
    active: np.ndarray
    neighbour: np.ndarray
    obstacle: np.ndarray
    law: LawOutput
    filtered: np.ndarray | None = None
    infeasible: np.ndarray | None = None
    limited: np.ndarray | None = None
    failsafe: np.ndarray | None = None
    info_age: np.ndarray | None = None
    jammed: np.ndarray | None = None
    shortfall: np.ndarray | None = None


@dataclass(frozen=True)
class Block:
    """The S samples of a block of compiled steps (a loop's ``run_steps``).

    ``x``, ``v`` (S, B, N, 3) are the states at the samples and ``evaluation`` their
    :class:`Evaluation`, every array with the samples first; ``nearest`` (S, B, N) the true nearest
    neighbours, which the sensed ones are not beyond a sensing range (what the metrics measure).
    """

    x: np.ndarray
    v: np.ndarray
    evaluation: Evaluation
    nearest: np.ndarray


@dataclass(frozen=True)
class StepInput:
    """What changes during a run, given to every evaluation; components never hold it.

    Attributes
    ----------
    t : float
        Time of the step's start, s.
    v_target : (B, 1, 3) or (B, N, 3)
        The target velocity v* in force, m/s.
    target_index : (B,) int
        The target (or command) entry in force in each swarm.
    sampled : bool
        This evaluation makes the command held until the next sample (a sampled controller's
        sample, or any evaluation of an unsampled one); loops that keep state from sample to
        sample (jam detection) advance it only then.
    """

    t: float
    v_target: np.ndarray
    target_index: np.ndarray
    sampled: bool = True


class Loop(Protocol):
    """The contract of a closed loop.

    1. ``evaluate(x, v, now)``: the :class:`Evaluation` at positions and velocities
       (B, N, 3), given the step's :class:`StepInput`.
    2. ``advance(method, y, dt, now, applied)``: one step of the integrator ``method`` from
       ``y`` (2, B, N, 3), the loop closed at every stage; ``applied`` is the command already
       evaluated at ``y``. Returns the new state.

    Optional: ``perceive(x, v, rng, now)`` (sensed frames at a sample), ``preferred_order(x)``
    and ``permute(perm)`` (a loop that keeps the agents in another order for memory locality).
    """

    def evaluate(self, x: np.ndarray, v: np.ndarray, now: StepInput) -> Evaluation: ...

    def advance(self, method, y: np.ndarray, dt: float, now: StepInput, applied: np.ndarray) -> np.ndarray: ...


def closed_loop_rhs(loop, now: StepInput):
    """The state's rate with the loop closed at the state: for integrators that re-evaluate per stage."""

    def rhs(_t, state):
        return np.stack([state[1], loop.evaluate(state[0], state[1], now).applied])

    return rhs


@dataclass(frozen=True)
class ClosedLoop:
    """Neighbour search, the thesis's law and saturation, with the swarm's parameters (the numpy reference).

    Parameters
    ----------
    law : callable Observation -> LawOutput
    search : object with ``nearest(positions) -> index``
    security_distance, obstacle_clearance, max_acceleration : (B, N)
    obstacles : (M, 3)
    sensing_range : m; a neighbour farther than this is not sensed (no repulsion).
    saturate : ``(acceleration, bound) -> (a, active)``
    geometry : :class:`~swarmfield.sensing.obstacles.ObstacleGeometry` for shaped obstacles, or None.
    """

    law: object
    search: object
    security_distance: np.ndarray
    obstacle_clearance: np.ndarray
    max_acceleration: np.ndarray
    obstacles: np.ndarray
    sensing_range: float = np.inf
    saturate: object = saturate_norm
    geometry: object = None

    def evaluate(self, x: np.ndarray, v: np.ndarray, now: StepInput) -> Evaluation:
        """Evaluate at positions ``x`` and velocities ``v`` (B, N, 3)."""
        nbr = self.search.nearest(x)
        j = np.where(nbr >= 0, nbr, 0)[..., None]
        x_j = np.take_along_axis(x, j, axis=1)
        if np.isfinite(self.sensing_range):
            r = x - x_j
            nbr = np.where(np.einsum("bnk,bnk->bn", r, r) <= self.sensing_range**2, nbr, -1)
        has_j = nbr >= 0
        if self.geometry is not None:  # spheres, cylinders: the nearest surface point of the nearest obstacle
            surf = self.geometry.surface_points(x)
            oidx = np.argmin(self.geometry.distances(x), axis=2)
            has_o = oidx >= 0
            x_o = np.take_along_axis(surf, oidx[..., None, None], axis=2)[:, :, 0]
        else:
            oidx = nearest_point(x, self.obstacles)
            has_o = oidx >= 0
            x_o = self.obstacles[np.where(has_o, oidx, 0)] if len(self.obstacles) else np.zeros_like(x)
        obs = Observation(
            x=x,
            v=v,
            v_target=now.v_target,
            x_j=x_j,
            v_j=np.take_along_axis(v, j, axis=1),
            has_j=has_j,
            c=self.security_distance,
            x_o=x_o,
            has_o=has_o,
            b=self.obstacle_clearance,
        )
        out: LawOutput = self.law(obs)
        applied, active = self.saturate(out.acceleration, self.max_acceleration)
        return Evaluation(applied, active, nbr, oidx, out)

    def advance(self, method, y: np.ndarray, dt: float, now: StepInput, applied: np.ndarray) -> np.ndarray:
        """One step of ``method`` from ``y`` (2, B, N, 3), the loop closed at every stage."""
        return method.step(closed_loop_rhs(self, now), now.t, y, dt, f0=np.stack([y[1], applied]))

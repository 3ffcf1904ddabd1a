"""Jams behind the safety filter: detecting them, and the right-hand rule that resolves them.

A filter that keeps every pair apart can keep them apart for good: two groups crossing stop
in interlocking chains where each agent's way is barred by one of the other group, whose way
is barred in turn (``docs/degradation.md``, crossing lattices). Such a deadlock is an
equilibrium of the filtered system away from the goal; symmetric ones are common, and a
perturbation that breaks the symmetry the same way for everyone resolves them (Grover, Liu
and Sycara, "Deadlock analysis and resolution for multi-robot systems", WAFR 2020, who
perturb the nominal command by a consistent right-hand rule; Wang, Ames and Egerstedt 2017
add a small perturbation too).

Detection (``controller.cbf.jam``), at each sample, per agent: it is *held* when the filter
changed its command, the command is small (|u| <= ``command`` x its bound) and its velocity is
far from v* (|v - v*|^2 > the convergence tolerance eps). An agent held for ``after`` seconds
running is *jammed* (recorded: ``jammed``; counted: ``jam_time``).

Resolution (``rule: right_hand``): for ``hold`` seconds from the last sample at which it was
jammed, the agent's nominal command is replaced by one that creeps round its nearest sensed
neighbour clockwise (seen from above, z up), slightly outward: gain (v_c - v) with

    v_c = speed (t + 0.3 n) / |t + 0.3 n|,   n = (x_i - x_j)/|x_i - x_j|,   t = (n_y, -n_x, 0),

a roundabout in which every agent keeps its blocker on its left (two agents that bar each
other go round each other the same way, not into one another). Slow (``speed``, 1 m/s by
default) because a crowd that starts to move is where the filter's assumption that every
pair within reach is sensed by both its agents is weakest (``docs/laws.md``). Only the
nominal command changes: the filter still checks every command after it, so the rule keeps
the barrier and costs only progress. We measured turning the nominal command itself (by 45,
60, 90 or 120 degrees) and a pure sidestep on two 400-agent lattices crossing: none resolved
the interlocking chains (``docs/degradation.md``).

The detector keeps state from sample to sample (the timers), advanced only at the samples
that make a held command (:attr:`swarmfield.engine.loop.StepInput.sampled`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JamMonitor", "creep_velocity"]


def creep_velocity(p: np.ndarray, speed: float) -> np.ndarray:
    """v_c of the module docstring for offsets ``p`` = x_i - x_j (..., 3) to the nearest neighbour:
    clockwise round it (z up), 0.3 outward, at ``speed``; zero where p is zero."""
    n = p / np.maximum(np.sqrt(np.einsum("...d,...d->...", p, p)), 1e-300)[..., None]
    t = np.stack([n[..., 1], -n[..., 0], np.zeros(n.shape[:-1])], axis=-1)
    d = t + 0.3 * n
    norm = np.sqrt(np.einsum("...d,...d->...", d, d))
    return speed * d / np.maximum(norm, 1e-300)[..., None]


@dataclass
class JamMonitor:
    """Per-agent jam timers and the right-hand rule (module docstring); parameters as in
    ``controller.cbf.jam``, ``eps`` the convergence tolerance, ``period`` the control period, s."""

    rule: str
    after: float
    command: float
    hold: float
    speed: float
    gain: float
    eps: float
    period: float
    timer: np.ndarray | None = None  # (B, N) s held so far, running
    until: np.ndarray | None = None  # (B, N) the rule applies while t < until
    jammed: np.ndarray | None = None  # (B, N) held for `after` s or more

    def _start(self, shape) -> None:
        if self.timer is None:
            self.timer = np.zeros(shape)
            self.until = np.full(shape, -np.inf)
            self.jammed = np.zeros(shape, dtype=bool)

    def permute(self, perm: np.ndarray) -> None:
        """Reorder the per-agent timers like a permuted state (new k is old perm[k])."""
        if self.timer is not None:
            self.timer = self.timer[:, perm]
            self.until = self.until[:, perm]
            self.jammed = self.jammed[:, perm]

    def perturb(self, nominal: np.ndarray, nb, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The nominal command with the rule applied where it is in force at time ``t``
        (``nb`` the agents' :class:`~swarmfield.sensing.neighbourhood.Neighbourhood`), and
        where it is (B, N) bool: there the command is not the law's."""
        self._start(nominal.shape[:2])
        active = (t < self.until) & nb.present[:, :, 0]
        if self.rule == "none" or not active.any():
            return nominal, np.zeros(active.shape, dtype=bool)
        turned = self.gain * (creep_velocity(nb.p[:, :, 0], self.speed) - nb.v)
        return np.where(active[..., None], turned, nominal), active

    def observe(self, t, filtered, applied, v, v_target, bound) -> None:
        """Advance the timers by one sample at time ``t`` from what the filter did."""
        self._start(applied.shape[:2])
        small = np.sqrt(np.einsum("bnk,bnk->bn", applied, applied)) <= self.command * np.broadcast_to(
            bound, applied.shape[:2]
        )
        e = v - np.broadcast_to(v_target, v.shape)
        far = np.einsum("bnk,bnk->bn", e, e) > self.eps
        held = filtered & small & far
        self.timer = np.where(held, self.timer + self.period, 0.0)
        # a small tolerance: `after` is a whole number of periods in floating point
        self.jammed = self.timer >= self.after - 1e-9
        self.until = np.where(self.jammed, t + self.hold, self.until)

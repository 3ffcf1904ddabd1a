"""Faults on a schedule: agents that vanish, freeze, get a stuck actuator or a biased sensor.

``faults: [{agents: [i, ...], kind: vanish | freeze | stuck | bias, at: t, ...}]``

Each fault acts from the first sample t_n >= ``at`` to the end of the run:

``vanish``
    The agent is gone: its position and velocity are NaN in the record from
    then on, no one senses it, and the metrics leave it out (distances,
    convergence). A swarm may lose every agent; the run still completes.
``freeze``
    It stops responding: its command is zero, it keeps its velocity, and
    the others still sense it (it no longer avoids anyone).
``stuck``
    Its actuator is stuck: its acceleration is ``acceleration`` (m/s^2)
    whatever it commands (not bounded: a failed actuator need not respect
    the controller's limit).
``bias``
    Its own sensors are biased: its law and filter see its own position plus
    ``position_bias`` (m) and its velocity plus ``velocity_bias`` (m/s); the
    others sense it as it is.

Faults run on the sensing loop (:mod:`swarmfield.engine.sensed`). The metrics
of what followed are :func:`swarmfield.metrics.faults.fault_response`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FaultSchedule"]


@dataclass
class FaultSchedule:
    """Per-agent onset times (inf: never), (N,) each, and the fault parameters.

    The schedule is fixed for the run; the time at which it is read is passed to each call.
    """

    vanish: np.ndarray
    freeze: np.ndarray
    stuck: np.ndarray
    stuck_acceleration: np.ndarray
    bias: np.ndarray
    position_bias: np.ndarray
    velocity_bias: np.ndarray

    @classmethod
    def of(cls, faults, n: int, dt: float) -> FaultSchedule:
        inf = np.full(n, np.inf)
        on = {k: inf.copy() for k in ("vanish", "freeze", "stuck", "bias")}
        acc, bx, bv = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        for f in faults:
            idx = np.asarray(f.agents)
            # the first sample t_n >= at
            start = np.ceil(f.at / dt - 1e-9) * dt
            on[f.kind][idx] = np.minimum(on[f.kind][idx], start)
            if f.kind == "stuck":
                acc[idx] = f.acceleration
            if f.kind == "bias":
                bx[idx] = f.position_bias if f.position_bias is not None else 0.0
                bv[idx] = f.velocity_bias if f.velocity_bias is not None else 0.0
        return cls(on["vanish"], on["freeze"], on["stuck"], acc, on["bias"], bx, bv)

    def active(self, kind: str, t: float) -> np.ndarray:
        """(N,) bool: agents with a fault of this kind at time ``t``."""
        return getattr(self, kind) <= t + 1e-12

    @property
    def healthy(self) -> np.ndarray:
        """(N,) bool: agents with no fault in the whole run."""
        return ~np.isfinite(np.minimum.reduce([self.vanish, self.freeze, self.stuck, self.bias]))

    def bias_own(self, x: np.ndarray, v: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """What biased agents believe of themselves at time ``t``, (B, N, 3) each."""
        on = self.active("bias", t)[None, :, None]
        return np.where(on, x + self.position_bias, x), np.where(on, v + self.velocity_bias, v)

    def override(self, applied: np.ndarray, t: float) -> np.ndarray:
        """The commands after the faults at time ``t``: zero for vanished and frozen agents, the stuck
        value for stuck ones."""
        out = np.where((self.active("vanish", t) | self.active("freeze", t))[None, :, None], 0.0, applied)
        return np.where(self.active("stuck", t)[None, :, None], self.stuck_acceleration, out)

"""Complete examples of extending swarmfield: a law, a vehicle model and a metric, each a class in
one file plus one registration line. ``tests/test_extending.py`` imports this file and runs them."""

import numpy as np

from swarmfield.config.types import NonNegativeFloat, PositiveFloat, StrictModel
from swarmfield.dynamics.vehicles.base import VehicleModel
from swarmfield.laws.base import Law
from swarmfield.metrics.base import Metric
from swarmfield.registry import LAWS, METRICS, VEHICLES


# --- a law: velocity tracking plus a linear push away from each sensed neighbour inside a radius
class SoftSeparationParams(StrictModel):
    """``controller.params`` of ``soft_separation``."""

    gain: NonNegativeFloat = 2.0
    radius: PositiveFloat = 3.0


class SoftSeparation(Law):
    """u_i = -k (v_i - v*) + gain sum_{j: |p_ij| < radius} (radius - |p_ij|) p_ij / |p_ij|."""

    Params = SoftSeparationParams
    senses = "neighbourhood"

    def __init__(self, k: float, gain: float, radius: float):
        self.k, self.gain, self.radius = k, gain, radius

    @classmethod
    def from_scenario(cls, scn, params=None):
        params = params or SoftSeparationParams()
        return cls(scn.controller.k, params.gain, params.radius)

    def __call__(self, nb):
        d = np.sqrt(np.einsum("bnkd,bnkd->bnk", nb.p, nb.p))
        push = np.where(nb.present & (d < self.radius) & (d > 0), (self.radius - d) / np.maximum(d, 1e-300), 0.0)
        return -self.k * (nb.v - nb.v_target) + self.gain * np.einsum("bnk,bnkd->bnd", push, nb.p)


# --- a vehicle: a point mass with linear drag, v' = a_c - drag v
class DragParams(StrictModel):
    """``swarm.vehicle: {type: draggy, drag: ...}``, 1/s."""

    drag: PositiveFloat = 0.5


class Draggy(VehicleModel):
    """v' = a_c - drag v (never limited)."""

    Params = DragParams

    @classmethod
    def columns(cls, params):
        return {"drag": params.drag}

    @classmethod
    def rates(cls, a, v, s, wind, cols):
        return a - cols["drag"][:, None] * v, np.zeros_like(a), np.zeros(a.shape[:2], dtype=bool)


# --- a metric: the largest speed any agent reached, and when
class PeakSpeed(Metric):
    """``peak_speed`` (m/s) and ``peak_speed_time`` (s). Fed blocks of samples (S, B, N, 3): one
    at a time during a run, the whole record at once afterwards: the same code either way."""

    keys = ("peak_speed", "peak_speed_time")
    table = {"peak_speed": "peak_speed (m/s)"}

    def __init__(self, ctx):
        super().__init__(ctx)
        self.best = np.zeros(ctx.B)
        self.time = np.zeros(ctx.B)

    def update(self, samples):
        speed = np.sqrt(np.einsum("sbnk,sbnk->sbn", samples.v, samples.v))
        peak = np.nanmax(speed, axis=2, initial=0.0)  # (S, B); NaN: vanished agents
        at = np.argmax(peak, axis=0)
        top = peak[at, np.arange(peak.shape[1])]
        better = top > self.best
        self.best = np.where(better, top, self.best)
        self.time = np.where(better, samples.t[at], self.time)

    def result(self, b, ids=None):
        return {"peak_speed": float(self.best[b]), "peak_speed_time": float(self.time[b])}


def register() -> None:
    """The registration lines (a package would put them in its entry points instead)."""
    LAWS.register("soft_separation", SoftSeparation)
    VEHICLES.register("draggy", Draggy)
    METRICS.register("peak_speed", PeakSpeed)

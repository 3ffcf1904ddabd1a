"""The conditions a flight meets: wind, imperfect sensing, faults."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, StrictInt

from swarmfield.config.types import NonNegativeFloat, PositiveFloat, StrictModel, Vector

__all__ = ["Gusts", "Wind", "Sensing", "Fault"]


class Gusts(StrictModel):
    """Gusts per agent and axis: first-order Gauss-Markov (Dryden's longitudinal form, tau = L/V)."""

    intensity: Vector
    time_constant: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]


class Wind(StrictModel):
    """A constant wind plus optional gusts (:mod:`swarmfield.dynamics.wind`), m/s."""

    velocity: Vector = [0.0, 0.0, 0.0]
    gusts: Gusts | None = None


class Sensing(StrictModel):
    """Imperfect sensing and communication (:mod:`swarmfield.sensing.perception`)."""

    #: ``gaussian``: each component N(0, noise^2); ``uniform``: each component uniform within
    #: +-noise, a bounded error (exact tests of what a bound guarantees).
    noise: Literal["gaussian", "uniform"] = "gaussian"
    position_noise: NonNegativeFloat = 0.0
    velocity_noise: NonNegativeFloat = 0.0
    latency: Annotated[StrictInt, Field(ge=0)] = 0
    loss: Annotated[float, Field(ge=0, lt=1)] = 0.0
    timeout: PositiveFloat | None = None
    failsafe: Literal["hold", "brake"] = "hold"
    predict: bool = False


class Fault(StrictModel):
    """A fault from time ``at`` on (:mod:`swarmfield.dynamics.faults`)."""

    agents: Annotated[list[Annotated[StrictInt, Field(ge=0)]], Field(min_length=1)]
    kind: Literal["vanish", "freeze", "stuck", "bias"]
    at: NonNegativeFloat = 0.0
    acceleration: Vector | None = None
    position_bias: Vector | None = None
    velocity_bias: Vector | None = None

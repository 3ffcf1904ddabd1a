"""The ``controller`` section: the law, its potentials, the safety filter, the engine."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, StrictInt

from swarmfield.config.types import NonNegativeFloat, PositiveFloat, StrictModel

__all__ = ["PotentialSpec", "JamSpec", "VehicleResponseSpec", "CBFSpec", "Controller"]


class PotentialSpec(StrictModel):
    """A repulsive potential: a registered family (:data:`swarmfield.registry.POTENTIALS`), gain, exponent."""

    type: str
    gain: NonNegativeFloat = 1.0
    p: Annotated[StrictInt, Field(ge=1)] = 1


class JamSpec(StrictModel):
    """Jam detection and resolution behind the safety filter (:mod:`swarmfield.safety.jams`)."""

    rule: Literal["right_hand", "none"] = "right_hand"
    after: PositiveFloat = 0.5
    command: Annotated[float, Field(gt=0, le=1)] = 0.25
    hold: PositiveFloat = 4.0
    speed: PositiveFloat = 3.0
    gain: PositiveFloat = 5.0


class VehicleResponseSpec(StrictModel):
    """The vehicle's response the ``backup`` filter covers (:mod:`swarmfield.safety.response`)."""

    #: s: after a change of command, the realised acceleration is within ``acceleration_error`` of it by then.
    lag: NonNegativeFloat
    #: m/s^2: |realised - commanded acceleration| after the lag.
    acceleration_error: NonNegativeFloat
    #: m/s^3: the realised jerk bound (a reversal of the command takes 2a/J at least). Unset: not checked.
    jerk: PositiveFloat | None = None


class CBFSpec(StrictModel):
    """Gains of the ``cbf`` safety filter (:mod:`swarmfield.safety.filter`); ``form`` names a
    registered form (:data:`swarmfield.registry.SAFETY_FORMS`)."""

    form: str = "backup"
    rate: PositiveFloat = 2.0
    share: Annotated[float, Field(gt=0, le=1)] = 1.0
    margin: NonNegativeFloat = 0.0
    fallback: Literal["drop", "stop", "least"] = "least"
    #: The nearest neighbours always guarded (the search's initial capacity); the ``backup`` form
    #: also guards every neighbour within reach, however many (:mod:`swarmfield.safety.coverage`).
    neighbours: Annotated[StrictInt, Field(ge=1)] = 16
    #: The declared bound on every agent's speed, m/s: with a finite ``swarm.sensing_range`` an agent
    #: whose reach to a neighbour this fast exceeds the range brakes (shortfall). Unset: no range check.
    max_speed: PositiveFloat | None = None
    #: The most neighbours an agent can track: more within reach and it brakes (shortfall). Unset: any.
    capacity: Annotated[StrictInt, Field(ge=1)] | None = None
    #: The robust form (:mod:`swarmfield.safety.robust`): unset, on whenever sensing is imperfect.
    robust: bool | None = None
    jam: JamSpec = JamSpec()
    #: The vehicle's declared response (lag, tracking error, jerk): unset, the vehicle is the plan's
    #: double integrator (:mod:`swarmfield.safety.response`).
    vehicle: VehicleResponseSpec | None = None


class Controller(StrictModel):
    """The control law (a registered name, :data:`swarmfield.registry.LAWS`) and how it runs.

    ``safety`` is ``none`` or a registered filter, ``neighbour_search`` a registered
    search and ``saturation`` a registered bound (:mod:`swarmfield.registry`).
    """

    law: str = "thesis"
    params: dict[str, Any] | None = None
    neighbours: Annotated[StrictInt, Field(ge=1)] | None = None
    safety: str = "none"
    cbf: CBFSpec = CBFSpec()
    k: PositiveFloat
    repulsive: PotentialSpec | None = None
    obstacle: PotentialSpec | None = None
    neighbour_search: str = "brute_force"
    engine: Literal["auto", "reference", "fused"] = "auto"
    sample_period: PositiveFloat | None = None
    chain_rule: Literal["exact", "printed"] = "exact"
    saturation: str = "norm"

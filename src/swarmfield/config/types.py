"""Field types of the schema: vectors, per-agent values, trigger times, and ``StrictModel``."""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, PlainValidator

__all__ = [
    "StrictModel",
    "Vector",
    "PositiveFloat",
    "NonNegativeFloat",
    "PerAgentPositive",
    "PerAgentBound",
    "AfterTrigger",
    "AtTrigger",
    "is_number",
]


def is_number(x: Any) -> bool:
    """A YAML number (not a boolean, which Python counts as an int)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _vector(value: Any) -> list[float]:
    """A 2- or 3-component vector of finite numbers, padded with z = 0."""
    if not isinstance(value, (list, tuple)) or len(value) not in (2, 3):
        raise ValueError("must be a list of 2 or 3 numbers")
    if not all(is_number(c) for c in value):
        raise ValueError("must be a list of 2 or 3 numbers")
    if not all(math.isfinite(c) for c in value):
        raise ValueError("components must be finite (no NaN or inf)")
    return [float(c) for c in value] + [0.0] * (3 - len(value))


def _per_agent(positive: bool, allow_null: bool):
    what = "a positive number" if positive else "a non-negative number"

    def check(value: Any):
        if value is None:
            if allow_null:
                return None
            raise ValueError(f"must be {what} or a list of them, not null")
        items = value if isinstance(value, list) else [value]
        if isinstance(value, list) and not value:
            raise ValueError("must not be an empty list")
        for x in items:
            if not is_number(x):
                raise ValueError(f"must be {what} or a list of them")
            if not math.isfinite(x):
                raise ValueError("must be finite (no NaN or inf)")
            if (x <= 0) if positive else (x < 0):
                raise ValueError(f"must be {what}, got {x}")
        return [float(x) for x in value] if isinstance(value, list) else float(value)

    return PlainValidator(check)


def _after(value: Any):
    if value is None or value == "converged":
        return value
    if not is_number(value):
        raise ValueError("must be 'converged' or a time in s")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"must be 'converged' or a positive finite time in s, got {value}")
    return float(value)


def _at(value: Any):
    if value == "converged":
        return value
    if not is_number(value) or not math.isfinite(value) or value < 0:
        raise ValueError(f"must be 'converged' or a finite time in s >= 0, got {value!r}")
    return float(value)


Vector = Annotated[list[float], PlainValidator(_vector)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PerAgentPositive = Annotated[Any, _per_agent(positive=True, allow_null=False)]
PerAgentBound = Annotated[Any, _per_agent(positive=True, allow_null=True)]
#: A target's trigger: None (the first), ``converged`` or a positive time in s.
AfterTrigger = Annotated[Any, PlainValidator(_after)]
#: A command's trigger: ``converged`` or a time in s >= 0.
AtTrigger = Annotated[Any, PlainValidator(_at)]


class StrictModel(BaseModel):
    """Unknown keys are errors, types are not coerced, every float is finite."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

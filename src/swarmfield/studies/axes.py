"""An axis's values: grids, lists, log ranges and seeded random samples (deterministic by key)."""

from __future__ import annotations

import hashlib
import re

import numpy as np

from swarmfield.errors import ScenarioError

__all__ = ["axis_values", "key_words", "check_value", "MAX_AXIS_VALUES", "INT64"]

#: At most this many values on one axis (a typo in a step should not plan a billion runs).
MAX_AXIS_VALUES = 100_000

#: The integers a dataset's column holds (Parquet int64): an axis value outside is refused up front.
INT64 = (-(2**63), 2**63 - 1)

_INT = re.compile(r"^[+-]?\d+$")


def key_words(text: str) -> tuple[int, ...]:
    """Four 32-bit words of the SHA-256 of ``text``: a stable ``SeedSequence`` spawn key.

    Python's ``hash`` changes between processes; this does not, so an axis's draws and a run's seed
    are the same on every machine, worker and run of the study.
    """
    digest = hashlib.sha256(text.encode()).digest()
    return tuple(int(w) for w in np.frombuffer(digest[:16], dtype="<u4"))


def check_value(value, label: str) -> None:
    """Raise :class:`ScenarioError` naming ``label`` for a value no run can take: a NaN or an
    infinity (a run's name is the JSON of its values, which has neither), or an integer outside
    int64 (the dataset's integer columns), anywhere inside lists and mappings."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return
    if isinstance(value, int):
        if not INT64[0] <= value <= INT64[1]:
            raise ScenarioError(label, f"{value} is outside the 64-bit integers a dataset holds")
    elif isinstance(value, float):
        if not np.isfinite(value):
            raise ScenarioError(label, f"values must be finite numbers, got {value}")
    elif isinstance(value, (list, tuple)):
        for item in value:
            check_value(item, label)
    elif isinstance(value, dict):
        for item in value.values():
            check_value(item, label)


def _numbers(text: str, label: str, what: str) -> list[str]:
    parts = [p.strip() for p in str(text).split(":")]
    if len(parts) != 3 or not all(parts):
        raise ScenarioError(label, f"expected {what}, got {text!r}")
    return parts


def _grid(text: str, label: str) -> list:
    parts = _numbers(text, label, "START:STOP:STEP")
    as_int = all(_INT.match(p) for p in parts)
    try:
        start, stop, step = (int(p) if as_int else float(p) for p in parts)
    except ValueError:
        raise ScenarioError(label, f"expected START:STOP:STEP numbers, got {text!r}") from None
    if as_int:
        for v in (start, stop, step):
            check_value(v, label)
    elif not all(np.isfinite([start, stop, step])):
        raise ScenarioError(label, "START, STOP and STEP must be finite")
    if step == 0:
        raise ScenarioError(label, "STEP must not be 0")
    if (stop > start and step < 0) or (stop < start and step > 0):
        raise ScenarioError(label, f"STEP {step} goes away from STOP {stop} (from START {start})")
    if as_int:  # exact: Python integers do not overflow
        count = (stop - start) // step + 1
    else:
        # the quotient in floats may be inf or beyond any integer (0:1e300:1e-300): refused before int()
        steps = (stop - start) / step
        count = int(np.floor(steps + 1e-9)) + 1 if np.isfinite(steps) and steps < MAX_AXIS_VALUES else None
    if count is None or count > MAX_AXIS_VALUES:
        shown = "far more than that" if count is None else f"{count}"
        raise ScenarioError(label, f"too many values: {shown} (at most {MAX_AXIS_VALUES})")
    if as_int:
        return [int(start + step * i) for i in range(count)]
    # from integers and rounded, so that 7.4 is 7.4 and not 7.3999999 (as rmin's --radii)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below, not printed
        values = [float(v) for v in np.round(start + step * np.arange(count), 12)]
    if not all(np.isfinite(values)) or len(set(values)) < count:
        raise ScenarioError(label, f"STEP {step:g} is too small for START {start:g}: values would repeat or overflow")
    return values


def _log(text: str, label: str) -> list[float]:
    parts = _numbers(text, label, "START:STOP:COUNT")
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ScenarioError(label, f"expected START:STOP:COUNT (COUNT an integer), got {text!r}") from None
    if not (np.isfinite(start) and np.isfinite(stop)) or start <= 0 or stop <= 0:
        raise ScenarioError(label, "START and STOP of a log range must be positive and finite")
    if count < 1 or count > MAX_AXIS_VALUES or (count == 1 and start != stop):
        raise ScenarioError(label, f"COUNT must be 2 to {MAX_AXIS_VALUES} (1 when START = STOP), got {count}")
    with np.errstate(over="ignore", invalid="ignore"):
        values = [float(f"{v:.12g}") for v in np.geomspace(start, stop, count)]
    if not all(np.isfinite(values)) or len(set(values)) < count:
        raise ScenarioError(label, "START and STOP are too close for COUNT values: values would repeat")
    return values


def axis_values(key: str, axis, study_seed: int) -> list:
    """The values of ``axis`` (a :class:`~swarmfield.studies.spec.Axis`) over scenario key ``key``.

    Random samples are drawn from a generator seeded by the study's seed and the axis's key
    (:func:`key_words`): the same values whatever the other axes, the workers or the order.
    """
    label = f"axes.{key}.{axis.kind}"
    if axis.grid is not None:
        return _grid(axis.grid, label)
    if axis.log is not None:
        return _log(axis.log, label)
    if axis.values is not None:
        if len(axis.values) > MAX_AXIS_VALUES:
            raise ScenarioError(label, f"{len(axis.values)} values is too many (at most {MAX_AXIS_VALUES})")
        check_value(axis.values, label)
        return list(axis.values)
    values = _drawn(key, axis, study_seed, label)
    check_value(values, label)  # a normal of a huge sd can overflow to inf
    return values


def _drawn(key: str, axis, study_seed: int, label: str) -> list:
    if axis.samples > MAX_AXIS_VALUES:
        raise ScenarioError(f"axes.{key}.samples", f"at most {MAX_AXIS_VALUES}")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(study_seed, spawn_key=key_words("axis:" + key))))
    if axis.uniform is not None:
        lo, hi = axis.uniform
        if not lo < hi:
            raise ScenarioError(label, f"must be [low, high] with low < high, got {axis.uniform}")
        return [float(v) for v in rng.uniform(lo, hi, axis.samples)]
    if axis.normal is not None:
        mean, sd = axis.normal
        if not sd > 0:
            raise ScenarioError(label, f"must be [mean, sd] with sd > 0, got {axis.normal}")
        return [float(v) for v in rng.normal(mean, sd, axis.samples)]
    lo, hi = axis.integers
    check_value([lo, hi], label)
    if lo > hi:
        raise ScenarioError(label, f"must be [low, high] with low <= high, got {axis.integers}")
    return [int(v) for v in rng.integers(lo, hi, axis.samples, endpoint=True)]

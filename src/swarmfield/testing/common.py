"""What the contract checks share: the check's record of its steps, its small runs, comparisons."""

from __future__ import annotations

import copy
import math
import unittest
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from swarmfield.engine.run import simulate_batch
from swarmfield.extras import MissingExtra
from swarmfield.registry import Registry
from swarmfield.scenario.load import load_scenario

#: The check's runs: steps of 1 ms, enough to cross several compiled blocks and sample periods.
DURATION = 0.06
#: Agents of the check's swarm: a ring close enough that every agent has neighbours in reach.
AGENTS = 6
#: A compiled form against its numpy reference: the same numbers up to rounding (relative, absolute).
COMPILED_RTOL, COMPILED_ATOL = 1e-9, 1e-9


class _Check:
    """The failures of one component's check, each naming the component and the step."""

    def __init__(self, kind: str, registry: Registry, cls):
        of = cls if isinstance(cls, type) else type(cls)
        name = next((n for n, c in registry.items() if c is cls), None)
        where = f"{of.__module__}.{of.__qualname__}"
        self.label = f"{kind} {name!r} ({where})" if name is not None else f"{kind} {where}"

    def fail(self, step: str, problem: str) -> AssertionError:
        return AssertionError(f"{self.label}: {step}: {problem}")

    def that(self, ok: bool, step: str, problem: str) -> None:
        if not ok:
            raise self.fail(step, problem)

    def call(self, step: str, fn, *args, **kwargs):
        """``fn(*args)``, an exception it raises turned into a failure of ``step``."""
        try:
            return fn(*args, **kwargs)
        except AssertionError:
            raise
        except MissingExtra as exc:  # an optional package the component needs: it cannot run here
            raise unittest.SkipTest(f"{self.label} cannot run here: {exc}") from exc
        except Exception as exc:  # the component's own error: reported as the step that failed
            raise self.fail(step, f"raised {type(exc).__name__}: {exc}") from exc

    def array(self, step: str, value, shape: tuple, dtype=np.float64, finite: bool = True) -> np.ndarray:
        """``value`` an array of ``shape`` (and, for floats, finite)."""
        self.that(isinstance(value, np.ndarray), step, f"expected a numpy array, got {type(value).__name__}")
        self.that(value.shape == shape, step, f"expected shape {shape}, got {value.shape}")
        if dtype is bool:
            self.that(value.dtype == np.bool_, step, f"expected a bool array, got dtype {value.dtype}")
        else:
            self.that(np.issubdtype(value.dtype, np.floating), step, f"expected floats, got dtype {value.dtype}")
            if finite:
                bad = np.argwhere(~np.isfinite(value))
                self.that(
                    not len(bad),
                    step,
                    f"{len(bad)} entries not finite (first at index {tuple(bad[0]) if len(bad) else ()})",
                )
        return value

    def close(self, step: str, got, want, rtol: float, atol: float) -> None:
        got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
        self.that(got.shape == want.shape, step, f"shapes differ: {got.shape} and {want.shape}")
        err = np.abs(got - want) - (atol + rtol * np.abs(want))
        both_nan = np.isnan(got) & np.isnan(want)
        bad = np.argwhere((err > 0) & ~both_nan | (np.isnan(got) != np.isnan(want)))
        if len(bad):
            at = tuple(int(i) for i in bad[0])
            raise self.fail(step, f"{len(bad)} entries differ, first at {at}: {got[at]!r} against {want[at]!r}")


class _Suffixed(_Check):
    """A check whose every step is named with ``where`` after it (one of several setups)."""

    def __init__(self, check: _Check, where: str):
        self.label, self.where = check.label, where

    def fail(self, step: str, problem: str) -> AssertionError:
        return AssertionError(f"{self.label}: {step}{self.where}: {problem}")


@contextmanager
def _registered(registry: Registry, cls) -> Iterator[str]:
    """The name ``cls`` is registered under; a private one for the duration where it has none."""
    for name, component in registry.items():
        if component is cls:
            yield name
            return
    name = f"_checked_{cls.__name__.lower()}"
    registry.register(name, cls)
    try:
        yield name
    finally:
        registry.unregister(name)


def _params(check: _Check, Params) -> None:
    """``Params``: None, or a pydantic model that builds from nothing and refuses an unknown key."""
    if Params is None:
        return
    check.that(hasattr(Params, "model_validate"), "Params", "must be None or a pydantic model (a StrictModel)")
    check.call("Params() (the defaults a scenario without params gets)", Params)
    try:
        Params.model_validate({"_no_such_parameter": 1})
    except Exception:
        pass
    else:
        raise check.fail(
            "Params", "accepted an unknown key: a misspelt parameter would pass unnoticed (use StrictModel)"
        )


def _ring(n: int, radius: float, planar: bool, rng) -> tuple[np.ndarray, np.ndarray]:
    """Positions on a ring, velocities toward its centre at 5 m/s, jittered (off the plane for 3-D)."""
    ang = 2 * np.pi * np.arange(n) / n
    x = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)], axis=1)
    v = -5.0 * x / radius
    x = x + rng.uniform(-0.3, 0.3, x.shape)
    v = v + rng.uniform(-0.5, 0.5, v.shape)
    if planar:
        x[:, 2] = v[:, 2] = 0.0
    return x, v


def _scenario(law: str = "thesis", vehicle: dict | None = None, x=None, v=None) -> dict:
    """The check's scenario: a ring of :data:`AGENTS` with one point obstacle, as a mapping."""
    data = {
        "name": "contract-check",
        "duration": DURATION,
        "dt": 0.001,
        "integrator": "rk4",
        "seed": 3,
        "swarm": {
            "positions": np.asarray(x).tolist(),
            "velocities": np.asarray(v).tolist(),
            "mass": 1.0,
            "security_distance": 1.0,
            "obstacle_clearance": 1.0,
            "max_acceleration": 10.0,
        },
        "controller": {"law": law, "k": 5.0, "repulsive": {"type": "sinusoidal", "gain": 1.0, "p": 1}},
        "targets": [{"velocity": [-5.0, -1.0, 0.0]}],
        "obstacles": [{"position": [0.0, 6.0, 0.0]}],
    }
    if vehicle is not None:
        data["swarm"]["vehicle"] = vehicle
    return data


def _load(check: _Check, step: str, data: dict, values: dict | None = None):

    return check.call(step, load_scenario, copy.deepcopy(data), values=values)


def _simulate(check: _Check, step: str, scn, positions=None, velocities=None, fields=None):

    return check.call(step, simulate_batch, scn, positions, velocities, fields=fields)


# --- laws -----------------------------------------------------------------------------------------


def _sample(record, i: int):
    """Sample ``i`` of a block as a block of one (every per-sample array sliced, the rest kept)."""
    from dataclasses import fields, replace

    out = {}
    for f in fields(record):
        value = getattr(record, f.name)
        if f.name not in ("c", "b", "ids", "inv", "law") and value is not None:  # the rest: per sample
            out[f.name] = value[i : i + 1]
    return replace(record, **out)


def _values(check: _Check, step: str, values, keys) -> dict:
    values = values.to_dict() if hasattr(values, "to_dict") else values
    check.that(isinstance(values, dict), step, f"result must return a dict, got {type(values).__name__}")
    missing = [k for k in keys if k not in values]
    check.that(not missing, step, f"result gives no value for {missing}")
    return {k: values[k] for k in keys}


def _typed(check: _Check, cls, key: str, value) -> None:
    if key in cls.per_agent or key in cls.structured or isinstance(value, (list, dict)):
        return
    if key in cls.flags:
        check.that(isinstance(value, (bool, np.bool_)) or value is None, key, f"is declared a flag, got {value!r}")
    elif key in cls.counts:
        ok = value is None or (isinstance(value, (int, np.integer)) and not isinstance(value, bool))
        check.that(ok, key, f"is declared a count, got {value!r}")
    else:
        ok = value is None or (isinstance(value, (float, int, np.floating)) and not isinstance(value, bool))
        check.that(ok, key, f"a scalar is a float or None, got {value!r} (declare flags and counts)")


def _same(check: _Check, step: str, got: dict, want: dict) -> None:
    for key in want:
        if not _equal(got[key], want[key]):
            raise check.fail(step, f"{key} is {got[key]!r} against {want[key]!r}")


def _equal(a, b, rtol: float = 1e-9) -> bool:
    """Values the same up to ``rtol`` (NaN equals NaN; lists, mappings and arrays element by element)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k], rtol) for k in a)
    if isinstance(a, (list, tuple, np.ndarray)) or isinstance(b, (list, tuple, np.ndarray)):
        try:
            a_, b_ = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        except (TypeError, ValueError):
            return len(a) == len(b) and all(_equal(x, y, rtol) for x, y in zip(a, b, strict=True))
        return a_.shape == b_.shape and bool(np.all(np.isclose(a_, b_, rtol=rtol, atol=0.0, equal_nan=True)))
    if a is None or b is None or isinstance(a, (str, bool)) or isinstance(b, (str, bool)):
        return a == b
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(np.isclose(a, b, rtol=rtol, atol=0.0))

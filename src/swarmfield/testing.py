"""Contract checks for a component, as library code: a plugin's tests call them on its own classes.

As PettingZoo ships ``api_test`` for environments, swarmfield ships one check per kind of
component that a third party writes (``docs/extending.md``):

- :func:`check_law`: a control law (:class:`swarmfield.laws.base.Law`);
- :func:`check_vehicle`: a vehicle model (:class:`swarmfield.dynamics.vehicles.base.VehicleModel`);
- :func:`check_metric`: a metric (:class:`swarmfield.metrics.base.Metric`).

Each runs the component through its contract, on its own and in a short closed-loop run, and
raises :class:`AssertionError` naming the component and the step that failed (the declarations, the
``Params``, the shapes (B, N, 3), finite outputs, the same output for the same input and seed, a
declared compiled form against the numpy reference, a metric fed sample by sample against the
whole record). A component that cannot run here (a law's ``unavailable()``, or an optional package
it needs missing: :class:`~swarmfield.extras.MissingExtra`) raises :class:`unittest.SkipTest`,
which pytest reports as a skip. A component that is not registered is
registered for the check's duration under a private name, and removed after it::

    from swarmfield.testing import check_law

    def test_my_law_meets_the_contract():
        check_law(MyLaw)
"""

from __future__ import annotations

import copy
import math
import unittest
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from swarmfield.config.swarm import VehicleSpec
from swarmfield.dynamics.vehicles.base import (
    VehicleModel,
    build_vehicles,
    project_envelope,
    project_envelope_reference,
    vehicle_rates,
    vehicle_rates_reference,
)
from swarmfield.engine.build import make_law
from swarmfield.engine.run import simulate_batch
from swarmfield.engine.sensed import DEFAULT_NEIGHBOURS, thesis_observation
from swarmfield.extras import MissingExtra
from swarmfield.laws.base import Law, LawOutput, runs_fused
from swarmfield.laws.shapes import FormationPlan, FormationSchedule
from swarmfield.metrics.base import Metric, context_of_record
from swarmfield.metrics.sample import Samples
from swarmfield.metrics.summary import summary
from swarmfield.registry import LAWS, METRICS, POTENTIALS, VEHICLES, Registry
from swarmfield.scenario.load import load_scenario
from swarmfield.sensing.neighbourhood import sense

__all__ = ["check_law", "check_vehicle", "check_metric"]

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


def check_law(cls) -> None:
    """Run the law class ``cls`` through the contract of :class:`swarmfield.laws.base.Law`.

    Checks, in order: it subclasses ``Law``; its declarations (``senses``, ``dims``, the flags,
    ``unavailable()``); ``Params`` builds from nothing and refuses an unknown key; built from a
    scenario (``from_scenario``, through the scenario's checks), it maps a neighbourhood (or, sensing
    ``"nearest"``, an observation) of B = 2 swarms to finite (B, N, 3) accelerations, the same on a
    second call and for a second law built the same way, each swarm's the same as when it is called
    alone; a closed-loop run is finite and the same when repeated; a compiled form (``compiled()``
    not None, or ``fused``) gives the numpy reference's commands and trajectory, on its own and
    behind the safety filter (``controller.safety: cbf``, from a start where it acts).

    Raises
    ------
    AssertionError
        Naming the law and the step that failed.
    unittest.SkipTest
        Where ``unavailable()`` says the law cannot run here.
    """

    check = _Check("law", LAWS, cls)
    check.that(isinstance(cls, type) and issubclass(cls, Law), "class", "a law subclasses swarmfield.laws.base.Law")
    check.that(
        cls.senses in ("nearest", "neighbourhood"),
        "senses",
        f"must be 'nearest' or 'neighbourhood', got {cls.senses!r}",
    )
    dims = tuple(cls.dims)
    check.that(bool(dims) and set(dims) <= {2, 3}, "dims", f"must be a non-empty subset of (2, 3), got {cls.dims!r}")
    for flag in ("potentials", "has_lyapunov", "fused", "needs_formation"):
        check.that(isinstance(getattr(cls, flag), bool), flag, f"must be True or False, got {getattr(cls, flag)!r}")
    if cls.default_potential is not None:
        check.that(cls.potentials, "default_potential", "is given, but the law declares no potentials")
        check.that(
            cls.default_potential in POTENTIALS,
            "default_potential",
            f"{cls.default_potential!r} is not a registered potential family",
        )
    if cls.fused:
        check.that(cls.senses == "nearest", "fused", "the fused path runs a law that senses its nearest neighbour")
    why = check.call("unavailable()", cls.unavailable)
    check.that(why is None or isinstance(why, str), "unavailable()", f"must return None or a reason, got {why!r}")
    _params(check, cls.Params)
    if why is not None:
        raise unittest.SkipTest(f"{check.label} cannot run here: {why}")

    rng = np.random.default_rng(7)
    planar = 3 not in dims
    starts = [_ring(AGENTS, 3.0, planar, rng) for _ in range(2)]
    with _registered(LAWS, cls) as name:
        data = _scenario(name, x=starts[0][0], v=starts[0][1])
        if cls.needs_formation:
            data["targets"][0]["formation"] = {"spacing": 2.0}
        scn = _load(check, "a scenario with the law (its Params and check(scn))", data)
        laws = [_built(check, scn) for _ in range(2)]
        x = np.stack([s[0] for s in starts])
        v = np.stack([s[1] for s in starts])
        first = _law_command(check, laws[0], scn, x, v, "the law's command (B = 2)")
        again = _law_command(check, laws[0], scn, x, v, "the same call again")
        check.close("the same input twice (a law holds no state)", again, first, 0.0, 0.0)
        other = _law_command(check, laws[1], scn, x, v, "a second law from the same scenario")
        check.close("a second law from the same scenario", other, first, 0.0, 0.0)
        for b in range(2):
            alone = _law_command(check, laws[0], scn, x[b : b + 1], v[b : b + 1], f"swarm {b} alone")
            check.close(
                f"swarm {b} alone against swarm {b} of the batch (swarms are independent)",
                alone[0],
                first[b],
                1e-12,
                1e-12,
            )

        ref = _load(check, "the scenario on the reference engine", data, {"controller.engine": "reference"})
        runs = [_simulate(check, "a closed-loop run (reference engine)", ref, x, v) for _ in range(2)]
        for r in runs[0]:
            check.array("the run's positions", r.positions, r.positions.shape)
            check.array("the run's desired accelerations", r.desired_acceleration, r.positions.shape)
        for a, b in zip(runs[0], runs[1], strict=True):
            check.close("the same run twice (determinism for a seed)", b.positions, a.positions, 0.0, 0.0)
        compiled = check.call("compiled()", laws[0].compiled)
        if compiled is not None:  # a LAW_PARAMS record (laws.kernels): a numpy record of finite numbers
            check.that(
                isinstance(compiled, np.ndarray),
                "compiled()",
                f"returns a LAW_PARAMS record or None, got {type(compiled).__name__}",
            )
        if runs_fused(cls) or compiled is not None:
            engine = "fused" if runs_fused(cls) else "auto"
            fast = _load(check, f"the scenario on the {engine} engine", data, {"controller.engine": engine})
            got = _simulate(check, f"a closed-loop run ({engine} engine, the compiled form)", fast, x, v)
            for b, (g, r) in enumerate(zip(got, runs[0], strict=True)):
                check.close(f"swarm {b}: the compiled form's first command against the numpy law's",
                            g.desired_acceleration[0], r.desired_acceleration[0], COMPILED_RTOL, COMPILED_ATOL)  # fmt: skip
                check.close(f"swarm {b}: the compiled form's trajectory against the numpy law's",
                            g.positions, r.positions, 1e-7, 1e-7)  # fmt: skip

        # behind the safety filter, from a start close enough that it acts: any law composes with it
        close = [_ring(AGENTS, 1.6, planar, rng) for _ in range(2)]
        xc, vc = np.stack([s[0] for s in close]), np.stack([s[1] for s in close])
        guarded = {**data, "controller": {**data["controller"], "safety": "cbf"}}
        ref = _load(check, "the scenario behind the safety filter", guarded, {"controller.engine": "reference"})
        want = _simulate(check, "a closed-loop run behind the safety filter (reference engine)", ref, xc, vc)
        for r in want:
            check.array("the run's positions behind the safety filter", r.positions, r.positions.shape)
        if runs_fused(cls) or compiled is not None:
            fast = _load(check, "the scenario behind the safety filter", guarded, {"controller.engine": "auto"})
            got = _simulate(check, "a closed-loop run behind the safety filter (the compiled form)", fast, xc, vc)
            for b, (g, r) in enumerate(zip(got, want, strict=True)):
                check.close(f"swarm {b} behind the safety filter: the compiled form's trajectory against the numpy law's",
                            g.positions, r.positions, 1e-7, 1e-7)  # fmt: skip


def _built(check: _Check, scn):

    return check.call("from_scenario(scn, params)", make_law, scn)


def _law_command(check: _Check, law, scn, x, v, step: str) -> np.ndarray:
    """The law's desired accelerations (B, N, 3) at ``x``, ``v``, as the engine senses for it."""

    B, N, _ = x.shape
    ctl = scn.controller
    k = min(ctl.neighbours or DEFAULT_NEIGHBOURS, N - 1)
    obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
    ones = np.ones((B, N))
    nb = sense(x, v, np.array([[[-5.0, -1.0, 0.0]]]).repeat(B, 0), k, np.inf, ones, ones, 10.0 * ones, obstacles)
    if scn.targets[0].formation is not None:
        plan = FormationPlan(slots=np.full((1, N, 3), np.nan), spacing=np.array([2.0]), tolerance=np.array([0.5]))
        nb = FormationSchedule(plan).attach(nb, np.zeros(B, dtype=np.int64))
    if type(law).senses == "nearest":
        obs, _ = thesis_observation(nb, obstacles, False)
        out = check.call(f"{step}: law(observation)", law, obs)
        check.that(isinstance(out, LawOutput), step, f"a 'nearest' law returns a LawOutput, got {type(out).__name__}")
        for key in ("V", "V_r", "V_o", "dV_r", "dV_o"):
            check.array(f"{step}: LawOutput.{key}", np.asarray(getattr(out, key), dtype=np.float64), (B, N))
        u = out.acceleration
    else:
        u = check.call(f"{step}: law(neighbourhood)", law, nb)
    return check.array(f"{step}: the desired accelerations", u, (B, N, 3)).copy()


# --- vehicle models -------------------------------------------------------------------------------


def check_vehicle(cls, **params) -> None:
    """Run the vehicle model ``cls`` through the contract of
    :class:`swarmfield.dynamics.vehicles.base.VehicleModel` (``params``: its parameters, default
    its ``Params`` defaults).

    Checks: it subclasses ``VehicleModel``; ``Params`` builds from nothing and refuses an unknown
    key; ``columns`` are finite numbers; ``project`` puts any velocity in the envelope, a second time
    changes nothing, and ``start_problem`` accepts what it gives; ``rates`` gives finite (B, n, 3),
    (B, n, 3) and (B, n) bool arrays, leaves its inputs alone, the same twice, each swarm's the same
    alone; ``identity`` models return the command; a declared ``kernel_code`` gives the numpy forms'
    numbers; a closed-loop run with the model is finite and the same when repeated.

    Raises
    ------
    AssertionError
        Naming the model and the step that failed.
    """

    check = _Check("vehicle", VEHICLES, cls)
    check.that(
        isinstance(cls, type) and issubclass(cls, VehicleModel), "class", "a vehicle model subclasses VehicleModel"
    )
    for flag in ("identity", "tracks_setpoint"):
        check.that(isinstance(getattr(cls, flag), bool), flag, f"must be True or False, got {getattr(cls, flag)!r}")
    _params(check, cls.Params)
    prm = check.call("Params(**params)", cls.Params.model_validate, params) if cls.Params is not None else None
    check.call("check(params, where)", cls.check, prm, "swarm.vehicle")
    one = check.call("columns(params)", cls.columns, prm)
    check.that(isinstance(one, dict), "columns(params)", f"must return a dict, got {type(one).__name__}")
    for key, value in one.items():
        check.that(isinstance(key, str), "columns(params)", f"names are strings, got {key!r}")
        check.that(
            isinstance(value, (int, float)) and math.isfinite(value),
            "columns(params)",
            f"{key} must be a finite number, got {value!r}",
        )
    B, n = 2, 4
    cols = {k: np.full(n, float(val)) for k, val in one.items()}
    rng = np.random.default_rng(11)
    wind = rng.normal(0.0, 1.0, (B, n, 3))
    v0 = rng.normal(0.0, 10.0, (B, n, 3))
    v = check.array(
        "project(v, wind, cols)", check.call("project(v, wind, cols)", cls.project, v0.copy(), wind, cols), (B, n, 3)
    )
    twice = check.call("project of a projected velocity", cls.project, v.copy(), wind, cols)
    check.close("project of a projected velocity (it is in the envelope already)", twice, v, 1e-9, 1e-9)
    problem = check.call("start_problem(v, wind, cols)", cls.start_problem, v, wind, cols)
    check.that(problem is None, "start_problem of a projected velocity", f"refused what project gave: {problem!r}")
    a = rng.normal(0.0, 5.0, (B, n, 3))
    s = v + rng.normal(0.0, 1.0, (B, n, 3))
    inputs = [a.copy(), v.copy(), s.copy(), wind.copy()]
    out = check.call("rates(a, v, s, wind, cols)", cls.rates, a, v, s, wind, cols)
    check.that(isinstance(out, tuple) and len(out) == 3, "rates", "returns (v_dot, s_dot, limited)")
    for got, want, what in zip((a, v, s, wind), inputs, ("a", "v", "s", "wind"), strict=True):
        check.close(f"rates leaves its input {what} unchanged", got, want, 0.0, 0.0)
    v_dot = check.array("rates: v_dot", out[0], (B, n, 3))
    s_dot = check.array("rates: s_dot", out[1], (B, n, 3))
    check.array("rates: limited", out[2], (B, n), dtype=bool)
    again = cls.rates(a, v, s, wind, cols)
    check.close("rates twice (a model holds no state)", again[0], v_dot, 0.0, 0.0)
    for b in range(B):
        alone = check.call(
            f"rates of swarm {b} alone", cls.rates, a[b : b + 1], v[b : b + 1], s[b : b + 1], wind[b : b + 1], cols
        )
        check.close(
            f"rates of swarm {b} alone against the batch's (swarms are independent)",
            alone[0][0],
            v_dot[b],
            1e-12,
            1e-12,
        )
    if cls.identity:
        check.close("identity: v_dot is the command", v_dot, a, 0.0, 0.0)
        check.close("identity: s_dot is zero", s_dot, np.zeros_like(s_dot), 0.0, 0.0)

    with _registered(VEHICLES, cls) as name:
        spec = {"type": name, **params}
        if vars(cls).get("kernel_code") is not None:
            veh = check.call("build_vehicles", build_vehicles, [VehicleSpec.model_validate(spec)], [n])
            check.that(veh.code is not None, "kernel_code", "declared, but the swarm's arrays have no compiled form")
            got, want = vehicle_rates(a, v, s, wind, veh), vehicle_rates_reference(a, v, s, wind, veh)
            for k, what in enumerate(("v_dot", "s_dot")):
                check.close(
                    f"compiled rates' {what} against the numpy form's", got[k], want[k], COMPILED_RTOL, COMPILED_ATOL
                )
            check.that(np.array_equal(got[2], want[2]), "compiled rates' limited", "differs from the numpy form's")
            check.close("compiled project against the numpy form's", project_envelope(v0, wind, veh),
                        project_envelope_reference(v0, wind, veh), COMPILED_RTOL, COMPILED_ATOL)  # fmt: skip
        x, vs = _ring(AGENTS, 3.0, False, rng)
        fly = check.call(
            "project of the run's start",
            cls.project,
            vs[None],
            np.zeros((1, AGENTS, 3)),
            {k: np.full(AGENTS, float(val)) for k, val in one.items()},
        )[0]
        data = _scenario(vehicle=spec, x=x, v=fly)
        for engine in ("reference", "auto"):
            scn = _load(check, "a scenario with the model", data, {"controller.engine": engine})
            runs = [_simulate(check, f"a closed-loop run with the model ({engine} engine)", scn)[0] for _ in range(2)]
            check.array(f"the run's positions ({engine} engine)", runs[0].positions, runs[0].positions.shape)
            check.array(f"the run's velocities ({engine} engine)", runs[0].velocities, runs[0].velocities.shape)
            check.close(
                f"the same run twice ({engine} engine, determinism)", runs[1].positions, runs[0].positions, 0.0, 0.0
            )


# --- metrics --------------------------------------------------------------------------------------


def check_metric(cls) -> None:
    """Run the metric class ``cls`` through the contract of :class:`swarmfield.metrics.base.Metric`.

    Checks: it subclasses ``Metric``; ``keys`` are names and ``table``, ``per_agent``,
    ``structured``, ``flags`` and ``counts`` name only keys; over a run (two swarms, one obstacle)
    ``result`` gives every key, a scalar of its declared type (a bool, an int, a finite float or
    None); the accumulator fed the record one sample at a time gives what it gives fed it whole; a
    run recorded in part (its metrics on the fly) gives what its whole record gives; each swarm of a
    batch gives what it gives run alone; ``columns`` of the values is a mapping of them; the same run
    twice gives the same values.

    Raises
    ------
    AssertionError
        Naming the metric and the step that failed.
    """

    check = _Check("metric", METRICS, cls)
    check.that(
        isinstance(cls, type) and issubclass(cls, Metric), "class", "a metric subclasses swarmfield.metrics.base.Metric"
    )
    keys = cls.keys
    check.that(
        isinstance(keys, tuple) and bool(keys) and all(isinstance(k, str) for k in keys),
        "keys",
        f"must be a non-empty tuple of names, got {keys!r}",
    )
    check.that(len(set(keys)) == len(keys), "keys", f"names a key twice: {keys!r}")
    for attr in ("table", "per_agent", "structured", "flags", "counts"):
        extra = sorted(set(getattr(cls, attr)) - set(keys))
        check.that(not extra, attr, f"names {extra}, which are not among keys {keys}")
    for key in METRICS.names():
        other = METRICS.get(key)
        if other is not cls:
            clash = sorted(set(other.keys) & set(keys))
            check.that(not clash, "keys", f"{clash} are the keys of the registered metric {key!r} too")

    rng = np.random.default_rng(5)
    starts = [_ring(AGENTS, 3.0, False, rng) for _ in range(2)]
    x, v = np.stack([s[0] for s in starts]), np.stack([s[1] for s in starts])
    plain = _scenario("thesis", x=x[0], v=v[0])
    plain["duration"] = 0.3
    # behind the filter with imperfect sensing: the filter's, the sensing's and the failsafe's samples
    guarded = {**copy.deepcopy(plain), "sensing": {"position_noise": 0.05, "noise": "uniform", "latency": 2}}
    guarded["controller"]["safety"] = "cbf"
    with _registered(METRICS, cls):
        for data, where in ((plain, ""), (guarded, " (behind the safety filter, sensing imperfect)")):
            _metric_runs(check, cls, data, keys, x, v, where)


def _metric_runs(check: _Check, cls, data: dict, keys, x, v, where: str) -> None:
    """check_metric's runs of one scenario (``where``: how it differs from the plain one, for messages)."""

    check = _Suffixed(check, where)
    scn = _load(check, "the check's scenario", data)
    whole = _simulate(check, "a run recorded whole", scn)[0]
    every = summary(whole).to_dict()  # columns may read other metrics' keys (a run's duration)
    values = _values(check, "over the whole record", every, keys)
    for key in keys:
        _typed(check, cls, key, values[key])
    cols = check.call("columns(values) (the run's summary)", cls.columns, every)
    check.that(isinstance(cols, dict), "columns(values)", f"must return a dict, got {type(cols).__name__}")
    for key, value in cols.items():
        check.that(not isinstance(value, (list, dict, np.ndarray)), "columns(values)", f"{key} is not a scalar column")

    again = _values(check, "the same run again", summary(_simulate(check, "the same run again", scn)[0]), keys)
    _same(check, "the same run twice (determinism)", again, values)

    fresh = check.call("__init__(ctx)", cls, context_of_record(whole))
    record = Samples.of_record(whole)
    for i in range(record.S):
        check.call("update(samples), one sample at a time", fresh.update, _sample(record, i))
    one_by_one = _values(check, "fed one sample at a time", check.call("result(b, ids)", fresh.result, 0, None), keys)
    _same(check, "fed one sample at a time against fed the whole record", one_by_one, values)

    part = _load(check, "the scenario recorded in part", data, {"recording": {"every": 7, "agents": [0]}})
    online = _simulate(check, "a run recorded in part (metrics on the fly)", part)[0]
    _same(
        check,
        "on the fly (a run recorded in part) against the whole record",
        _values(check, "on the fly", summary(online), keys),
        values,
    )

    batch = _simulate(check, "two swarms in one batch (metrics on the fly)", scn, x, v, fields=())
    for b in range(2):
        alone_scn = _load(
            check, f"swarm {b} alone", data, {"swarm.positions": x[b].tolist(), "swarm.velocities": v[b].tolist()}
        )
        alone = _values(check, f"swarm {b} alone", summary(_simulate(check, f"swarm {b} alone", alone_scn)[0]), keys)
        got = _values(check, f"swarm {b} of a batch", summary(batch[b]), keys)
        _same(check, f"swarm {b} of a batch against it alone (swarms are independent)", got, alone)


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

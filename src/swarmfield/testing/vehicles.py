"""The contract check of a vehicle model (:func:`check_vehicle`)."""

from __future__ import annotations

import math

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
from swarmfield.registry import VEHICLES
from swarmfield.testing.common import (
    AGENTS,
    COMPILED_ATOL,
    COMPILED_RTOL,
    _Check,
    _load,
    _params,
    _registered,
    _ring,
    _scenario,
    _simulate,
)


def check_vehicle(cls, **params) -> None:
    """Run the vehicle model ``cls`` through the contract of
    :class:`swarmfield.dynamics.vehicles.base.VehicleModel` (``params``: its parameters, default
    its ``Params`` defaults).

    Checks: it subclasses ``VehicleModel``; ``Params`` builds from nothing and refuses an unknown
    key; ``columns`` are finite numbers; ``project`` puts any velocity in the envelope, a second time
    changes nothing, and ``start_problem`` accepts what it gives; ``rates`` gives finite (B, n, 3),
    (B, n, 3) and (B, n) bool arrays, leaves its inputs alone, the same twice, each swarm's the same
    alone; ``limits`` are None or two positive numbers; ``recorded`` parameters validate to the same; ``identity`` models return the command; a declared ``kernel_code`` gives the numpy forms'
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
    for flag in ("identity", "tracks_setpoint", "takes_feedforward", "stateful"):
        check.that(isinstance(getattr(cls, flag), bool), flag, f"must be True or False, got {getattr(cls, flag)!r}")
    _params(check, cls.Params)
    prm = check.call("Params(**params)", cls.Params.model_validate, params) if cls.Params is not None else None
    check.call("check(params, where)", cls.check, prm, "swarm.vehicle")
    limits = check.call("limits(params)", cls.limits, prm)
    check.that(
        limits is None
        or (len(limits) == 2 and all(isinstance(x, float) and math.isfinite(x) and x > 0 for x in limits)),
        "limits(params)",
        f"None or (speed, acceleration), two positive finite floats; got {limits!r}",
    )
    kept = check.call("recorded(params)", cls.recorded, dict(params))
    check.that(isinstance(kept, dict), "recorded(params)", f"must return a dict, got {type(kept).__name__}")
    if cls.Params is not None:
        again = check.call("Params(**recorded(params))", cls.Params.model_validate, kept)
        check.that(again == prm, "recorded(params)", "the recorded parameters must validate to the same parameters")
    if cls.tracks_setpoint:
        check.call("check_tracking(params, where)", cls.check_tracking, prm, "swarm.vehicle")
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

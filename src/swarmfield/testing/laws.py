"""The contract check of a control law (:func:`check_law`)."""

from __future__ import annotations

import unittest

import numpy as np

from swarmfield.engine.build import make_law
from swarmfield.engine.sensed import DEFAULT_NEIGHBOURS, thesis_observation
from swarmfield.laws.base import Law, LawOutput, runs_fused
from swarmfield.laws.shapes import FormationPlan, FormationSchedule
from swarmfield.registry import LAWS, POTENTIALS
from swarmfield.sensing.neighbourhood import sense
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

        if laws[0].direct is not None:  # the law's own search and evaluation against the loop's
            _check_direct(check, laws[0], scn, x, v, first)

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


def _check_direct(check: _Check, law, scn, x, v, want) -> None:
    """``law.direct`` gives the law's command on the loop's neighbourhood, and the same neighbours."""
    B, N, _ = x.shape
    k = min(scn.controller.neighbours or DEFAULT_NEIGHBOURS, N - 1)
    ones = np.ones((B, N))
    v_target = np.array([[[-5.0, -1.0, 0.0]]]).repeat(B, 0)
    out = check.call("direct(x, v, v_target, c, b, k, radius)", law.direct, x, v, v_target, ones, ones, k, np.inf)
    check.that(isinstance(out, tuple) and len(out) == 2, "direct", "returns (accelerations, neighbour indices)")
    u = check.array("direct: the desired accelerations", out[0], (B, N, 3))
    check.close("direct: its command against the law's on the loop's neighbourhood", u, want, 1e-12, 1e-12)
    nb = sense(x, v, v_target, k, np.inf, ones, ones, 10.0 * ones, np.zeros((0, 3)))
    check.that(
        np.array_equal(np.sort(np.asarray(out[1]), axis=-1), np.sort(nb.index, axis=-1)),
        "direct: its neighbours",
        "the law's own search must find the loop's k nearest",
    )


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

"""The run: build the loop and its observers, step, observe, finish.

A run of B swarms of N agents (``simulate_batch``; ``simulate`` for one) is four short stages:

1. **build** (:func:`_build`): the swarm's arrays, the closed loop (:mod:`swarmfield.engine.build`),
   the plant when the vehicles are not point masses or there is wind, and the observers: the
   recorder and, when the record is partial, the on-the-fly metrics.
2. **step** (:func:`_step`): one step of the integrator from t_n. With RK4 the loop is closed at
   each of the four stages, so the neighbour can change inside a step as in continuous time. A
   *sampled* controller (``controller.sample_period``; also every step behind a safety filter or
   with imperfect sensing) holds its command over the period instead (zero-order hold).
3. **observe**: every observer's ``update(sample)`` at every sample t_n = n dt
   (:class:`~swarmfield.metrics.sample.Samples`, a block of one sample).

   Where nothing in Python needs to act between steps (a small swarm, all pairs, point masses in
   still air, one target entry of velocities (per group or not), perfect sensing, no faults), stages
   2 and 3 go in blocks instead (:func:`_steps_in_blocks`): one compiled call runs a block of steps of
   every swarm, a thread per slice of swarms, and the observers get the block's samples at once. The
   fused thesis loop closes the loop at every stage (``FusedThesisLoop.run_steps``); the sensed loop
   does with a compiled law, and behind the filter holds each step's command, jam detector and
   right-hand rule included (``SensingLoop.run_steps``, :mod:`swarmfield.engine.batch_kernels`).
   The numbers are the same, bit for bit; only Python's cost per step is gone. A large run's
   steps are timed, and their thread count chosen while it runs (:mod:`swarmfield.engine.governor`).
4. **finish** (:func:`_finish`): one :class:`~swarmfield.record.result.SimulationResult` per swarm.

What changes during the run (the time, the target in force, v*) is passed into each evaluation
as a :class:`~swarmfield.engine.loop.StepInput`; the one random generator is passed to whatever
draws. Targets change only at step boundaries (:mod:`swarmfield.engine.targets`).

A batch result is bit-identical to running each swarm alone. Engines (``controller.engine``): the
numpy reference, or the compiled loops of :mod:`swarmfield.engine.fused` (from 1,000 agents with
cell-list neighbours, the state kept in cell order for memory locality and un-permuted when
recorded). All give the same neighbours and agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.budget import RunEstimate, check_budget, step_count
from swarmfield.engine.build import as_run, make_loop, uses_sensing_loop
from swarmfield.engine.governor import ThreadGovernor
from swarmfield.engine.loop import StepInput
from swarmfield.engine.plant import Plant
from swarmfield.engine.progress import SimulatedTime
from swarmfield.engine.recording import BODY_FIELDS, RECORDED_FIELDS, Recorder
from swarmfield.engine.start import warn_about_start
from swarmfield.engine.targets import TargetSchedule
from swarmfield.errors import DivergenceError, Interrupted
from swarmfield.laws.shapes import FormationSchedule, formation_plan
from swarmfield.metrics.base import BLOCK_AGENT_SAMPLES, BLOCK_SAMPLES, MetricContext, MetricSet, lyapunov_applies
from swarmfield.metrics.sample import Samples
from swarmfield.record.result import (
    SimulationResult,
    package_versions,
    trajectory_metadata,
)
from swarmfield.registry import INTEGRATORS, LAWS, VEHICLES
from swarmfield.runtime import stop_requested
from swarmfield.scenario.generators import SwarmArrays, build_swarm, target_array
from swarmfield.sensing.cells import CellList
from swarmfield.sensing.neighbourhood import k_nearest
from swarmfield.sensing.obstacles import ObstacleGeometry

__all__ = ["simulate", "simulate_batch", "preflight", "RESORT_EVERY"]

#: How often (steps) a loop that prefers its own agent order is asked for it again.
RESORT_EVERY = 50


def simulate(scn: Scenario, stream_to: str | None = None, observers: tuple = (), progress=None) -> SimulationResult:
    """Run one scenario. Same scenario, same result, bit for bit.

    ``stream_to``: write the kept samples (``recording``) to this Parquet
    file in chunks instead of holding them in memory; the result then holds
    no trajectory arrays, only the metrics of every step.
    ``observers``: more watchers of every sample (``update(samples)``, the
    :class:`~swarmfield.engine.progress.Observer` contract): a progress bar, a
    video's frame stream, a live view. They read the run and change nothing in it.
    ``progress``: a :class:`~swarmfield.engine.progress.Progress` advanced in simulated seconds.
    """
    if progress is not None:
        observers = (SimulatedTime(progress, "run", scn.duration), *observers)
    return simulate_batch(scn, stream_to=stream_to, observers=observers)[0]


def preflight(scn: Scenario, streamed: bool = False) -> RunEstimate:
    """Every check a run makes before its first step, without running it (``swarmfield validate``).

    The budget (steps, memory: :func:`~swarmfield.engine.budget.check_budget`), the swarm's
    generators, the closed loop (an engine that cannot run the law), the vehicle models (a start
    outside the envelope) and the metrics are all built as :func:`simulate_batch` builds them, with
    a record of no fields. Raises what the run would raise.
    """
    est = check_budget(scn, streamed=streamed)
    _build(scn, None, None, (), None)
    return est


class _NearestAlive:
    """True nearest neighbours when some agents may have vanished (NaN positions: nobody's neighbour)."""

    def nearest(self, x: np.ndarray) -> np.ndarray:
        return k_nearest(x, 1)[..., 0]


@dataclass
class _Run:
    """Everything a run built (:func:`_build`), and the state that the steps advance."""

    scn: Scenario
    ran: Scenario
    arrays: SwarmArrays
    loop: object
    plant: Plant | None
    method: object
    targets: TargetSchedule
    recorder: Recorder
    online: MetricSet | None
    observers: list
    truth: object
    obstacles: np.ndarray
    plan: object
    steps: int
    hold_every: int | None
    y: np.ndarray
    rng: np.random.Generator
    c: np.ndarray
    b: np.ndarray
    ids: np.ndarray | None = None
    inv: np.ndarray | None = None
    held: np.ndarray | None = None
    t_done: float | None = None
    versions: dict = field(default_factory=dict)


def _hold_every(scn: Scenario) -> int | None:
    """Steps per controller sample, or None for a loop closed at every integrator stage."""
    if scn.controller.sample_period is not None:
        return int(round(scn.controller.sample_period / scn.dt))
    law = LAWS.get(scn.controller.law, "controller.law")
    if law.holds_command(None if law.Params is None else law.Params.model_validate(scn.controller.params or {})):
        return 1  # solved once a step and held through it, as a velocity-level method is (laws.orca)
    if scn.sensing is not None:
        return 1  # frames arrive at samples: the controller is sampled, every step by default
    if _stateful_vehicles(scn):
        return 1  # a rigid body flies its own step under the command held over it (dynamics.vehicles.base)
    if scn.controller.safety != "none":
        # the filter keeps its barrier for a command held over its period (dt here): evaluated inside
        # the Runge-Kutta stages instead, the step's combination of its commands can leave the safe set
        return 1
    return None


def _stateful_vehicles(scn: Scenario) -> bool:
    """Whether some vehicle of ``scn`` has a state of its own (a rigid body: ``rotorpy``)."""
    return any(VEHICLES.get(spec.type, "swarm.vehicle.type").stateful for spec in scn.swarm.vehicles)


def _build(scn, positions, velocities, fields, stream_to, metrics=None) -> _Run:
    rng = np.random.default_rng(scn.seed)  # the run's one generator
    arrays = build_swarm(scn, rng)
    x0 = arrays.positions[None] if positions is None else np.asarray(positions, dtype=np.float64)
    v0 = arrays.velocities[None] if velocities is None else np.asarray(velocities, dtype=np.float64)
    if x0.ndim != 3 or x0.shape[2] != 3 or x0.shape != v0.shape or x0.shape[1] != arrays.n:
        raise ValueError(f"positions and velocities must both be (B, {arrays.n}, 3)")
    B, N, _ = x0.shape
    if fields is None:  # all: a rigid body's attitude and rotor speeds too where there is one
        fields = RECORDED_FIELDS + (BODY_FIELDS if _stateful_vehicles(scn) else ())
    fields = tuple(fields)
    unknown = set(fields) - set(RECORDED_FIELDS) - set(BODY_FIELDS)
    if unknown:
        raise ValueError(f"unknown recorded fields {sorted(unknown)}")

    def per_agent(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (B, N))

    obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
    geometry = ObstacleGeometry.of(scn.obstacles) if scn.shaped_obstacles else None
    velocity_targets = target_array(scn)  # (K, 3), or (K, N, 3) with a velocity per group
    if positions is None:  # the scenario's own start; a caller's arrays (a study's grid) are its own business
        warn_about_start(x0[0], arrays.security_distance, arrays.obstacle_clearance, obstacles, geometry)
    plan = formation_plan(scn, arrays.positions)
    formation = None if plan is None else FormationSchedule(plan)
    extra = {"geometry": geometry} if geometry is not None else {}
    if formation is not None:
        extra["formation"] = formation
    loop = make_loop(
        scn,
        security_distance=per_agent(arrays.security_distance),
        obstacle_clearance=per_agent(arrays.obstacle_clearance),
        max_acceleration=per_agent(arrays.max_acceleration),
        obstacles=obstacles,
        sensing_range=np.inf if scn.swarm.sensing_range is None else scn.swarm.sensing_range,
        **extra,
    )
    steps = step_count(scn.duration, scn.dt)
    ran = as_run(scn, loop)  # what the files say: auto resolved to the engine and search used
    versions = package_versions()
    rc = scn.recording
    recorder = Recorder(
        steps,
        B,
        N,
        fields,
        every=rc.every,
        agents=rc.agents,
        stream_to=stream_to,
        chunk_samples=rc.chunk_samples,
        metadata=trajectory_metadata(ran, versions, scn.seed),
    )
    observers: list = [recorder]
    online = truth = None
    if not fields or not (rc.every == 1 and rc.agents is None and stream_to is None):
        # the record is partial (or empty: a study keeps only the metrics): every registered metric
        # is accumulated on the fly instead
        online = MetricSet(
            MetricContext(
                B=B,
                N=N,
                dt=scn.dt,
                eps=scn.convergence_tolerance,
                targets=velocity_targets,
                scenario=scn,
                plan=plan,
                obstacles=obstacles,
                geometry=geometry,
                lyapunov=lyapunov_applies(scn),
            ),
            metrics,
        )
        observers.append(online)
        if (scn.swarm.sensing_range is not None or uses_sensing_loop(scn)) and N >= 2:
            truth = _NearestAlive() if scn.faults else CellList()  # the sensed neighbour is not always the nearest
    plant = None if scn.point_masses_in_still_air else Plant.of(scn, B, N, scn.dt, rng, v0)
    # (2, B, N, 3): positions then velocities; with a vehicle model, (3, B, N, 3) with the setpoints
    y = np.stack([x0, v0]) if plant is None else np.stack([x0, v0, v0])
    return _Run(
        scn=scn,
        ran=ran,
        arrays=arrays,
        loop=loop,
        plant=plant,
        method=INTEGRATORS.get(scn.integrator, "integrator"),
        targets=TargetSchedule(scn, velocity_targets, formation, B),
        recorder=recorder,
        online=online,
        observers=observers,
        truth=truth,
        obstacles=obstacles,
        plan=plan,
        steps=steps,
        hold_every=_hold_every(scn),
        y=y,
        rng=rng,
        c=np.array(per_agent(arrays.security_distance)),
        b=np.array(per_agent(arrays.obstacle_clearance)),
        versions=versions,
    )


def _reorder(run: _Run) -> None:
    """Let a loop that prefers another agent order have it; the state is kept permuted (``ids``)."""
    perm = run.loop.preferred_order(run.y[0])
    if perm is None:
        return
    run.y = np.ascontiguousarray(run.y[:, :, perm])
    run.held = None if run.held is None else run.held[:, perm]
    run.c, run.b = run.c[:, perm], run.b[:, perm]
    run.loop.permute(perm)
    if run.plant is not None:
        run.plant.permute(perm)
    for obs in run.observers:
        if hasattr(obs, "permute"):
            obs.permute(perm)
    run.truth = None if run.truth is None else type(run.truth)()
    run.ids = perm if run.ids is None else run.ids[perm]
    run.inv = np.argsort(run.ids)


def _check_finite(run: _Run, t: float, applied: np.ndarray, gone: np.ndarray | None) -> None:
    """Stop the run at the first command that is not finite, naming the agent, the time and the cause.

    Saturation bounds any infinite command to its direction (Eq. 2.40), so what is left is a NaN
    command (no direction: the law or the state has no value) or an infinite one with no
    ``swarm.max_acceleration``. Integrating either would fill the record with NaN and end in
    output that is not JSON; a vanished agent (a fault) has no command and is not checked.
    """
    # the sum is finite only if every command is (a NaN or inf carries through; a finite overflow
    # falls to the check per agent): one reduction, where the check per agent makes a mask as large
    # as the swarm at every step
    with np.errstate(invalid="ignore", over="ignore"):  # inf - inf is the NaN this looks for
        if np.isfinite(applied.sum()):
            return
    finite = np.isfinite(applied).all(axis=-1)
    if finite.all():
        return
    bad = ~finite if gone is None else ~finite & ~gone[None, :]
    if not bad.any():
        return
    b, i = (int(k) for k in np.argwhere(bad)[0])
    agent = i if run.ids is None else int(run.ids[i])
    where = f"agent {agent}" + (f" of swarm {b}" if applied.shape[0] > 1 else "")
    if np.isnan(applied[b, i]).any():
        cause = "the command is NaN (the law has no value at this state)"
    else:
        cause = "the command is infinite and swarm.max_acceleration does not bound it"
    raise DivergenceError(
        f"{where} at t = {t:.6g} s: {cause}; the run is stopped (bound the command, or lower the gains)"
    )


def _observe(run: _Run, n: int, t: float, now: StepInput, ev, applied, limited) -> None:
    nearest = ev.neighbour if run.truth is None else run.truth.nearest(run.y[0])
    sample = Samples.one(
        n,
        t,
        x=run.y[0],
        v=run.y[1],
        applied=applied,
        saturated=ev.active,
        neighbour=ev.neighbour,
        obstacle=ev.obstacle,
        V=ev.law.V,
        law=ev.law,
        target_index=now.target_index,
        v_target=now.v_target,
        nearest=nearest,
        c=run.c,
        b=run.b,
        ids=run.ids,
        inv=run.inv,
        filtered=ev.filtered,
        infeasible=ev.infeasible,
        limited=limited,
        failsafe=ev.failsafe,
        info_age=ev.info_age,
        jammed=ev.jammed,
        shortfall=ev.shortfall,
        **_body_state(run),
    )
    for obs in run.observers:
        obs.update(sample)


def _body_state(run: _Run) -> dict:
    """The rigid bodies' attitudes and rotor speeds now, for the sample (none without such vehicles)."""
    if run.plant is None or not run.plant.stateful:
        return {}
    q, rotor = run.plant.body_state(*run.y.shape[1:3])
    return {"attitude": q, "rotor_speeds": rotor}


def _step(run: _Run, now: StepInput, applied: np.ndarray, f0) -> None:
    """Advance ``run.y`` by one step from ``now.t`` under ``applied`` (the command evaluated at y)."""
    dt, method, plant, loop = run.scn.dt, run.method, run.plant, run.loop
    if plant is None and run.hold_every is None:
        run.y = loop.advance(method, run.y, dt, now, applied)  # the loop closed at every stage
        return
    if run.hold_every is None:

        def command(state):
            return loop.evaluate(state[0], state[1], now).applied
    else:

        def command(state):  # zero-order hold: the command is a constant of the step
            return applied

    if plant is None:
        run.y = method.step(
            lambda _t, st: np.stack([st[1], command(st)]), now.t, run.y, dt, f0=np.stack([run.y[1], applied])
        )
    else:
        before = run.y
        run.y = method.step(lambda _t, st: plant.rates(st, command(st)), now.t, run.y, dt, f0=f0)
        plant.after_step(run.y, run.rng, before, applied)


def _finish(run: _Run) -> list[SimulationResult]:
    run.recorder.close()
    scn, arrays, rc = run.scn, run.arrays, run.scn.recording
    stream_to = run.recorder.stream_to
    return [
        SimulationResult(
            t=run.recorder.times * scn.dt,
            **run.recorder.arrays(b),
            agents=None if rc.agents is None else np.asarray(rc.agents),
            record_every=rc.every,
            online=None if run.online is None else run.online.summary(b, run.ids),
            trajectory_file=None if stream_to is None else str(stream_to),
            mass=arrays.mass,
            security_distance=arrays.security_distance,
            obstacle_clearance=arrays.obstacle_clearance,
            max_acceleration=arrays.max_acceleration,
            obstacles=run.obstacles,
            targets=run.targets.velocities,
            k=scn.controller.k,
            dt=scn.dt,
            convergence_tolerance=scn.convergence_tolerance,
            scenario=run.ran,
            seed=scn.seed,
            versions=run.versions,
            formation=run.plan,
        )
        for b in range(run.y.shape[1])
    ]


def simulate_batch(
    scn: Scenario,
    positions: np.ndarray | None = None,
    velocities: np.ndarray | None = None,
    fields: tuple[str, ...] | None = None,
    stream_to: str | None = None,
    metrics: list[str] | None = None,
    observers: tuple = (),
) -> list[SimulationResult]:
    """Run B independent swarms that share ``scn``'s settings.

    Parameters
    ----------
    scn : the scenario (parameters, targets, obstacles, integration).
    positions, velocities : (B, N, 3) arrays, optional
        Initial states; default: the scenario's own swarm (B = 1).
    fields : names from :data:`~swarmfield.engine.recording.RECORDED_FIELDS`, optional
        Record only these (the others are ``None`` in the result); default
        all. A sweep that needs only distances records ``("positions",)``
        and saves most of the memory traffic; the trajectory is the same.
        ``()`` records nothing and keeps every metric on the fly (``result.online``):
        what a study needs, in memory that does not grow with the steps.
    stream_to : Parquet path (B = 1 only); see :func:`simulate`.
    metrics : names in :data:`~swarmfield.registry.METRICS`, optional
        With a partial or empty record, keep only these on the fly (default all): a study that
        needs two metrics of many runs does not pay for the others.
    observers : more watchers of every sample, after the recorder and the metrics (see :func:`simulate`).

    Returns
    -------
    list of B :class:`~swarmfield.record.result.SimulationResult`, in batch order.
    """
    batch = 1 if positions is None else int(np.shape(positions)[0])
    check_budget(scn, batch, streamed=stream_to is not None, fields=None if fields is None else tuple(fields))
    run = _build(scn, positions, velocities, fields, stream_to, metrics)
    run.observers.extend(observers)
    try:
        _steps(run)
    except KeyboardInterrupt as exc:  # Ctrl-C, or a stop the CLI asked for: close the stream, say how far
        run.recorder.close()  # the rows written so far are a valid Parquet file
        raise Interrupted(getattr(exc, "signum", 2), run.t_done) from None
    except BaseException:
        run.recorder.close()
        raise
    return _finish(run)


def _in_blocks(run: _Run) -> bool:
    """Whether the run's steps can go in compiled blocks (module doc, stage 3)."""
    velocities = run.targets.velocities
    return (
        getattr(run.loop, "run_steps", None) is not None
        and run.plant is None
        and run.hold_every == run.loop.block_hold  # closed at every stage, or held over each step
        and len(velocities) == 1  # one entry: v* (and a formation's shape) hold for the whole run
        and bool(np.isfinite(velocities).all())  # a velocity, not a waypoint's field
    )


def _steps_in_blocks(run: _Run) -> None:
    """Stages 2 and 3 a block of steps at a time: the same samples, from one compiled call each."""
    dt, B, N = run.scn.dt, run.y.shape[1], run.y.shape[2]
    block = max(1, min(BLOCK_SAMPLES, BLOCK_AGENT_SAMPLES // max(B * N, 1)))
    n = 0
    while n <= run.steps:
        if (signum := stop_requested()) is not None:  # as between steps: the block is the unit of work
            raise Interrupted(signum, run.t_done)
        S = min(block, run.steps + 1 - n)
        now = run.targets.now(n * dt, run.y[0])
        y, got = run.loop.run_steps(run.method, run.y, dt, now, S, step_last=n + S - 1 < run.steps, n0=n)
        ev = got.evaluation
        finite = np.isfinite(ev.applied).all(axis=(1, 2, 3))
        keep = S if finite.all() else int(np.argmin(finite))  # the samples before the first bad command
        if keep:
            cut = slice(0, keep)
            law = ev.law
            optional = {
                name: None if getattr(ev, name) is None else getattr(ev, name)[cut]
                for name in ("filtered", "infeasible", "jammed", "shortfall")
            }
            sample = Samples(
                n=np.arange(n, n + keep),
                t=np.arange(n, n + keep) * dt,
                x=got.x[cut],
                v=got.v[cut],
                applied=ev.applied[cut],
                saturated=ev.active[cut],
                neighbour=ev.neighbour[cut],
                obstacle=ev.obstacle[cut],
                V=law.V[cut],
                law=replace(
                    law, **{f: getattr(law, f)[cut] for f in ("acceleration", "V", "V_r", "V_o", "dV_r", "dV_o")}
                ),
                target_index=np.broadcast_to(now.target_index, (keep, B)),
                v_target=np.broadcast_to(now.v_target, (keep, *np.shape(now.v_target))),
                nearest=(ev.neighbour if run.truth is None else got.nearest)[cut],  # as _observe
                c=run.c,
                b=run.b,
                ids=run.ids,
                inv=run.inv,
                **optional,
            )
            for obs in run.observers:
                obs.update(sample)
            run.t_done = (n + keep - 1) * dt
        if keep < S:
            _check_finite(run, (n + keep) * dt, ev.applied[keep], None)  # raises, naming the agent and the time
        run.y = y
        n += S


def _steps(run: _Run) -> None:
    """Every step and sample of the run (stages 2 and 3)."""
    if _in_blocks(run):
        _steps_in_blocks(run)
        return
    scn = run.scn
    reorder = getattr(run.loop, "preferred_order", None) is not None
    dt = scn.dt
    governor = ThreadGovernor.for_run(run.y.shape[1] * run.y.shape[2])
    try:
        _each_step(run, reorder, dt, governor)
    finally:
        governor.close()


def _each_step(run: _Run, reorder: bool, dt: float, governor: ThreadGovernor) -> None:
    for n in range(run.steps + 1):
        if (signum := stop_requested()) is not None:  # SIGINT/SIGTERM through the CLI: stop between steps
            raise Interrupted(signum, run.t_done)
        governor.begin()
        if reorder and n % RESORT_EVERY == 0:
            _reorder(run)
        now, ev, gone, sampled = begin_step(run, n)
        if not end_step(run, n, now, ev, gone, sampled):
            break
        governor.end()


def begin_step(run: _Run, n: int) -> tuple[StepInput, object, np.ndarray | None, bool]:
    """The first half of step n: what is in force at t_n, and the loop evaluated there.

    Returns the step's input, the :class:`~swarmfield.engine.loop.Evaluation`, the vanished agents
    (or None without faults) and whether t_n is a controller sample. :func:`end_step` finishes the
    step; between the two a caller may replace the command (:mod:`swarmfield.engine.stepper`).
    """
    t = n * run.scn.dt
    now = run.targets.now(t, run.y[0])
    faults = getattr(run.loop, "faults", None)
    gone = None
    if faults is not None:
        gone = faults.active("vanish", t)
        if gone.any():
            run.y[:, :, gone] = np.nan  # vanished: no state from now on
    sampled = run.hold_every is not None and n % run.hold_every == 0
    if run.hold_every is not None and not sampled:
        now = replace(now, sampled=False)
    if run.scn.sensing is not None and sampled:
        run.loop.perceive(run.y[0], run.y[1], run.rng, now)
    return now, run.loop.evaluate(run.y[0], run.y[1], now), gone, sampled


def end_step(run: _Run, n: int, now: StepInput, ev, gone, sampled: bool, command: np.ndarray | None = None) -> bool:
    """The second half of step n: hold the command, observe the sample, integrate to t_{n+1}.

    ``command`` (B, N, 3), at a sample of a sampled loop, replaces the loop's own (a caller's
    policy); it is held until the next sample. Returns False after the run's last sample (no step).
    """
    if sampled:
        run.held = ev.applied if command is None else command
    applied = run.held if run.hold_every is not None else ev.applied
    t = n * run.scn.dt
    if run.hold_every is None or sampled:  # a held command was checked when it was made
        _check_finite(run, t, applied, gone)
    f0 = limited = None
    if run.plant is not None:
        f0, limited = run.plant.rates(run.y, applied, with_limited=True)  # once: the flag and the first stage
    _observe(run, n, t, now, ev, applied, limited)
    run.t_done = t
    if n == run.steps:
        return False
    del ev  # only ``applied`` is needed from here: keep one evaluation alive at a time
    _step(run, now, applied, f0)
    run.targets.advance(run.y, (n + 1) * run.scn.dt)
    return True

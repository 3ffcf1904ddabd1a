"""The simulator: the closed loop of one step, and the run that repeats it.

One evaluation of the closed loop, for every agent of every swarm at once
(design.md, "shape of one step"):

1. ``neighbour = search.nearest(x)``, ``obstacle = nearest_point(x, obstacles)``
2. ``out = law(Observation(...))``            desired u_i/m_i, V_i, ...
3. ``a, active = saturate_norm(out.acceleration, u_max/m)``   (Eq. 2.40)
4. ``y = integrator.step(rhs, t, y, dt)``     all agents together

With RK4 the whole of 1-3 is re-evaluated at each of the four stages, so the
neighbour can change inside a step just as it would in continuous time.

A *sampled* controller (``controller.sample_period``) instead evaluates 1-3
at multiples of the period and holds the acceleration constant in between
(zero-order hold), as an on-board computer at that rate would.

Targets change only at step boundaries: a ``converged`` trigger fires at the
first sample at which max_i |v_i - v*|^2 <= eps for the active target
(thesis-notes item 8) and, under a formation shape, the shape is held to
its tolerance (:mod:`swarmfield.formation`); a time trigger at the first
sample t_n >= after.

Batches: ``simulate_batch`` runs B independent swarms of the same size
together, as one (B, N, 3) array; agents of different swarms never see each
other. A batch result is bit-identical to running each swarm alone.

Engines (``controller.engine``): the numpy reference (:class:`ClosedLoop`),
or the compiled loops of :mod:`swarmfield.fused` (brute force for small
swarms; from 1,000 agents cell-list neighbours, with the state kept in
cell order for memory locality and un-permuted when recorded). All give the
same neighbours and agree to rounding.

Recording (``recording``, :mod:`swarmfield.recording`): which samples and
agents are kept, in memory or streamed to Parquet; when the record is
partial, :class:`~swarmfield.metrics.OnlineMetrics` sees every step instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .commands import current_targets
from .integrators import INTEGRATORS
from .law import LAWS, Evaluation, Observation, ThesisLaw, potential_settings
from .neighbours import SEARCHES, nearest_point
from .result import SimulationResult, package_versions
from .saturation import saturate_norm
from .scenario import Scenario
from .recording import RECORDED_FIELDS, Recorder
from .swarm import SwarmArrays, build_swarm, target_array

__all__ = ["simulate", "simulate_batch", "make_law", "make_loop", "ClosedLoop", "step_count"]


def make_law(scn: Scenario):
    """Build the law that ``scn.controller`` names, gains fixed."""
    ctl = scn.controller
    if ctl.law == "thesis":
        return ThesisLaw(k=ctl.k, chain_rule=ctl.chain_rule, **potential_settings(ctl))
    factory = LAWS[ctl.law]
    schema = getattr(factory, "Params", None)
    params = None if schema is None else schema.model_validate(ctl.params or {})
    if ctl.law == "orca":
        obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
        return factory(ctl, params, obstacles)
    return factory(ctl, params)


def uses_sensing_loop(scn: Scenario) -> bool:
    """Whether ``scn`` needs :class:`~swarmfield.sensed_loop.SensingLoop` (a neighbourhood law or a filter)."""
    ctl = scn.controller
    return ctl.law != "thesis" or ctl.safety != "none" or scn.sensing is not None or bool(scn.faults)


@dataclass(frozen=True)
class ClosedLoop:
    """Neighbour search, law and saturation, with the swarm's parameters.

    Parameters
    ----------
    law : callable Observation -> LawOutput
    search : object with ``nearest(positions) -> index``
    security_distance, obstacle_clearance, max_acceleration : (B, N)
    obstacles : (M, 3)
    sensing_range : m; a neighbour farther than this is not sensed (no repulsion).
    """

    law: object
    search: object
    security_distance: np.ndarray
    obstacle_clearance: np.ndarray
    max_acceleration: np.ndarray
    obstacles: np.ndarray
    sensing_range: float = np.inf
    saturate: object = saturate_norm
    geometry: object = None

    def evaluate(self, x: np.ndarray, v: np.ndarray, v_target: np.ndarray) -> Evaluation:
        """Evaluate at positions ``x`` and velocities ``v`` (B, N, 3); ``v_target`` (B, 1, 3)."""
        nbr = self.search.nearest(x)
        j = np.where(nbr >= 0, nbr, 0)[..., None]
        x_j = np.take_along_axis(x, j, axis=1)
        if np.isfinite(self.sensing_range):
            r = x - x_j
            nbr = np.where(np.einsum("bnk,bnk->bn", r, r) <= self.sensing_range**2, nbr, -1)
        has_j = nbr >= 0
        if self.geometry is not None:  # spheres, cylinders: the nearest surface point of the nearest obstacle
            surf = self.geometry.surface_points(x)
            oidx = np.argmin(self.geometry.distances(x), axis=2)
            has_o = oidx >= 0
            x_o = np.take_along_axis(surf, oidx[..., None, None], axis=2)[:, :, 0]
        else:
            oidx = nearest_point(x, self.obstacles)
            has_o = oidx >= 0
            if len(self.obstacles):
                x_o = self.obstacles[np.where(has_o, oidx, 0)]
            else:
                x_o = np.zeros_like(x)
        obs = Observation(
            x=x,
            v=v,
            v_target=v_target,
            x_j=x_j,
            v_j=np.take_along_axis(v, j, axis=1),
            has_j=has_j,
            c=self.security_distance,
            x_o=x_o,
            has_o=has_o,
            b=self.obstacle_clearance,
        )
        out = self.law(obs)
        applied, active = self.saturate(out.acceleration, self.max_acceleration)
        return Evaluation(applied, active, nbr, oidx, out)

    def advance(self, method, t: float, y: np.ndarray, dt: float, v_target: np.ndarray, applied: np.ndarray):
        """One step of ``method`` from ``y`` (2, B, N, 3), the loop closed at every stage.

        ``applied`` is the acceleration already evaluated at (t, y).
        """

        def rhs(_t, state):
            return np.stack([state[1], self.evaluate(state[0], state[1], v_target).applied])

        return method.step(rhs, t, y, dt, f0=np.stack([y[1], applied]))


#: From this many agents, ``engine: auto`` finds neighbours with the cell list (same answers).
CELL_LIST_FROM = 1000
#: How often (steps) a loop that prefers its own agent order is asked for it again.
RESORT_EVERY = 50


def fused_applies(scn: Scenario) -> bool:
    """Whether the compiled path (:mod:`swarmfield.fused`) can run ``scn``."""
    from .fused import family_code

    ctl = scn.controller
    search = ctl.neighbour_search
    if uses_sensing_loop(scn) or search not in ("brute_force", "cell_list") or scn.per_agent_targets:
        return False
    if not scn.point_masses_in_still_air or scn.shaped_obstacles:  # compiled: point masses, point obstacles
        return False
    if ctl.chain_rule != "exact" or ctl.saturation != "norm":  # readings kept for study, numpy only
        return False
    law = make_law(scn)
    return family_code(law.repulsive) is not None and family_code(law.obstacle) is not None


def make_loop(scn: Scenario, **params):
    """The closed loop for ``scn``: the fused path or the reference (``controller.engine``)."""
    engine = scn.controller.engine
    if uses_sensing_loop(scn) and engine != "fused":
        from .safety import SAFETY_FILTERS
        from .saturation import SATURATIONS
        from .sensed_loop import DEFAULT_NEIGHBOURS, SensingLoop

        ctl = scn.controller
        gains = ctl.cbf.model_dump()
        filter_k = gains.pop("neighbours")
        safety = None if ctl.safety == "none" else SAFETY_FILTERS[ctl.safety](
            **gains, period=ctl.sample_period or scn.dt)
        perception = None
        if scn.sensing is not None:
            from .perception import Perception

            perception = Perception(**scn.sensing.model_dump(), period=ctl.sample_period or scn.dt)
        faults = None
        if scn.faults:
            from .faults import FaultSchedule

            faults = FaultSchedule.of(scn.faults, scn.n_agents, scn.dt)
        return SensingLoop(law=make_law(scn), neighbours=ctl.neighbours or DEFAULT_NEIGHBOURS, safety=safety,
                           saturate=SATURATIONS[ctl.saturation], safety_neighbours=filter_k if safety else 0,
                           perception=perception, faults=faults, **params)  # fmt: skip
    if engine == "fused" or (engine == "auto" and fused_applies(scn)):
        if not fused_applies(scn):
            from .errors import ScenarioError

            raise ScenarioError(
                "controller.engine",
                "fused needs law 'thesis' without a safety filter, one target for all agents, neighbour_search 'brute_force' or 'cell_list', built-in "
                "potentials, chain_rule 'exact', saturation 'norm', point-mass vehicles and no wind",
            )
        from .fused import FusedCellLoop, FusedThesisLoop

        search = scn.controller.neighbour_search
        large = params["security_distance"].shape[1] >= CELL_LIST_FROM
        cls = FusedCellLoop if search == "cell_list" or (engine == "auto" and large) else FusedThesisLoop
        return cls(make_law(scn), **params)
    from .saturation import SATURATIONS

    search = scn.controller.neighbour_search
    if engine == "auto" and search == "brute_force" and params["security_distance"].shape[1] >= CELL_LIST_FROM:
        search = "cell_list"  # same answers, O(N) instead of O(N^2)
    return ClosedLoop(law=make_law(scn), search=SEARCHES[search](),
                      saturate=SATURATIONS[scn.controller.saturation], **params)  # fmt: skip


def step_count(duration: float, dt: float) -> int:
    """Number of steps: duration / dt, rounded up unless it is whole to 1e-9."""
    ratio = duration / dt
    return max(1, round(ratio) if abs(ratio - round(ratio)) <= 1e-9 * ratio else math.ceil(ratio))


def simulate(scn: Scenario, stream_to: str | None = None) -> SimulationResult:
    """Run one scenario. Same scenario, same result, bit for bit.

    ``stream_to``: write the kept samples (``recording``) to this Parquet
    file in chunks instead of holding them in memory; the result then holds
    no trajectory arrays, only the metrics of every step.
    """
    return simulate_batch(scn, stream_to=stream_to)[0]


def simulate_batch(
    scn: Scenario,
    positions: np.ndarray | None = None,
    velocities: np.ndarray | None = None,
    fields: tuple[str, ...] | None = None,
    stream_to: str | None = None,
) -> list[SimulationResult]:
    """Run B independent swarms that share ``scn``'s settings.

    Parameters
    ----------
    scn : the scenario (parameters, targets, obstacles, integration).
    positions, velocities : (B, N, 3) arrays, optional
        Initial states; default: the scenario's own swarm (B = 1).
    fields : names from :data:`RECORDED_FIELDS`, optional
        Record only these (the others are ``None`` in the result); default
        all. A sweep that needs only distances records ``("positions",)``
        and saves most of the memory traffic; the trajectory is the same.
    stream_to : Parquet path (B = 1 only); see :func:`simulate`.

    Returns
    -------
    list of B :class:`SimulationResult`, in batch order.
    """
    rng = np.random.default_rng(scn.seed)  # the run's one generator
    arrays: SwarmArrays = build_swarm(scn, rng)
    x0 = arrays.positions[None] if positions is None else np.asarray(positions, dtype=np.float64)
    v0 = arrays.velocities[None] if velocities is None else np.asarray(velocities, dtype=np.float64)
    if x0.ndim != 3 or x0.shape[2] != 3 or x0.shape != v0.shape or x0.shape[1] != arrays.n:
        raise ValueError(f"positions and velocities must both be (B, {arrays.n}, 3)")
    B, N, _ = x0.shape

    def per_agent(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (B, N))

    obstacles = np.array([o.position for o in scn.obstacles], dtype=np.float64).reshape(-1, 3)
    geometry = None
    if scn.shaped_obstacles:
        from .obstacles import ObstacleGeometry

        geometry = ObstacleGeometry.of(scn.obstacles)
    targets = target_array(scn)  # (K, 3), or (K, N, 3) with a velocity per group
    plan = schedule = None
    if any(t.formation is not None for t in scn.targets):
        from .formation import FormationSchedule, formation_plan

        plan = formation_plan(scn, arrays.positions)
        schedule = FormationSchedule(plan, np.zeros(B, dtype=np.int64))
    triggers = [t.after for t in scn.targets]
    loop = make_loop(
        scn,
        security_distance=per_agent(arrays.security_distance),
        obstacle_clearance=per_agent(arrays.obstacle_clearance),
        max_acceleration=per_agent(arrays.max_acceleration),
        obstacles=obstacles,
        sensing_range=np.inf if scn.swarm.sensing_range is None else scn.swarm.sensing_range,
        **({"geometry": geometry} if geometry is not None else {}),
        **({"formation": schedule} if schedule is not None else {}),
    )
    method = INTEGRATORS[scn.integrator]
    dt = scn.dt
    steps = step_count(scn.duration, dt)
    hold_every = None
    if scn.controller.sample_period is not None:
        hold_every = int(round(scn.controller.sample_period / dt))
    elif scn.sensing is not None:
        hold_every = 1  # frames arrive at samples: the controller is sampled, every step by default
    elif scn.controller.safety != "none":
        # the filter keeps its barrier for a command held over its period (dt here): evaluated inside
        # the Runge-Kutta stages instead, the step's combination of its commands can leave the safe set
        hold_every = 1

    S = steps + 1
    fields = RECORDED_FIELDS if fields is None else tuple(fields)
    unknown = set(fields) - set(RECORDED_FIELDS)
    if unknown:
        raise ValueError(f"unknown recorded fields {sorted(unknown)}")
    rc = scn.recording
    versions = package_versions()
    from .result import trajectory_metadata

    recorder = Recorder(steps, B, N, fields, every=rc.every, agents=rc.agents, stream_to=stream_to,
                        chunk_samples=rc.chunk_samples, metadata=trajectory_metadata(scn, versions, scn.seed))  # fmt: skip
    complete = rc.every == 1 and rc.agents is None and stream_to is None
    online = None
    if not complete:
        from .commands import OnlineCommandResponse
        from .metrics import OnlineMetrics, lyapunov_applies

        commands = OnlineCommandResponse(scn, plan, B, N, targets, scn.convergence_tolerance, dt)
        fault_watch = None
        if scn.faults:
            from .metrics import OnlineFaultResponse

            fault_watch = OnlineFaultResponse(scn.faults, N, B, dt, scn.convergence_tolerance, len(targets) - 1)
        online = OnlineMetrics(B, N, arrays.security_distance, arrays.obstacle_clearance, obstacles, targets,
                               scn.convergence_tolerance, dt, lyapunov=lyapunov_applies(scn), geometry=geometry,
                               commands=commands, faults=fault_watch)  # fmt: skip
        truth = None
        if (scn.swarm.sensing_range is not None or uses_sensing_loop(scn)) and N >= 2:  # the sensed neighbour is not always the nearest
            from .cells import CellList

            truth = _NearestAlive() if scn.faults else CellList()

    plant = None if scn.point_masses_in_still_air else _Plant.of(scn, B, N, dt, rng, v0)
    # (2, B, N, 3): positions then velocities; with a vehicle model, (3, B, N, 3) with the multirotor setpoints
    y = np.stack([x0, v0]) if plant is None else np.stack([x0, v0, v0])
    tidx = np.zeros(B, dtype=np.int64)
    eps = scn.convergence_tolerance
    held = None
    # A loop may prefer the agents in another order (memory locality); the
    # state is then kept permuted and un-permuted when recorded. ``ids``
    # maps internal index -> agent index; the results do not change.
    reorder = getattr(loop, "preferred_order", None)
    ids, inv = None, None
    for n in range(S):
        t = n * dt
        if reorder is not None and n % RESORT_EVERY == 0:
            perm = reorder(y[0])
            if perm is not None:
                y = np.ascontiguousarray(y[:, :, perm])
                held = None if held is None else held[:, perm]
                loop.permute(perm)
                if online is not None:
                    online.permute(perm)
                    truth = None if truth is None else type(truth)()
                ids = perm if ids is None else ids[perm]
                inv = np.argsort(ids)
        if schedule is not None:
            schedule.active = tidx
        v_target = current_targets(scn, targets, tidx, _centres(schedule, y[0]))
        faults = getattr(loop, "faults", None)
        if faults is not None:
            faults.t = t
            gone = faults.active("vanish")
            if gone.any():
                y[:, :, gone] = np.nan  # vanished: no state from now on
        if scn.sensing is not None and n % hold_every == 0:
            loop.perceive(y[0], y[1], rng)
        ev = loop.evaluate(y[0], y[1], v_target)
        if hold_every is not None and n % hold_every == 0:
            held = ev.applied
        applied = held if hold_every is not None else ev.applied
        if plant is not None:
            f0, limited = plant.rates(y, applied, with_limited=True)  # once: the flag and the first stage
            ev = replace(ev, limited=limited)
        if recorder.wants(n):
            recorder.record(n, t, y, ev, applied, tidx, ids, inv)
        if online is not None:
            nearest = ev.neighbour if truth is None else truth.nearest(y[0])
            online.update(n, t, y[0], y[1], applied, ev.active, ev.neighbour, nearest, ev.obstacle, ev.law.V, tidx, ids,
                          ev.filtered, ev.infeasible, ev.limited, ev.failsafe, v_target)  # fmt: skip
        if n == steps:
            break
        del ev  # only ``applied`` is needed from here: keep one evaluation alive at a time

        if plant is not None:
            if hold_every is None:
                def rhs(_t, state):
                    return plant.rates(state, loop.evaluate(state[0], state[1], v_target).applied)
            else:
                def rhs(_t, state, a=applied):
                    return plant.rates(state, a)
            y = method.step(rhs, t, y, dt, f0=f0)
            plant.after_step(y, rng)
        elif hold_every is None:
            y = loop.advance(method, t, y, dt, v_target, applied)
        else:
            # Zero-order hold: the acceleration is a constant of the step.
            def rhs(_t, state, a=applied):
                return np.stack([state[1], a])

            y = method.step(rhs, t, y, dt, f0=np.stack([y[1], applied]))
        formed = None if plan is None else (lambda b, x=y[0], k=tidx: _formed(plan, x[b], int(k[b])))
        tidx = _next_targets(tidx, y[1], current_targets(scn, targets, tidx, _centres(schedule, y[0])), len(targets),
                             triggers, (n + 1) * dt, eps, formed)  # fmt: skip

    recorder.close()
    results = []
    for b in range(B):
        results.append(
            SimulationResult(
                t=recorder.times * dt,
                **recorder.arrays(b),
                agents=None if rc.agents is None else np.asarray(rc.agents),
                record_every=rc.every,
                online=None if online is None else online.summary(b, ids),
                trajectory_file=None if stream_to is None else str(stream_to),
                mass=arrays.mass,
                security_distance=arrays.security_distance,
                obstacle_clearance=arrays.obstacle_clearance,
                max_acceleration=arrays.max_acceleration,
                obstacles=obstacles,
                targets=targets,
                k=scn.controller.k,
                dt=dt,
                convergence_tolerance=eps,
                scenario=scn,
                seed=scn.seed,
                versions=versions,
                formation=plan,
            )
        )
    return results


class _NearestAlive:
    """True nearest neighbours when some agents may have vanished (NaN positions: nobody's neighbour)."""

    def nearest(self, x: np.ndarray) -> np.ndarray:
        from .sensing import k_nearest

        return k_nearest(x, 1)[..., 0]


@dataclass
class _Plant:
    """Vehicle models and wind around the loop (:mod:`swarmfield.vehicles`, :mod:`swarmfield.wind`)."""

    vehicles: object
    wind: object

    @classmethod
    def of(cls, scn: Scenario, B: int, N: int, dt: float, rng: np.random.Generator, v0: np.ndarray):
        from .swarm import vehicle_arrays
        from .vehicles import KINDS
        from .wind import make_wind

        veh = vehicle_arrays(scn)
        wind = make_wind(scn.wind, B, N, dt, rng) if scn.wind is not None else None
        fw = veh.kind == KINDS["fixed_wing"]
        if fw.any():
            w0 = np.zeros(3) if scn.wind is None else np.asarray(scn.wind.velocity)
            air = v0[:, fw] - w0
            speed = np.linalg.norm(air, axis=-1)
            bad = (speed < veh.v_min[fw] - 1e-9) | (speed > veh.v_max[fw] + 1e-9) | (np.abs(air[..., 2]) > veh.climb_max[fw] + 1e-9)
            if bad.any():
                from .errors import ScenarioError

                b, k = np.argwhere(bad)[0]
                i = int(np.flatnonzero(fw)[k])
                where = "swarm.velocities" if scn.swarm.velocities is not None else "swarm.formation"
                raise ScenarioError(where, f"agent {i}, a fixed wing, starts at air speed {speed[b, k]:.4g} m/s and "
                                    f"climb rate {air[b, k, 2] + 0.0:.4g} m/s: outside [{veh.v_min[i]:g}, {veh.v_max[i]:g}] m/s "
                                    f"and |climb| <= {veh.climb_max[i]:g} m/s (air speed is the velocity less the wind)")  # fmt: skip
        return cls(veh, wind)

    def _wind_now(self):
        return np.zeros(3) if self.wind is None else self.wind.now()

    def rates(self, state: np.ndarray, a: np.ndarray, with_limited: bool = False):
        """The state's rate under commands ``a``; with ``with_limited``, also the vehicle-limit flags."""
        from .vehicles import vehicle_rates

        v_dot, s_dot, limited = vehicle_rates(a, state[1], state[2], self._wind_now(), self.vehicles)
        rate = np.stack([state[1], v_dot, s_dot])
        return (rate, limited) if with_limited else rate

    def after_step(self, y: np.ndarray, rng: np.random.Generator) -> None:
        """At the step boundary (in place): fixed wings back inside their envelope (a step
        can overshoot it by a_max dt), then the gusts' change, which carries every vehicle."""
        from .vehicles import project_envelope

        y[1] = project_envelope(y[1], self._wind_now(), self.vehicles)
        if self.wind is not None:
            change = self.wind.step(rng)
            if change is not None:
                y[1] += change


def _centres(schedule, x: np.ndarray) -> np.ndarray:
    """Where each agent's waypoint field is read: its own position, or its estimate of the formation's centre."""
    return x if schedule is None else schedule.centre_estimates(x)


def _formed(plan, x: np.ndarray, k: int) -> bool:
    """Whether positions ``x`` (N, 3) hold the shape in force under entry k to its tolerance (or no shape is)."""
    if not plan.has_shape[k]:
        return True
    from .formation import shape_error

    return bool(shape_error(x[None], np.array([k]), plan)[0] <= plan.tolerance[k])


def _next_targets(tidx, v, v_target, count, triggers, t_next, eps, formed=None):
    """Advance each swarm's target index at a step boundary (see module doc); ``v_target`` is v* now;
    ``formed(b)``: whether swarm b holds its formation shape (a ``converged`` trigger waits for it too)."""
    tidx = tidx.copy()
    last = count - 1
    for b in np.flatnonzero(tidx < last):
        trig = triggers[tidx[b] + 1]
        if trig == "converged":
            e = v[b] - v_target[b]
            ee = np.einsum("nk,nk->n", e, e)
            if np.max(np.where(np.isnan(ee), 0.0, ee), initial=0.0) <= eps and (formed is None or formed(b)):
                tidx[b] += 1
        elif t_next >= trig - 1e-12:
            tidx[b] += 1
    return tidx

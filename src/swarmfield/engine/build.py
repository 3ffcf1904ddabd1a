"""Building a run's closed loop from a scenario: the law, the filter, perception, faults, the engine."""

from __future__ import annotations

import numpy as np

from swarmfield.config.swarm import VehicleSpec
from swarmfield.dynamics.faults import FaultSchedule
from swarmfield.engine.fused import FusedCellLoop, FusedThesisLoop, family_code
from swarmfield.engine.loop import ClosedLoop
from swarmfield.engine.sensed import DEFAULT_NEIGHBOURS, SensingLoop
from swarmfield.errors import ScenarioError
from swarmfield.laws.base import runs_fused
from swarmfield.registry import LAWS, SAFETY_FILTERS, SATURATIONS, SEARCHES, VEHICLES
from swarmfield.safety.jams import JamMonitor
from swarmfield.safety.saturation import saturate_component, saturate_norm
from swarmfield.sensing.perception import Perception

__all__ = ["make_law", "make_loop", "as_run", "uses_sensing_loop", "fused_applies", "CELL_LIST_FROM"]

#: From this many agents, ``engine: auto`` finds neighbours with the cell list (same answers).
CELL_LIST_FROM = 1000


def make_law(scn):
    """The law that ``scn.controller`` names, gains fixed (:class:`swarmfield.laws.base.Law`)."""
    ctl = scn.controller
    law = LAWS.get(ctl.law, "controller.law")
    params = None if law.Params is None else law.Params.model_validate(ctl.params or {})
    return law.from_scenario(scn, params)


def uses_sensing_loop(scn) -> bool:
    """Whether ``scn`` needs :class:`~swarmfield.engine.sensed.SensingLoop` (a neighbourhood law, a
    filter, imperfect sensing or faults)."""
    ctl = scn.controller
    law = LAWS.get(ctl.law, "controller.law")
    return law.senses != "nearest" or ctl.safety != "none" or scn.sensing is not None or bool(scn.faults)


def fused_applies(scn) -> bool:
    """Whether the compiled path (:mod:`swarmfield.engine.fused`) can run ``scn``."""
    ctl = scn.controller
    if not runs_fused(LAWS.get(ctl.law, "controller.law")):  # the law declares its fused form (``Law.fused``)
        return False
    if uses_sensing_loop(scn) or scn.has_waypoints:  # per-group velocities run compiled
        return False
    if ctl.neighbour_search not in ("brute_force", "cell_list"):
        return False
    if scn.shaped_obstacles:  # compiled: point obstacles (any vehicles and wind: the plant runs around the law)
        return False
    builtin = {"norm": saturate_norm, "component": saturate_component}
    if builtin.get(ctl.saturation) is None or SATURATIONS.get(ctl.saturation) is not builtin[ctl.saturation]:
        return False  # a user's saturation runs on the reference path
    law = make_law(scn)
    return family_code(law.repulsive) is not None and family_code(law.obstacle) is not None


def _perception(scn, period: float, ids: np.ndarray) -> Perception:
    """The frames of ``scn.sensing``; behind the robust filter the failsafe brakes on information
    older than the declared latency bound (the filter never acts on what it cannot bound)."""
    sensing = scn.sensing.model_dump(exclude={"bounds"})
    if not scn.robust_filter:
        sensing["failsafe"] = sensing["failsafe"] or "hold"
    else:
        sensing["failsafe"] = "brake"
        latency = scn.sensing.declared_bounds()[2]
        if latency is not None:
            timeout = sensing["timeout"]
            sensing["timeout"] = latency if timeout is None else min(timeout, latency)
    return Perception(**sensing, period=period, ids=ids)


def _jams(scn, period: float) -> JamMonitor:
    """Jam detection behind the filter (``controller.cbf.jam``), fresh for each run."""
    jam = scn.controller.cbf.jam
    return JamMonitor(**jam.model_dump(), eps=scn.convergence_tolerance, period=period)


def _sensing_loop(scn, params: dict) -> SensingLoop:
    ctl = scn.controller
    period = ctl.sample_period or scn.dt
    safety = None if ctl.safety == "none" else SAFETY_FILTERS.get(ctl.safety, "controller.safety").from_scenario(scn)
    ids = np.arange(scn.n_agents) if scn.swarm.ids is None else np.asarray(scn.swarm.ids, dtype=np.int64)
    perception = None if scn.sensing is None else _perception(scn, period, ids)
    faults = FaultSchedule.of(scn.faults, scn.n_agents, scn.dt) if scn.faults else None
    return SensingLoop(
        law=make_law(scn),
        neighbours=ctl.neighbours or DEFAULT_NEIGHBOURS,
        safety=safety,
        saturate=SATURATIONS.get(ctl.saturation, "controller.saturation"),
        safety_neighbours=ctl.cbf.neighbours if safety else 0,
        perception=perception,
        faults=faults,
        jams=_jams(scn, period) if safety else None,
        compiled=ctl.engine != "reference",
        reorder=not scn.per_agent_targets,  # per-agent targets arrive in agent order
        filter_max_speed=ctl.cbf.max_speed,
        filter_capacity=ctl.cbf.capacity,
        **params,
    )


def make_loop(scn, **params):
    """The closed loop for ``scn``: the sensed loop, the fused path or the reference (``controller.engine``).

    ``params``: the per-agent arrays (B, N) ``security_distance``, ``obstacle_clearance`` and
    ``max_acceleration``, ``obstacles`` (M, 3), ``sensing_range``, and optionally ``geometry``
    (shaped obstacles) and ``formation`` (a :class:`~swarmfield.laws.shapes.FormationSchedule`).
    """
    engine = scn.controller.engine
    if uses_sensing_loop(scn) and engine != "fused":
        return _sensing_loop(scn, params)
    large = params["security_distance"].shape[1] >= CELL_LIST_FROM
    search = scn.controller.neighbour_search
    if engine == "fused" or (engine == "auto" and fused_applies(scn)):
        if not fused_applies(scn):
            raise ScenarioError(
                "controller.engine",
                "fused needs a law with a fused form (thesis) without a safety filter, velocity targets (not waypoints), neighbour_search "
                "'brute_force' or 'cell_list', built-in potentials, saturation 'norm' or 'component' "
                "and point obstacles",
            )
        if search == "cell_list" or (engine == "auto" and large):
            return FusedCellLoop(
                make_law(scn), reorder=not scn.per_agent_targets, saturation=scn.controller.saturation, **params
            )
        return FusedThesisLoop(make_law(scn), saturation=scn.controller.saturation, **params)
    if engine == "auto" and search == "brute_force" and large:
        search = "cell_list"  # same answers, O(N) instead of O(N^2)
    return ClosedLoop(
        law=make_law(scn),
        search=SEARCHES.get(search, "controller.neighbour_search")(),
        saturate=SATURATIONS.get(scn.controller.saturation, "controller.saturation"),
        **params,
    )


def as_run(scn, loop):
    """``scn`` with ``controller.engine`` and ``neighbour_search`` as ``loop`` runs them (``auto`` resolved).

    Written to ``scenario.yaml`` and the trajectory's metadata, so a run's files say what ran (a
    10^6-agent ``auto`` run uses the cell list and the fused path); running the written scenario
    gives the same trajectory, since every engine and search finds the same neighbours.
    """
    ctl = scn.controller
    if isinstance(loop, (FusedCellLoop, FusedThesisLoop)):
        engine, search = "fused", "cell_list" if isinstance(loop, FusedCellLoop) else "brute_force"
    elif isinstance(loop, ClosedLoop):
        engine = "reference"
        search = next((name for name, cls in SEARCHES.items() if type(loop.search) is cls), ctl.neighbour_search)
    elif loop.kernel is not None:  # the sensed loop with the compiled law: auto runs it again
        engine, search = ctl.engine, ctl.neighbour_search
    else:  # the sensed loop (numpy): its search is the scenario's own
        engine, search = "reference", ctl.neighbour_search
    scn = _recorded_vehicles(scn)
    if (engine, search) == (ctl.engine, ctl.neighbour_search):
        return scn
    return scn.model_copy(update={"controller": ctl.model_copy(update={"engine": engine, "neighbour_search": search})})


def _recorded_vehicles(scn):
    """``scn`` with each vehicle's parameters as its model records them (``VehicleModel.recorded``:
    RotorPy's ``form`` written out, so that the files say which form ran)."""
    specs = scn.swarm.vehicles
    done = [VehicleSpec(type=v.type, **VEHICLES.get(v.type, "swarm.vehicle").recorded(v.params)) for v in specs]
    if all(d.params == v.params for d, v in zip(done, specs, strict=True)):
        return scn
    vehicle = done if isinstance(scn.swarm.vehicle, list) else done[0]
    return scn.model_copy(update={"swarm": scn.swarm.model_copy(update={"vehicle": vehicle})})

"""Checks of a validated scenario that need more than one field, or the registries.

Each named component (law, vehicle, safety filter and its form) is looked up in its
registry and given its own ``check``: what belongs to one component lives in its file.
"""

from __future__ import annotations

from pydantic import ValidationError

from swarmfield.config.mission import Target
from swarmfield.config.scenario import Scenario
from swarmfield.errors import ScenarioError
from swarmfield.registry import (
    INTEGRATORS,
    LAWS,
    POTENTIALS,
    SAFETY_FILTERS,
    SAFETY_FORMS,
    SATURATIONS,
    SEARCHES,
    VEHICLES,
)
from swarmfield.scenario.messages import nested_error
from swarmfield.scenario.start_file import read_start

__all__ = ["check", "vehicle_params"]


def vehicle_params(spec, where: str):
    """The registered model of a vehicle spec (``swarm.vehicle``) and its validated ``Params``,
    checked by the model; errors named under ``where``."""
    model = VEHICLES.get(spec.type, f"{where}.type")
    if model.Params is None:  # a model without parameters (as a law without Params)
        if spec.params:
            raise ScenarioError(f"{where}.{next(iter(spec.params))}", f"{spec.type} takes no parameters")
        model.check(None, where)
        return model, None
    try:
        params = model.Params.model_validate(spec.params)
    except ValidationError as err:
        raise nested_error(where, err) from None
    model.check(params, where)
    return model, params


def _check_robust(scn: Scenario) -> None:
    """The robust filter's preconditions: the backup form, a failsafe that brakes."""
    ctl = scn.controller
    if ctl.cbf.robust and ctl.safety != "none":  # without a filter the key has nothing to act on, like its siblings
        if ctl.cbf.form != "backup":
            raise ScenarioError(
                "controller.cbf.robust", f"only the backup form has a robust version, not {ctl.cbf.form!r}"
            )
        if scn.sensing is None:
            raise ScenarioError("controller.cbf.robust", "needs a sensing block: there is no error to be robust to")
    if scn.robust_filter and scn.sensing.failsafe == "hold":
        raise ScenarioError(
            "sensing.failsafe",
            "the robust safety filter brakes on information older than its bound; hold would override it "
            "(use brake, or leave it unset)",
        )


def check(scn: Scenario) -> Scenario:
    """Checks that need more than one field, or the registries; then each named component's own."""
    if scn.dt > scn.duration:
        raise ScenarioError("dt", f"must not exceed duration ({scn.dt} > {scn.duration})")
    INTEGRATORS.get(scn.integrator, "integrator")
    ctl = scn.controller
    law = LAWS.get(ctl.law, "controller.law")
    SEARCHES.get(ctl.neighbour_search, "controller.neighbour_search")
    SATURATIONS.get(ctl.saturation, "controller.saturation")
    SAFETY_FORMS.get(ctl.cbf.form, "controller.cbf.form")
    if ctl.params is not None:
        if law.Params is None:
            raise ScenarioError("controller.params", f"law {ctl.law!r} takes no params")
        try:
            law.Params.model_validate(ctl.params)
        except ValidationError as err:
            raise nested_error("controller.params", err) from None
    for key in ("repulsive", "obstacle"):
        spec = getattr(ctl, key)
        if spec is not None:
            POTENTIALS.get(spec.type, f"controller.{key}.type")
    if ctl.safety != "none":
        if ctl.safety not in SAFETY_FILTERS:
            known = ", ".join(["none", *SAFETY_FILTERS.names()])
            raise ScenarioError("controller.safety", f"unknown safety filter {ctl.safety!r} (known: {known})")
        SAFETY_FILTERS.get(ctl.safety).check(scn)
    if ctl.sample_period is not None:
        ratio = ctl.sample_period / scn.dt
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ScenarioError("controller.sample_period", f"must be a whole multiple of dt ({scn.dt})")

    sw = scn.swarm
    has_formation = sw.formation is not None
    has_arrays = sw.positions is not None or sw.velocities is not None
    if sum((has_formation, has_arrays, sw.start is not None)) != 1:
        raise ScenarioError(
            "swarm", "give one of formation, positions and velocities, or start (a file), not several or none"
        )
    if sw.start is not None:
        sw._start = read_start(sw.start)
    if sw.start is not None:
        pass  # read and checked by read_start
    elif has_formation:
        fm = sw.formation
        keys = [k for k in ("ring", "random", "lattice", "groups") if getattr(fm, k) is not None]
        if len(keys) != 1:
            raise ScenarioError("swarm.formation", "needs exactly one of ring, random, lattice, groups")
        for gi, g in enumerate(fm.groups or []):
            if sum(getattr(g, k) is not None for k in ("ring", "random", "lattice")) != 1:
                raise ScenarioError(f"swarm.formation.groups[{gi}]", "needs exactly one of ring, random, lattice")
    else:
        if sw.positions is None or sw.velocities is None:
            missing = "positions" if sw.positions is None else "velocities"
            raise ScenarioError(f"swarm.{missing}", "required with explicit arrays")
        if len(sw.positions) == 0:
            raise ScenarioError("swarm.positions", "needs at least one agent")
        if len(sw.velocities) != len(sw.positions):
            raise ScenarioError(
                "swarm.velocities", f"has {len(sw.velocities)} entries for {len(sw.positions)} positions"
            )
        seen: dict[tuple[float, ...], int] = {}
        for i, pos in enumerate(sw.positions):
            key = tuple(pos)
            if key in seen:
                raise ScenarioError("swarm.positions", f"agents {seen[key]} and {i} coincide at {pos}")
            seen[key] = i
    n = scn.n_agents
    if isinstance(sw.vehicle, list):
        groups = sw.formation.groups if sw.formation is not None else None
        if groups is None or len(groups) != len(sw.vehicle):
            have = "no formation groups" if groups is None else f"{len(groups)} formation groups"
            raise ScenarioError("swarm.vehicle", f"a list gives one vehicle per formation group; there are {have}")
    bound = sw.max_acceleration
    bound = float("inf") if bound is None else float(max(bound) if isinstance(bound, list) else bound)
    for i, veh in enumerate(sw.vehicles):
        where = f"swarm.vehicle[{i}]" if isinstance(sw.vehicle, list) else "swarm.vehicle"
        model, params = vehicle_params(veh, where)
        model.check_command(params, bound, where)
    if scn.wind is not None and scn.wind.gusts is not None and any(g < 0 for g in scn.wind.gusts.intensity):
        raise ScenarioError("wind.gusts.intensity", "must be >= 0 on every axis")
    owner: dict[int, int] = {}
    for i, fault in enumerate(scn.faults):
        where = f"faults[{i}]"
        again = [a for a in fault.agents if a in owner]
        if again:
            raise ScenarioError(
                f"{where}.agents", f"agent {again[0]} already has a fault (faults[{owner[again[0]]}]): one per agent"
            )
        owner.update({a: i for a in fault.agents})
        bad = [a for a in fault.agents if a >= scn.n_agents]
        if bad:
            raise ScenarioError(f"{where}.agents", f"agent {bad[0]} does not exist ({scn.n_agents} agents, 0-based)")
        if len(set(fault.agents)) != len(fault.agents):
            raise ScenarioError(f"{where}.agents", "lists an agent twice")
        if fault.at > scn.duration:
            raise ScenarioError(f"{where}.at", f"is after the end of the run ({scn.duration:g} s)")
        needs = {"stuck": ("acceleration",), "bias": ("position_bias", "velocity_bias")}.get(fault.kind, ())
        for key in ("acceleration", "position_bias", "velocity_bias"):
            if getattr(fault, key) is not None and key not in needs:
                raise ScenarioError(f"{where}.{key}", f"does not apply to a {fault.kind} fault")
        if fault.kind == "stuck" and fault.acceleration is None:
            raise ScenarioError(f"{where}.acceleration", "a stuck actuator needs the acceleration it is stuck at")
        if fault.kind == "bias" and fault.position_bias is None and fault.velocity_bias is None:
            raise ScenarioError(f"{where}", "a sensor bias needs position_bias or velocity_bias")
    vanished_at_start = {a for f in scn.faults if f.kind == "vanish" and f.at == 0.0 for a in f.agents}
    if scn.faults and len(vanished_at_start) == scn.n_agents:
        raise ScenarioError("faults", "every agent vanishes at t = 0: there is nothing to simulate")
    if scn.sensing is not None and scn.sensing.latency > 0:
        period = ctl.sample_period or scn.dt
        if scn.sensing.latency * period >= scn.duration:
            raise ScenarioError(
                "sensing.latency",
                f"{scn.sensing.latency} samples of {period:g} s is as long as the run ({scn.duration:g} s): "
                "no information would ever arrive",
            )
    _check_robust(scn)
    if sw.ids is not None:
        if len(sw.ids) != n:
            raise ScenarioError("swarm.ids", f"has {len(sw.ids)} entries for {n} agents")
        if len(set(sw.ids)) != n:
            raise ScenarioError("swarm.ids", "gives two agents the same id")
    for key in ("mass", "security_distance", "obstacle_clearance", "max_acceleration"):
        value = getattr(sw, key)
        if isinstance(value, list) and len(value) != n:
            raise ScenarioError(f"swarm.{key}", f"has {len(value)} entries for {n} agents")

    if scn.recording.agents is not None:
        agents = scn.recording.agents
        if not agents:
            raise ScenarioError("recording.agents", "must not be empty (omit it to record every agent)")
        if max(agents) >= n:
            raise ScenarioError("recording.agents", f"agent {max(agents)} does not exist ({n} agents, 0-based)")
        if len(set(agents)) != len(agents):
            raise ScenarioError("recording.agents", "lists an agent twice")

    for i, ob in enumerate(scn.obstacles):
        if ob.shape == "point" and ob.radius is not None:
            raise ScenarioError(f"obstacles[{i}].radius", "a point has no radius (use shape: sphere or cylinder)")
        if ob.shape != "point" and ob.radius is None:
            raise ScenarioError(f"obstacles[{i}].radius", f"a {ob.shape} needs a radius")
        if ob.height is not None and ob.shape != "cylinder":
            raise ScenarioError(f"obstacles[{i}].height", "only a cylinder has a height")
    label, after_key = "targets", "after"
    if scn.commands:
        if scn.targets:
            raise ScenarioError("commands", "give targets or commands, not both")
        label, after_key = "commands", "at"
        if scn.commands[0].at != 0.0:
            raise ScenarioError("commands[0].at", "the first command applies from t = 0")
        # the timeline runs on the targets' machinery: command i is target i; a command that
        # gives only a formation keeps the motion target of the one before
        motion = ("velocity", "groups", "waypoint")
        targets = []
        for i, c in enumerate(scn.commands):
            given = {k: getattr(c, k) for k in motion if getattr(c, k) is not None}
            if i > 0 and not given and c.formation is not None:
                given = {k: getattr(targets[-1], k) for k in motion}
            targets.append(
                Target(
                    **given,
                    formation=c.formation,
                    after=None if i == 0 else (c.at if c.at == "converged" else (c.at or None)),
                )
            )
        scn.targets = targets
        for i, c in enumerate(scn.commands[1:], start=1):
            if c.at == 0.0:
                raise ScenarioError(f"commands[{i}].at", "only the first command applies from t = 0")
    if not scn.targets:
        raise ScenarioError("targets", "required: a list of targets, or a commands timeline")
    for i, tgt in enumerate(scn.targets):
        if sum(x is not None for x in (tgt.velocity, tgt.groups, tgt.waypoint)) != 1:
            raise ScenarioError(f"{label}[{i}]", "needs exactly one of velocity, groups, waypoint")
        if tgt.groups is not None:
            groups = sw.formation.groups if sw.formation is not None else None
            if groups is None:
                raise ScenarioError(f"{label}[{i}].groups", "needs swarm.formation.groups")
            if len(tgt.groups) != len(groups):
                raise ScenarioError(
                    f"{label}[{i}].groups", f"has {len(tgt.groups)} velocities for {len(groups)} groups"
                )
    given = [i for i, t in enumerate(scn.targets) if t.formation is not None]
    if given and not law.needs_formation:
        holders = ", ".join(repr(n) for n, cls in LAWS.items() if cls.needs_formation)
        raise ScenarioError(
            f"{label}[{given[0]}].formation", f"is held by controller.law {holders} only (law is {ctl.law!r})"
        )
    if scn.targets[0].after is not None:
        raise ScenarioError("targets[0].after", "the first target applies from t = 0; remove 'after'")
    law.check(scn)  # the law's own checks, once the targets are known
    last_time = 0.0
    for i, tgt in enumerate(scn.targets[1:], start=1):
        if isinstance(tgt.after, float):
            if tgt.after <= last_time:
                raise ScenarioError(f"{label}[{i}].{after_key}", "times must increase along the list")
            if tgt.after >= scn.duration:
                raise ScenarioError(
                    f"{label}[{i}].{after_key}",
                    f"is at or after the end of the run ({scn.duration:g} s): it never acts",
                )
            last_time = tgt.after
        elif tgt.after is None:
            raise ScenarioError(f"{label}[{i}].{after_key}", "required: a time in s or 'converged'")
    return scn

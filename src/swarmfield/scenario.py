"""Scenario files: a strict pydantic schema, YAML loading and ``--set`` overrides.

The schema is documented key by key in ``docs/scenario.md``. Every model
forbids unknown keys, and every float must be finite, so a typo or a NaN is
an error that names its field, never a silent default.
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    StrictInt,
    ValidationError,
)

from .errors import ScenarioError

__all__ = [
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "builtin_names",
    "builtin_text",
    "apply_overrides",
    "scenario_to_yaml",
]


# ----------------------------------------------------------------- field types
def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _vector(value: Any) -> list[float]:
    """A 2- or 3-component vector of finite numbers, padded with z = 0."""
    if not isinstance(value, (list, tuple)) or len(value) not in (2, 3):
        raise ValueError("must be a list of 2 or 3 numbers")
    if not all(_is_number(c) for c in value):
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
            if not _is_number(x):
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
    if not _is_number(value):
        raise ValueError("must be 'converged' or a time in s")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"must be 'converged' or a positive finite time in s, got {value}")
    return float(value)


Vector = Annotated[list[float], PlainValidator(_vector)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PerAgentPositive = Annotated[Any, _per_agent(positive=True, allow_null=False)]
PerAgentBound = Annotated[Any, _per_agent(positive=True, allow_null=True)]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


# ---------------------------------------------------------------- the schema
class Ring(StrictModel):
    """Agents on a circle of radius r in the z = 0 plane, flying to its centre.

    x_i = r cos(2 pi i / N), y_i = r sin(2 pi i / N), z_i = 0, i = 1..N
    (thesis Sec. 2.4), each with speed ``speed`` toward the centre; the
    whole ring is shifted by ``center`` (for use in ``groups``).
    """

    count: Annotated[StrictInt, Field(ge=1)]
    radius: PositiveFloat
    speed: NonNegativeFloat = 0.0
    center: Vector = [0.0, 0.0, 0.0]


class RandomBox(StrictModel):
    """N agents uniform in an axis-aligned box, no two closer than ``min_separation`` (seeded).

    A zero side gives a plane or a line. Velocities: ``velocity`` plus
    Gaussian noise of standard deviation ``velocity_noise`` per axis.
    """

    count: Annotated[StrictInt, Field(ge=1)]
    size: Vector
    center: Vector = [0.0, 0.0, 0.0]
    min_separation: NonNegativeFloat = 0.0
    velocity: Vector = [0.0, 0.0, 0.0]
    velocity_noise: NonNegativeFloat = 0.0


class Lattice(StrictModel):
    """A cubic lattice of shape [nx, ny, nz] (nz = 1 for a plane) with the given spacing, centred."""

    shape: Annotated[list[Annotated[StrictInt, Field(ge=1)]], Field(min_length=2, max_length=3)]
    spacing: PositiveFloat
    center: Vector = [0.0, 0.0, 0.0]
    velocity: Vector = [0.0, 0.0, 0.0]


class Generator(StrictModel):
    """One generator (exactly one key): ``ring``, ``random`` or ``lattice``."""

    ring: Ring | None = None
    random: RandomBox | None = None
    lattice: Lattice | None = None


class Formation(Generator):
    """A generator of initial positions and velocities (exactly one key).

    ``groups`` is a list of generators, concatenated in order (agent indices
    follow the list), e.g. two lattices crossing head-on.
    """

    groups: Annotated[list[Generator], Field(min_length=1)] | None = None


class PointMassVehicle(StrictModel):
    """The thesis's vehicle: the commanded acceleration is the acceleration."""

    type: Literal["point_mass"]


class MultirotorVehicle(StrictModel):
    """First-order tracking of a velocity setpoint (:mod:`swarmfield.vehicles`); defaults: a small quadrotor."""

    type: Literal["multirotor"]
    tau: PositiveFloat = 0.3
    max_horizontal_speed: PositiveFloat = 15.0
    max_vertical_speed: PositiveFloat = 5.0
    max_horizontal_acceleration: PositiveFloat = 8.0
    max_vertical_acceleration: PositiveFloat = 5.0


class FixedWingVehicle(StrictModel):
    """Kinematic fixed wing (:mod:`swarmfield.vehicles`); defaults: a small UAV."""

    type: Literal["fixed_wing"]
    min_airspeed: PositiveFloat = 12.0
    max_airspeed: PositiveFloat = 25.0
    max_bank_angle: Annotated[float, Field(gt=0, lt=90)] = 30.0
    max_climb_rate: PositiveFloat = 3.0
    max_acceleration: PositiveFloat = 3.0


Vehicle = Annotated[PointMassVehicle | MultirotorVehicle | FixedWingVehicle, Field(discriminator="type")]


class Gusts(StrictModel):
    """Gusts per agent and axis: first-order Gauss-Markov (Dryden's longitudinal form, tau = L/V)."""

    intensity: Vector
    time_constant: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]


class Wind(StrictModel):
    """A constant wind plus optional gusts (:mod:`swarmfield.wind`), m/s."""

    velocity: Vector = [0.0, 0.0, 0.0]
    gusts: Gusts | None = None


class Sensing(StrictModel):
    """Imperfect sensing and communication (:mod:`swarmfield.perception`)."""

    position_noise: NonNegativeFloat = 0.0
    velocity_noise: NonNegativeFloat = 0.0
    latency: Annotated[StrictInt, Field(ge=0)] = 0
    loss: Annotated[float, Field(ge=0, lt=1)] = 0.0
    timeout: PositiveFloat | None = None
    failsafe: Literal["hold", "brake"] = "hold"
    predict: bool = False


class Fault(StrictModel):
    """A fault from time ``at`` on (:mod:`swarmfield.faults`)."""

    agents: Annotated[list[Annotated[StrictInt, Field(ge=0)]], Field(min_length=1)]
    kind: Literal["vanish", "freeze", "stuck", "bias"]
    at: NonNegativeFloat = 0.0
    acceleration: Vector | None = None
    position_bias: Vector | None = None
    velocity_bias: Vector | None = None


class Swarm(StrictModel):
    vehicle: Vehicle | Annotated[list[Vehicle], Field(min_length=1)] = PointMassVehicle(type="point_mass")
    formation: Formation | None = None
    positions: list[Vector] | None = None
    velocities: list[Vector] | None = None
    mass: PerAgentPositive = 1.0
    security_distance: PerAgentPositive = 1.0
    obstacle_clearance: PerAgentBound = None
    max_acceleration: PerAgentBound = None
    sensing_range: PositiveFloat | None = None


class PotentialSpec(StrictModel):
    type: str
    gain: NonNegativeFloat = 1.0
    p: Annotated[StrictInt, Field(ge=1)] = 1


class CBFSpec(StrictModel):
    """Gains of the ``cbf`` safety filter (:mod:`swarmfield.safety`)."""

    form: Literal["backup", "braking", "exponential"] = "backup"
    rate: PositiveFloat = 2.0
    share: Annotated[float, Field(gt=0, le=1)] = 1.0
    margin: NonNegativeFloat = 0.0
    fallback: Literal["drop", "stop"] = "drop"
    neighbours: Annotated[StrictInt, Field(ge=1)] = 16


class Controller(StrictModel):
    law: str = "thesis"
    params: dict[str, Any] | None = None
    neighbours: Annotated[StrictInt, Field(ge=1)] | None = None
    safety: Literal["none", "cbf"] = "none"
    cbf: CBFSpec = CBFSpec()
    k: PositiveFloat
    repulsive: PotentialSpec | None = None
    obstacle: PotentialSpec | None = None
    neighbour_search: str = "brute_force"
    engine: Literal["auto", "reference", "fused"] = "auto"
    sample_period: PositiveFloat | None = None
    chain_rule: Literal["exact", "printed"] = "exact"
    saturation: Literal["norm", "component"] = "norm"


class SlotLattice(StrictModel):
    """Slots on a cubic lattice of shape [nx, ny(, nz)] with the given spacing (m), one per agent."""

    shape: Annotated[list[Annotated[StrictInt, Field(ge=1)]], Field(min_length=2, max_length=3)]
    spacing: PositiveFloat


class SlotRing(StrictModel):
    """Slots evenly on a horizontal circle of the given radius (m), one per agent."""

    radius: PositiveFloat


class Shape(StrictModel):
    """The shape the ``formation`` law holds (:mod:`swarmfield.formation`): exactly one of
    ``offsets`` (one desired position per agent, relative), ``lattice`` or ``ring`` (slots
    generated for every agent), or ``spacing`` (a lattice spacing: every neighbour within
    ``ratio`` x spacing at the spacing)."""

    offsets: Annotated[list[Vector], Field(min_length=1)] | None = None
    lattice: SlotLattice | None = None
    ring: SlotRing | None = None
    spacing: PositiveFloat | None = None
    assign: Literal["index", "optimal"] = "index"
    tolerance: PositiveFloat = 0.5


class Waypoint(StrictModel):
    """Migration to a point: each agent's v* = speed (p - x_i) / max(|p - x_i|, slow_radius) (:mod:`swarmfield.commands`)."""

    position: Vector
    speed: PositiveFloat
    slow_radius: PositiveFloat = 10.0


class Target(StrictModel):
    """A target velocity v* for the whole swarm (``velocity``), one per formation group (``groups``),
    or a waypoint to migrate to (``waypoint``)."""

    velocity: Vector | None = None
    groups: Annotated[list[Vector], Field(min_length=1)] | None = None
    waypoint: Waypoint | None = None
    formation: Shape | None = None
    after: Annotated[Any, PlainValidator(_after)] = None


def _at(value: Any):
    if value == "converged":
        return value
    if not _is_number(value) or not math.isfinite(value) or value < 0:
        raise ValueError(f"must be 'converged' or a finite time in s >= 0, got {value!r}")
    return float(value)


class Command(StrictModel):
    """One operator command of the ``commands`` timeline (:mod:`swarmfield.commands`)."""

    at: Annotated[Any, PlainValidator(_at)] = 0.0
    velocity: Vector | None = None
    groups: Annotated[list[Vector], Field(min_length=1)] | None = None
    waypoint: Waypoint | None = None
    formation: Shape | None = None


class Obstacle(StrictModel):
    """A static obstacle (:mod:`swarmfield.obstacles`): a point, a sphere, or a vertical cylinder."""

    position: Vector
    shape: Literal["point", "sphere", "cylinder"] = "point"
    radius: PositiveFloat | None = None
    height: PositiveFloat | None = None


class Recording(StrictModel):
    """What a run keeps (see :mod:`swarmfield.recording`); metrics still see every step."""

    every: Annotated[StrictInt, Field(ge=1)] = 1
    agents: list[Annotated[StrictInt, Field(ge=0)]] | None = None
    chunk_samples: Annotated[StrictInt, Field(ge=1)] = 256


class Scenario(StrictModel):
    """A whole scenario file. See ``docs/scenario.md``."""

    name: str = "scenario"
    description: str = ""
    seed: Annotated[StrictInt, Field(ge=0)] = 0
    duration: PositiveFloat
    dt: PositiveFloat
    integrator: str = "rk4"
    convergence_tolerance: PositiveFloat = 0.05
    swarm: Swarm
    controller: Controller
    targets: list[Target] = []
    commands: list[Command] = []
    obstacles: list[Obstacle] = []
    wind: Wind | None = None
    sensing: Sensing | None = None
    faults: list[Fault] = []
    recording: Recording = Recording()

    @property
    def point_masses_in_still_air(self) -> bool:
        """Every agent a point mass and no wind: the thesis's plant (the fast paths need it)."""
        vehicles = self.swarm.vehicle if isinstance(self.swarm.vehicle, list) else [self.swarm.vehicle]
        return all(v.type == "point_mass" for v in vehicles) and self.wind is None

    @property
    def per_agent_targets(self) -> bool:
        """Whether some target gives each formation group its own velocity, or is a waypoint."""
        return any(t.groups is not None or t.waypoint is not None for t in self.targets)

    @property
    def shaped_obstacles(self) -> bool:
        """Some obstacle is a sphere or a cylinder (the compiled fast path takes points only)."""
        return any(o.shape != "point" for o in self.obstacles)

    @property
    def has_waypoints(self) -> bool:
        return any(t.waypoint is not None for t in self.targets)

    @property
    def n_agents(self) -> int:
        sw = self.swarm
        if sw.formation is not None:
            gens = sw.formation.groups or [sw.formation]
            return sum(_generator_count(g) for g in gens)
        return len(sw.positions or [])


def _generator_count(g: Generator) -> int:
    if g.ring is not None:
        return g.ring.count
    if g.random is not None:
        return g.random.count
    if g.lattice is not None:
        return int(np.prod(g.lattice.shape))
    return 0


# ------------------------------------------------------------ semantic checks
def _check(scn: Scenario) -> Scenario:
    """Checks that need more than one field, or the registries."""
    # Imported here: the registries import nothing from this module, but a
    # user's registrations must be seen at check time, not at import time.
    from .integrators import INTEGRATORS
    from .law import LAWS, load_builtin_laws
    from .neighbours import SEARCHES
    from .potentials import POTENTIALS, load_plugins

    load_plugins()
    load_builtin_laws()
    if scn.dt > scn.duration:
        raise ScenarioError("dt", f"must not exceed duration ({scn.dt} > {scn.duration})")
    if scn.integrator not in INTEGRATORS:
        raise ScenarioError("integrator", f"unknown integrator {scn.integrator!r} (known: {', '.join(sorted(INTEGRATORS))})")
    ctl = scn.controller
    if ctl.law not in LAWS:
        raise ScenarioError("controller.law", f"unknown law {ctl.law!r} (known: {', '.join(sorted(LAWS))})")
    if ctl.neighbour_search not in SEARCHES:
        raise ScenarioError(
            "controller.neighbour_search",
            f"unknown search {ctl.neighbour_search!r} (known: {', '.join(sorted(SEARCHES))})",
        )
    factory = LAWS[ctl.law]
    schema = getattr(factory, "Params", None)
    if ctl.params is not None:
        if schema is None:
            raise ScenarioError("controller.params", f"law {ctl.law!r} takes no params")
        try:
            schema.model_validate(ctl.params)
        except ValidationError as err:
            inner = _from_validation_error(err)
            where = "" if inner.field == "scenario" else f".{inner.field}"
            raise ScenarioError(f"controller.params{where}", inner.problem) from None
    if ctl.neighbours is not None and ctl.law == "thesis" and ctl.safety == "none" and ctl.neighbours != 1:
        raise ScenarioError("controller.neighbours", "the thesis law senses its nearest neighbour only (1), "
                                                     "unless a safety filter uses more")  # fmt: skip
    for key in ("repulsive", "obstacle"):
        spec = getattr(ctl, key)
        if spec is not None and spec.type not in POTENTIALS:
            raise ScenarioError(
                f"controller.{key}.type",
                f"unknown potential type {spec.type!r} (known: {', '.join(sorted(POTENTIALS))})",
            )
    if ctl.law == "orca" and any(o.position[2] != 0 for o in scn.obstacles):
        raise ScenarioError("obstacles", "orca is 2-D: every obstacle needs z = 0")
    if ctl.sample_period is not None:
        ratio = ctl.sample_period / scn.dt
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ScenarioError("controller.sample_period", f"must be a whole multiple of dt ({scn.dt})")

    sw = scn.swarm
    has_formation = sw.formation is not None
    has_arrays = sw.positions is not None or sw.velocities is not None
    if has_formation == has_arrays:
        raise ScenarioError("swarm", "give either formation or positions and velocities, not both or neither")
    if has_formation:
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
    for i, veh in enumerate(sw.vehicle if isinstance(sw.vehicle, list) else [sw.vehicle]):
        where = f"swarm.vehicle[{i}]" if isinstance(sw.vehicle, list) else "swarm.vehicle"
        if veh.type == "fixed_wing":
            if veh.min_airspeed >= veh.max_airspeed:
                raise ScenarioError(f"{where}.min_airspeed", "must be below max_airspeed")
            if veh.max_climb_rate >= veh.min_airspeed:
                raise ScenarioError(f"{where}.max_climb_rate", "must be below min_airspeed (the model flies forward)")
    if scn.wind is not None and scn.wind.gusts is not None and any(g < 0 for g in scn.wind.gusts.intensity):
        raise ScenarioError("wind.gusts.intensity", "must be >= 0 on every axis")
    for i, fault in enumerate(scn.faults):
        where = f"faults[{i}]"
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
    if ctl.safety == "cbf" and ctl.cbf.form == "backup" and sw.max_acceleration is None:
        raise ScenarioError("swarm.max_acceleration", "the backup safety filter brakes at the bound: give one")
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
    if ctl.law == "orca" and any(o.shape != "point" for o in scn.obstacles):
        raise ScenarioError("obstacles", "orca takes point obstacles only")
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
            targets.append(Target(**given, formation=c.formation,
                                  after=None if i == 0 else (c.at if c.at == "converged" else (c.at or None))))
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
                raise ScenarioError(f"{label}[{i}].groups", f"has {len(tgt.groups)} velocities for {len(groups)} groups")
    _check_shapes(scn, label)
    if scn.targets[0].after is not None:
        raise ScenarioError("targets[0].after", "the first target applies from t = 0; remove 'after'")
    last_time = 0.0
    for i, tgt in enumerate(scn.targets[1:], start=1):
        if isinstance(tgt.after, float):
            if tgt.after <= last_time:
                raise ScenarioError(f"{label}[{i}].{after_key}", "times must increase along the list")
            last_time = tgt.after
        elif tgt.after is None:
            raise ScenarioError(f"{label}[{i}].{after_key}", "required: a time in s or 'converged'")
    return scn


def _check_shapes(scn: Scenario, label: str) -> None:
    """The ``formation`` entries of the targets or commands, against the law and the swarm."""
    n = scn.n_agents
    given = [(i, t.formation) for i, t in enumerate(scn.targets) if t.formation is not None]
    law = scn.controller.law
    if given and law != "formation":
        raise ScenarioError(f"{label}[{given[0][0]}].formation", f"is held by controller.law 'formation' only (law is {law!r})")
    if law == "formation" and scn.targets[0].formation is None:
        raise ScenarioError(f"{label}[0].formation", "controller.law 'formation' needs a formation from the first entry")
    c = float(np.max(np.atleast_1d(scn.swarm.security_distance)))
    for i, shape in given:
        where = f"{label}[{i}].formation"
        keys = [k for k in ("offsets", "lattice", "ring", "spacing") if getattr(shape, k) is not None]
        if len(keys) != 1:
            raise ScenarioError(where, "needs exactly one of offsets, lattice, ring, spacing")
        if shape.offsets is not None and len(shape.offsets) != n:
            raise ScenarioError(f"{where}.offsets", f"has {len(shape.offsets)} entries for {n} agents")
        if shape.lattice is not None and int(np.prod(shape.lattice.shape)) != n:
            raise ScenarioError(f"{where}.lattice.shape", f"holds {int(np.prod(shape.lattice.shape))} slots for {n} agents")
        if shape.spacing is not None:
            if shape.spacing <= c:
                raise ScenarioError(f"{where}.spacing", f"must exceed the security distance ({c:g} m)")
            if "assign" in shape.model_fields_set:
                raise ScenarioError(f"{where}.assign", "applies to offsets, lattice and ring (slots), not to a spacing")
            continue
        from .formation import MAX_OPTIMAL_ASSIGNMENT, slot_offsets

        slots = slot_offsets(shape, n)
        from scipy.spatial import cKDTree

        close = sorted(cKDTree(slots).query_pairs(np.nextafter(c, 0.0)))
        if close:
            a, b = close[0]
            dist = float(np.linalg.norm(slots[a] - slots[b]))
            raise ScenarioError(where, f"slots {a} and {b} are {dist:.4g} m apart, within the security distance ({c:g} m)")
        if shape.assign == "optimal" and n > MAX_OPTIMAL_ASSIGNMENT:
            raise ScenarioError(f"{where}.assign", f"optimal assignment is O(N^3): at most {MAX_OPTIMAL_ASSIGNMENT} "
                                                   f"agents ({n} here); use index")  # fmt: skip


# ------------------------------------------------------------- error messages
def _location(loc: tuple) -> str:
    out = ""
    skip_tag = False
    loc_is_union_list = any(isinstance(p, str) and p.startswith("list[tagged-union[") for p in loc)
    for part in loc:
        if skip_tag:  # the tag a discriminated union chose: the user wrote it as ``type``
            skip_tag = False
            continue
        if isinstance(part, str) and part.startswith(("tagged-union[", "list[")):
            skip_tag = part.startswith("tagged-union[")  # a list of a union: the tag follows the index
            continue  # pydantic's names for the branches of a union, not keys
        if isinstance(part, int):
            out += f"[{part}]"
            if loc_is_union_list:
                skip_tag = True
            continue
        out += ("." if out else "") + str(part)
    return out or "scenario"


def _from_validation_error(err: ValidationError) -> ScenarioError:
    # An unknown key first: a typo also makes its correct spelling "missing".
    errors = sorted(err.errors(), key=lambda e: e["type"] != "extra_forbidden")
    # Of a union's branches, the one that got furthest into the input (a list of vehicles, not one).
    in_list = [e for e in errors if any(isinstance(p, str) and p.startswith("list[") for p in e["loc"])]
    if in_list and isinstance(errors[0].get("input"), list) and errors[0] not in in_list:
        errors = in_list + [e for e in errors if e not in in_list]
    elif in_list:
        errors = [e for e in errors if e not in in_list] + in_list
    first = errors[0]
    kind = first["type"]
    if kind == "extra_forbidden":
        problem = "unknown key"
    elif kind == "missing":
        problem = "required key is missing"
    elif kind == "union_tag_not_found":
        problem = "needs a type: point_mass, multirotor or fixed_wing"
    elif kind == "union_tag_invalid":
        ctx = first.get("ctx", {})
        problem = f"unknown type {ctx.get('tag')!r} (known: {ctx.get('expected_tags', '').replace(chr(39), '')})"
    else:
        problem = first["msg"]
        for prefix in ("Value error, ", "Assertion failed, "):
            if problem.startswith(prefix):
                problem = problem[len(prefix):]
        if "input" in first and kind not in ("model_type", "dict_type"):
            shown = repr(first["input"])
            if len(shown) <= 40:
                problem = f"{problem} (got {shown})"
    return ScenarioError(_location(first["loc"]), problem)


# ------------------------------------------------------------------- loading
def builtin_names() -> list[str]:
    """Names of the scenarios shipped in the package."""
    folder = resources.files("swarmfield") / "scenarios"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def builtin_text(name: str) -> str:
    """The YAML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError("scenario", f"no built-in scenario {name!r} (built-ins: {', '.join(builtin_names())})")
    return (resources.files("swarmfield") / "scenarios" / f"{name}.yaml").read_text()


def _read_source(source: str | Path) -> str:
    path = Path(source)
    if path.is_file():
        try:
            return path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError("scenario", f"cannot read {str(path)!r}: {exc}") from None
    if str(source) in builtin_names():
        return builtin_text(str(source))
    raise ScenarioError(
        "scenario", f"no such file or built-in scenario {str(source)!r} (built-ins: {', '.join(builtin_names())})"
    )


def _parse_yaml(text: str) -> dict:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "cannot be parsed"
        raise ScenarioError("scenario", f"malformed YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ScenarioError("scenario", "the file must hold a mapping of keys (got %s)" % type(data).__name__)
    return data


def parse_scenario(data: dict) -> Scenario:
    """Validate a mapping as a :class:`Scenario`; raise :class:`ScenarioError`."""
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as err:
        raise _from_validation_error(err) from None
    return _check(scn)


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``PATH=VALUE`` overrides to a raw mapping (a deep copy is returned).

    ``PATH`` is dotted; list items are numbers (``targets.1.after``). ``VALUE``
    is read as YAML, so ``3``, ``0.5``, ``null``, ``gaussian`` and
    ``[1, 2, 0]`` all work. Missing mappings on the way are created; the
    schema then rejects keys it does not know.
    """
    import copy

    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError("--set", f"expected PATH=VALUE, got {item!r}")
        path, raw = item.split("=", 1)
        parts = path.strip().split(".")
        if not path.strip() or any(not p for p in parts):
            raise ScenarioError("--set", f"empty key in path {path!r}")
        try:
            value = yaml.safe_load(raw) if raw.strip() else None
        except yaml.YAMLError:
            raise ScenarioError(f"--set {path}", f"cannot parse value {raw!r}") from None
        node: Any = data
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            here = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ScenarioError(f"--set {path}", f"{here!r}: no list item {part}")
                key: Any = int(part)
            elif isinstance(node, dict):
                key = part
            else:
                raise ScenarioError(f"--set {path}", f"{'.'.join(parts[:depth])!r} is not a mapping or list")
            if last:
                node[key] = value
            else:
                if isinstance(node, dict) and (key not in node or node[key] is None):
                    node[key] = {}
                node = node[key]
    return data


def load_scenario(source: str | Path | dict, overrides: list[str] | None = None) -> Scenario:
    """Load and validate a scenario.

    Parameters
    ----------
    source : path, built-in name, or an already-parsed mapping.
    overrides : ``PATH=VALUE`` strings applied before validation.

    Raises
    ------
    ScenarioError
        Naming the field and the problem.
    """
    data = source if isinstance(source, dict) else _parse_yaml(_read_source(source))
    if overrides:
        data = apply_overrides(data, overrides)
    return parse_scenario(data)


def scenario_to_yaml(scn: Scenario) -> str:
    """The validated scenario as YAML (defaults filled in)."""

    def clean(obj):
        if isinstance(obj, dict):
            return {k: clean(v) for k, v in obj.items() if v is not None}
        if isinstance(obj, (list, tuple)):
            return [clean(v) for v in obj]
        return obj

    data = scn.model_dump()
    if data.get("commands"):
        data.pop("targets")  # filled in from the timeline; the file gives the timeline
    return yaml.safe_dump(clean(data), sort_keys=False, default_flow_style=None)

"""The contract of a vehicle model, and the per-agent arrays and rates of a mixed swarm."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from swarmfield.dynamics.vehicles.kernels import WIDTH, project_compiled, rates_compiled
from swarmfield.registry import VEHICLES
from swarmfield.scenario.checks import vehicle_params

__all__ = [
    "VehicleModel",
    "clip_flagged",
    "VehicleArrays",
    "spec_of_agents",
    "takes_feedforward",
    "build_vehicles",
    "vehicle_params",
    "vehicle_rates",
    "vehicle_rates_reference",
    "project_envelope",
    "project_envelope_reference",
]


class VehicleModel:
    """Base of the vehicle models. A model is a class (no instances, no state); its contract:

    1. ``Params``: the pydantic model of the spec's parameters (everything beside ``type``).
    2. ``columns(params) -> dict``: the per-agent values the model reads, name -> float
       (the names are the model's own).
    3. ``rates(a, v, s, wind, cols) -> (v_dot, s_dot, limited)`` for the model's agents:
       commands ``a``, ground velocities ``v``, setpoints ``s`` and the wind, (B, n, 3) each;
       ``cols`` maps each column name to its (n,) array. ``limited``: (B, n) bool, a limit
       changed the command.
    4. ``project(v, wind, cols) -> v``: the velocities put back in the envelope at the end of
       a step (default: unchanged).
    5. ``check(params, where)``: raise :class:`~swarmfield.errors.ScenarioError` for parameters
       that contradict each other (default: none).
    6. ``start_problem(v, wind, cols) -> (index, message) or None``: a start the model cannot fly.
    7. ``check_command(params, max_acceleration, where)``: raise for a command bound (the swarm's
       largest ``max_acceleration``, m/s^2, inf where unset) the vehicle cannot fly (default: none).

    A *stateful* model (``stateful = True``: a rigid body with its attitude and rotors) keeps a state
    of its own and integrates its agents' step itself under the command held over it:
    ``start(B, cols)`` returns its bodies, whose ``advance(x, v, s, a, wind, dt) -> (x, v)`` flies one
    step from the engine's state at its start, ``permuted(take)`` reorders them, and ``q``, ``rotor``
    and ``limited`` are the attitude quaternions, rotor speeds and limit flags after the last step.
    The engine holds the command over each step for such a swarm (:mod:`swarmfield.engine.run`).

    What a model is, declared instead of named (read by the engine, the safety filter's stated
    assumptions and the MAVLink vehicle; :func:`swarmfield.testing.check_vehicle` runs the contract):
    ``identity`` (a point mass: the thesis's plant), ``tracks_setpoint`` (an autopilot that tracks the
    velocity setpoint ``s``, as a MAVLink vehicle does: ``sim-vehicle`` and ``fly`` need it, with its
    ``vertical_loop(params)``: the time constant and largest acceleration of its vertical velocity loop,
    and ``check_tracking(params, where)``: the parameters under which it does), ``takes_feedforward``
    (its own controller takes the command as an acceleration feed-forward beside the setpoint),
    ``limits(params)`` (the speed and acceleration it declares, which bound the telemetry ``fly``
    believes), ``recorded(params)`` (the parameters as a run's record states them) and ``kernel_code``.
    """

    Params: ClassVar[Any] = None
    #: True for a model whose rate is the command itself (the engine skips it).
    identity: ClassVar[bool] = False
    #: True for a model whose state's setpoint ``s`` is a velocity its autopilot tracks (``multirotor``,
    #: ``rotorpy``); such a model gives :meth:`vertical_loop`.
    tracks_setpoint: ClassVar[bool] = False
    #: The built-in models' code in the compiled kernels (:mod:`swarmfield.dynamics.vehicles.kernels`),
    #: whose ``columns`` are in the kernels' order; None (a user's model, or a subclass that does not
    #: declare its own): the swarm runs the numpy forms.
    kernel_code: ClassVar[int | None] = None
    #: True for a model with a state of its own that it steps itself (the class docstring).
    stateful: ClassVar[bool] = False
    #: True for a model whose controller takes the command as an acceleration feed-forward beside the
    #: velocity setpoint (RotorPy's SE3Control); a first-order model tracks the setpoint alone.
    takes_feedforward: ClassVar[bool] = False

    @classmethod
    def columns(cls, params) -> dict[str, float]:
        return {}

    @classmethod
    def rates(cls, a, v, s, wind, cols):
        return np.array(a, dtype=np.float64, copy=True), np.zeros_like(a), np.zeros(a.shape[:2], dtype=bool)

    @classmethod
    def project(cls, v, wind, cols):
        return v

    @classmethod
    def vertical_loop(cls, params) -> tuple[float, float]:
        """A setpoint-tracking model's vertical velocity loop: (time constant s, largest vertical
        acceleration m/s^2), what a simulated MAVLink vehicle's climb follows (``tracks_setpoint``)."""
        raise NotImplementedError(f"{cls.__name__} tracks no velocity setpoint")

    @classmethod
    def check_tracking(cls, params, where: str) -> None:
        """Raise :class:`~swarmfield.errors.ScenarioError` for parameters under which a setpoint-tracking
        model does not track a velocity setpoint, as a MAVLink vehicle must (default: it always does)."""

    @classmethod
    def limits(cls, params) -> tuple[float, float] | None:
        """The fastest speed (m/s) and acceleration (m/s^2) the vehicle declares, horizontal and vertical
        together; None (the default): it declares none."""
        return None

    @classmethod
    def recorded(cls, params: dict) -> dict:
        """The spec's parameters as a run's record states them: a default a reader should see (which
        form ran, say) written out; the default returns them as given."""
        return params

    @classmethod
    def check(cls, params, where: str) -> None:
        """Checks between parameters; the default has none."""

    @classmethod
    def start_problem(cls, v, wind, cols):
        return None

    @classmethod
    def check_command(cls, params, max_acceleration: float, where: str) -> None:
        """Checks of the command bound against the vehicle; the default has none."""


def clip_flagged(value, bound):
    """``value`` clipped to [-bound, bound], and where the clip changed it."""
    out = np.clip(value, -bound, bound)
    return out, out != value


@dataclass(frozen=True)
class VehicleArrays:
    """Per-agent vehicle models of a swarm: ``models`` in order of first use, ``index`` (N,) the
    model of each agent, ``columns[k]`` the (n_k,) parameter arrays of model k's agents; where
    every model is built in, ``code`` (N,) and ``table`` (N, WIDTH) are the same for the kernels."""

    models: tuple
    index: np.ndarray
    columns: tuple
    code: np.ndarray | None = None
    table: np.ndarray | None = None

    def mask(self, k: int) -> np.ndarray:
        return self.index == k

    def permuted(self, perm: np.ndarray) -> VehicleArrays:
        """The arrays for the agents reordered as ``perm`` (new agent k is old agent perm[k]):
        each model's columns follow its agents."""
        rank = np.empty(len(self.index), dtype=np.int64)  # each agent's place among its model's
        for k in range(len(self.models)):
            where = np.flatnonzero(self.index == k)
            rank[where] = np.arange(len(where))
        index = self.index[perm]
        columns = tuple(
            {name: col[rank[perm[index == k]]] for name, col in cols.items()} for k, cols in enumerate(self.columns)
        )
        if self.code is None:
            return VehicleArrays(self.models, index, columns)
        return VehicleArrays(self.models, index, columns, self.code[perm], np.ascontiguousarray(self.table[perm]))


def spec_of_agents(specs: list, sizes: list[int]) -> np.ndarray:
    """Which of ``specs`` each agent flies, an index per agent: one spec for the whole swarm
    whatever its groups, else one per group of ``sizes`` agents."""
    if len(specs) == 1:
        return np.zeros(int(sum(sizes)), dtype=np.int64)
    return np.repeat(np.arange(len(specs)), sizes)


def takes_feedforward(scn) -> np.ndarray:
    """(N,) bool: the agents whose vehicle model's controller takes the command as an acceleration
    feed-forward (``VehicleModel.takes_feedforward``), what a MAVLink link sends each."""
    specs = scn.swarm.vehicles
    takes = np.array([VEHICLES.get(spec.type, "swarm.vehicle").takes_feedforward for spec in specs], dtype=bool)
    return takes[spec_of_agents(specs, scn.group_sizes)]


def build_vehicles(specs: list, sizes: list[int]) -> VehicleArrays:
    """Per-agent arrays from one vehicle spec per group (``sizes`` agents each), or one spec for all."""
    models: list = []
    rows: list[list[dict]] = []
    index = np.zeros(int(sum(sizes)), dtype=np.int64)
    start = 0
    one = len(specs) == 1
    if one:  # one vehicle for the whole swarm, whatever its groups
        sizes = [int(sum(sizes))]
    for g, (spec, size) in enumerate(zip(specs, sizes, strict=True)):
        where = "swarm.vehicle" if one else f"swarm.vehicle[{g}]"
        model, params = vehicle_params(spec, where)
        if model not in models:
            models.append(model)
            rows.append([])
        k = models.index(model)
        index[start : start + size] = k
        rows[k].extend([model.columns(params)] * size)
        start += size
    columns = tuple({name: np.array([r[name] for r in rk]) for name in (rk[0] if rk else {})} for rk in rows)
    # a code counts on the class that declares it: a subclass of a built-in model has its own rates
    codes = [vars(model).get("kernel_code") for model in models]
    if any(code is None for code in codes):
        return VehicleArrays(tuple(models), index, columns)

    code = np.array(codes, dtype=np.int64)[index]
    table = np.zeros((len(index), WIDTH))
    for k, cols in enumerate(columns):
        if cols:
            table[index == k, : len(cols)] = np.stack(list(cols.values()), axis=1)
    return VehicleArrays(tuple(models), index, columns, code, table)


def vehicle_rates(a: np.ndarray, v: np.ndarray, s: np.ndarray, wind: np.ndarray, veh: VehicleArrays):
    """The state's rates under commands ``a`` (B, N, 3), m/s^2, each model on its own agents: compiled
    where every model is built in (:mod:`swarmfield.dynamics.vehicles.kernels`), else
    :func:`vehicle_rates_reference` (the same contract and numbers).
    """
    if veh.code is None:
        return vehicle_rates_reference(a, v, s, wind, veh)

    return rates_compiled(a, v, s, wind, veh.code, veh.table)


def vehicle_rates_reference(a: np.ndarray, v: np.ndarray, s: np.ndarray, wind: np.ndarray, veh: VehicleArrays):
    """The state's rates under commands ``a`` (B, N, 3), m/s^2, each model's numpy form on its own agents.

    Parameters
    ----------
    a : commanded accelerations (after the saturation).
    v : ground velocities, m/s; s : setpoints, m/s (used by the models that have one).
    wind : (B, N, 3) or broadcastable, the wind at each agent now, m/s.
    veh : the per-agent models.

    Returns
    -------
    v_dot, s_dot : (B, N, 3); limited : (B, N) bool.
    """
    v_dot = np.array(a, dtype=np.float64, copy=True)
    s_dot = np.zeros_like(v_dot)
    limited = np.zeros(v_dot.shape[:2], dtype=bool)
    w = np.broadcast_to(wind, v.shape)
    for k, model in enumerate(veh.models):
        if model.identity:
            continue
        m = veh.mask(k)
        vd, sd, lim = model.rates(a[:, m], v[:, m], s[:, m], w[:, m], veh.columns[k])
        v_dot[:, m], s_dot[:, m], limited[:, m] = vd, sd, lim
    return v_dot, s_dot, limited


def project_envelope(v: np.ndarray, wind: np.ndarray, veh: VehicleArrays) -> np.ndarray:
    """Ground velocities (B, N, 3) with every agent's put back in its model's envelope: compiled
    where every model is built in, else :func:`project_envelope_reference`."""
    if veh.code is None:
        return project_envelope_reference(v, wind, veh)
    if not (veh.code == 2).any():  # only the fixed wing has an envelope to keep (kernels.FIXED_WING)
        return v

    return project_compiled(v, wind, veh.code, veh.table)


def project_envelope_reference(v: np.ndarray, wind: np.ndarray, veh: VehicleArrays) -> np.ndarray:
    """Ground velocities (B, N, 3) with every agent's put back in its model's envelope (numpy forms)."""
    w = np.broadcast_to(wind, v.shape)
    out = v
    for k, model in enumerate(veh.models):
        if model.identity or model.project.__func__ is VehicleModel.project.__func__:
            continue
        m = veh.mask(k)
        out = out.copy() if out is v else out
        out[:, m] = model.project(v[:, m], w[:, m], veh.columns[k])
    return out

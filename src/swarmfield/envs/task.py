"""The learning task every environment of :mod:`swarmfield.envs` wraps: observe, act, reward.

One :class:`SwarmTask` holds a :class:`~swarmfield.engine.stepper.Stepper` of B swarms of N agents
and turns it into the three things a learner sees, all as arrays (B, N, ...):

Observation of agent i (what it may sense; ``D = 13 + 7 K`` floats):
    its own position x_i and velocity v_i (m, m/s), its target velocity v*_i (m/s); the nearest
    obstacle: 1 and x_o - x_i (its nearest surface point), or 0 and zeros without one; then, for
    each of its K nearest neighbours within the sensing range (``swarm.sensing_range``), nearest
    first: 1, x_j - x_i and v_j - v_i, or 0 and zeros in a slot with no neighbour.
    The neighbours are the true ones (ties to the lowest index, as everywhere in swarmfield):
    the sensing section's noise and delays act on the law's command, not on the observation.

Action of agent i (m/s^2), held over one control period T (the scenario's
``controller.sample_period``, else dt):
    ``"acceleration"``: the command itself; ``"residual"``: added to the command of the named law
    (the scenario's ``controller.law``, or ``law=`` another registered one), that law's full chain
    included (its safety filter and saturation). Either way the sum is bounded by u_max/m by the
    scenario's saturation (Eq. 2.40) before it is applied; the action space's bound is u_max/m
    (``action_bound`` where the swarm has none). An action outside the action space's box is
    clipped to it, component by component, before anything else (so a learner's unbounded
    Gaussian sample commands at most the bound, with or without ``max_acceleration``); an action
    that is not finite, or not real numbers of the space's shape, is a ValueError.

Reward of agent i over a period, from the quantities the metrics are defined on
(:class:`~swarmfield.metrics.sample.Samples`), each integrated over the period's samples
(left Riemann sum, dt each), with the weights of ``reward`` (keys ``alignment``,
``separation``, ``effort``):

    r_i = - sum_n dt ( w_a |v_i - v*_i|^2 + w_s max(0, 1 - d_i / c_i) + w_e |a_i| )

with d_i the distance to the true nearest neighbour and c_i the security distance: the
alignment error of ``convergence_time``'s test, the depth of a ``security_violation`` and the
integrand of ``control_effort``. An episode ends at the scenario's duration (truncated); an
agent that vanishes (a ``faults`` entry) is terminated there. A state or a reward that is no
longer finite for an agent still in the swarm (an overflow: no fault removed it) never counts as
a reward: :meth:`SwarmTask.step` raises :class:`~swarmfield.errors.DivergenceError` naming the
agent and the time, as ``swarmfield run`` does for a command that is not finite.

"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from swarmfield.config.scenario import Scenario
from swarmfield.engine.sensed import DEFAULT_NEIGHBOURS
from swarmfield.engine.stepper import Stepper
from swarmfield.errors import DivergenceError
from swarmfield.metrics.sample import Samples
from swarmfield.registry import LAWS
from swarmfield.scenario.generators import build_swarm
from swarmfield.scenario.load import load_scenario, scenario_data
from swarmfield.sensing.neighbourhood import k_nearest, obstacle_offsets

__all__ = [
    "SwarmTask",
    "RewardWeights",
    "ACTION_MODES",
    "resolve_scenario",
    "OWN_FEATURES",
    "SLOT_FEATURES",
    "action_array",
    "clip_to",
    "real_number",
    "whole_number",
    "MAX_AGENT_STEPS",
]

#: Agents in one array step at most, B N (a bigger batch asks for memory no machine has).
MAX_AGENT_STEPS = 10_000_000


def real_number(value, what: str, low: float = 0.0, strict: bool = False) -> float:
    """``value`` as a float: any real number type (Python's or numpy's, not a bool) that is finite
    and >= ``low`` (> ``low`` with ``strict``), else a ValueError naming ``what``."""
    bound = f"> {low:g}" if strict else f">= {low:g}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what}: must be a finite number {bound} (got {value!r}, a {type(value).__name__})")
    x = float(value)
    if not np.isfinite(x) or x < low or (strict and x == low):
        raise ValueError(f"{what}: must be a finite number {bound} (got {value!r})")
    return x


def whole_number(value, what: str, low: int = 1, high: int | None = None) -> int:
    """``value`` as an int: an integer type (Python's or numpy's, not a bool) in [low, high], else a
    ValueError naming ``what`` (2.5 is refused, not truncated)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{what}: must be a whole number (got {value!r}, a {type(value).__name__})")
    n = int(value)
    if n < low or (high is not None and n > high):
        within = f"at least {low}" if high is None else f"in {low}..{high:,}"
        raise ValueError(f"{what}: must be {within} (got {n})")
    return n


def jitter_limit(positions: np.ndarray, security_distance) -> float:
    """The largest ``start_jitter``, m: 10 times the start's extent (its largest side), or 100
    security distances where that is larger (a swarm that starts at one point)."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    extent = float(np.ptp(positions, axis=0).max()) if len(positions) else 0.0
    c = np.asarray(security_distance, dtype=np.float64)
    return max(10.0 * extent, 100.0 * float(c.max() if c.size else 1.0), 1.0)


def episode_seed(seed) -> int | None:
    """A ``reset(seed=...)`` as Gymnasium and PettingZoo take it: None, or a whole number >= 0 of any
    integer type (``np.int64(3)`` is 3, as a seed from a numpy array is); a negative, a float or a
    bool is a ValueError naming ``seed``."""
    return None if seed is None else whole_number(seed, "seed", 0)


#: What an action means (module docstring).
ACTION_MODES = ("acceleration", "residual")

#: Floats of an observation before the neighbour slots: x, v, v*, the obstacle's flag and offset.
OWN_FEATURES = 13

#: Floats per neighbour slot: the flag, x_j - x_i, v_j - v_i.
SLOT_FEATURES = 7


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward's three terms (module docstring); all >= 0."""

    alignment: float = 1.0
    separation: float = 10.0
    effort: float = 0.0

    @classmethod
    def of(cls, given: dict | RewardWeights | None) -> RewardWeights:
        if given is None or isinstance(given, RewardWeights):
            return given or cls()
        if not isinstance(given, dict):
            raise ValueError(f"reward: expected a mapping of weights, got {type(given).__name__}")
        unknown = sorted(set(given) - {"alignment", "separation", "effort"})
        if unknown:
            raise ValueError(f"reward.{unknown[0]}: not a reward term (terms: alignment, separation, effort)")
        for key, value in given.items():
            real_number(value, f"reward.{key}")
        return cls(**{k: float(v) for k, v in given.items()})


def action_array(action, shape: tuple[int, ...], what: str = "action") -> np.ndarray:
    """``action`` as a float64 array of exactly ``shape`` (the action space's), else a ValueError
    that names the shape expected and the one given, or the dtype: real numbers only (float or
    int; a bool, complex or string array is refused, not converted).

    Nothing is reshaped or broadcast: a (3, N) or a flat (3 N,) array holds the same numbers as an
    (N, 3) one in another order, and taken as one it would send each command to another agent
    and axis.
    """
    expected = f"real numbers (float or int) of shape {tuple(shape)} (the action space's)"
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):  # ragged
        raise ValueError(f"{what}: expected an array of {expected}") from None
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{what}: expected {expected}, got dtype {a.dtype}")
    if a.shape != tuple(shape):
        raise ValueError(f"{what}: expected shape {tuple(shape)} (the action space's), got {a.shape}")
    return a.astype(np.float64)


def clip_to(action: np.ndarray, low: np.ndarray, high: np.ndarray, what: str = "action") -> np.ndarray:
    """``action`` clipped to the box [low, high] (the action space's), after refusing a component
    that is not finite (a ValueError naming ``what``: a NaN has no place in the box)."""
    if not np.isfinite(action).all():
        raise ValueError(f"{what}: every component must be finite")
    return np.clip(action, low, high)


def resolve_scenario(scenario: str | Scenario, law: str | None = None) -> Scenario:
    """A built-in name, a file or a loaded scenario, with ``controller.law`` replaced by ``law``."""
    if isinstance(scenario, Scenario):
        if law is None:
            return scenario
        return load_scenario(scenario_data(scenario), values={"controller.law": law})
    if law is not None:
        LAWS.get(law, "law")  # one clear error for a law that is not registered
    return load_scenario(scenario, values=None if law is None else {"controller.law": law})


class _RewardObserver:
    """Accumulates each agent's reward terms over the samples of one control period, and which
    agents still in the swarm (finite positions) had a term that is not finite."""

    def __init__(self, weights: RewardWeights, dt: float):
        self.weights = weights
        self.dt = dt
        self.total: np.ndarray | None = None
        self.overflow: np.ndarray | None = None

    def update(self, s: Samples) -> None:
        e = s.v - s.v_target
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is found below, not warned
            ee = np.einsum("sbnk,sbnk->sbn", e, e)
            depth = np.maximum(0.0, 1.0 - s.nearest_distance / s.c[None])
            r = self.weights.alignment * ee + self.weights.separation * depth + self.weights.effort * s.anorm
        present = np.isfinite(s.x).all(axis=-1)  # a vanished agent (NaN) earns nothing and is not checked
        bad = (~np.isfinite(r) & present).any(axis=0)
        self.overflow = bad if self.overflow is None else self.overflow | bad
        r = -self.dt * np.where(np.isfinite(r), r, 0.0).sum(axis=0)
        self.total = r if self.total is None else self.total + r

    def take(self) -> tuple[np.ndarray, np.ndarray | None]:
        out, self.total = self.total, None
        bad, self.overflow = self.overflow, None
        return out, bad


class SwarmTask:
    """B swarms of ``scenario`` as a learning task (module docstring).

    Parameters
    ----------
    scenario : a built-in name, a scenario file or a loaded :class:`~swarmfield.config.scenario.Scenario`.
    action : ``"acceleration"`` or ``"residual"``.
    law : the law a residual is added to (default the scenario's ``controller.law``).
    neighbours : K, the neighbour slots of an observation (default the scenario's
        ``controller.neighbours``, else 8; at most N - 1).
    reward : weights of the reward terms (mapping or :class:`RewardWeights`).
    start_jitter : each episode's start is the scenario's moved by a uniform draw in
        [-start_jitter, start_jitter]^3 per agent, m (0: the scenario's own start).
    action_bound : the action space's bound where the swarm has no ``max_acceleration``, m/s^2.
    swarms : B.
    """

    def __init__(
        self,
        scenario: str | Scenario,
        action: str = "acceleration",
        law: str | None = None,
        neighbours: int | None = None,
        reward: dict | RewardWeights | None = None,
        start_jitter: float = 0.0,
        action_bound: float = 10.0,
        swarms: int = 1,
    ):
        if action not in ACTION_MODES:
            raise ValueError(f"action: {action!r} is not one of {', '.join(ACTION_MODES)}")
        start_jitter = real_number(start_jitter, "start_jitter")
        action_bound = real_number(action_bound, "action_bound", strict=True)
        swarms = whole_number(swarms, "swarms")
        self.scenario = resolve_scenario(scenario, law)
        self.action = action
        self.weights = RewardWeights.of(reward)
        self.start_jitter = float(start_jitter)
        self.swarms = int(swarms)
        arrays = build_swarm(self.scenario)
        self.n_agents = arrays.n
        limit = jitter_limit(arrays.positions, self.scenario.swarm.security_distance)
        if self.start_jitter > limit:  # 1e300 would put every agent out of reach of the scenario
            raise ValueError(
                f"start_jitter: must be at most {limit:g} m (10 times the start's extent, or 100 security "
                f"distances, whichever is larger), got {start_jitter!r}"
            )
        if self.swarms * self.n_agents > MAX_AGENT_STEPS:
            raise ValueError(
                f"swarms: {self.swarms:,} swarms of {self.n_agents:,} agents is more than {MAX_AGENT_STEPS:,} agents "
                f"in one step (at most {max(1, MAX_AGENT_STEPS // self.n_agents):,} swarms)"
            )
        k = neighbours if neighbours is not None else (self.scenario.controller.neighbours or DEFAULT_NEIGHBOURS)
        k = whole_number(k, "neighbours")
        self.neighbours = max(1, min(k, self.n_agents - 1))
        bound = np.broadcast_to(arrays.max_acceleration, (self.n_agents,)).astype(np.float64)
        self.action_bound = np.where(np.isfinite(bound), bound, float(action_bound))  # (N,)
        self.obs_size = OWN_FEATURES + SLOT_FEATURES * self.neighbours
        self.range = np.inf if self.scenario.swarm.sensing_range is None else self.scenario.swarm.sensing_range
        self.obstacles = np.array([o.position for o in self.scenario.obstacles], dtype=np.float64).reshape(-1, 3)
        self.stepper: Stepper | None = None
        self._reward = _RewardObserver(self.weights, self.scenario.dt)

    @property
    def period(self) -> float:
        """The control period T, s."""
        return self.scenario.controller.sample_period or self.scenario.dt

    @property
    def episode_steps(self) -> int:
        """Control periods in an episode (the scenario's duration over T, the last one possibly short)."""
        hold = int(round(self.period / self.scenario.dt))
        steps = int(round(self.scenario.duration / self.scenario.dt))
        return -(-steps // hold)

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """A new episode drawn from ``rng``; returns the observations (B, N, D)."""
        seed = int(rng.integers(2**63 - 1))  # the run's own generator (noise, faults), from this one
        scn = self.scenario.model_copy(update={"seed": seed})
        start = build_swarm(scn)  # the start the run itself would build (same seed, same draws)
        x0 = np.repeat(start.positions[None], self.swarms, axis=0)
        if self.start_jitter > 0:
            x0 = x0 + rng.uniform(-self.start_jitter, self.start_jitter, size=x0.shape)
        v0 = np.repeat(start.velocities[None], self.swarms, axis=0)
        self._reward.take()
        self.stepper = Stepper(scn, x0, v0, observers=(self._reward,))
        return self.observe()

    def _live(self) -> Stepper:
        """The episode's stepper, or a RuntimeError saying to call reset()."""
        if self.stepper is None:
            raise RuntimeError("no episode yet: call reset() before step()")
        return self.stepper

    def observe(self) -> np.ndarray:
        """Every agent's observation now, (B, N, D) float64 (zeros for a vanished agent)."""
        st = self._live()
        x, v = st.x, st.v
        B, N, _ = x.shape
        out = np.zeros((B, N, self.obs_size))
        out[..., 0:3] = x
        out[..., 3:6] = v
        out[..., 6:9] = np.broadcast_to(st.now.v_target, x.shape)
        if len(self.obstacles):
            p_o = obstacle_offsets(x, self.obstacles)  # (B, N, M, 3): x_i - x_o
            nearest = np.argmin(np.einsum("bnmk,bnmk->bnm", p_o, p_o), axis=2)
            out[..., 9] = 1.0
            out[..., 10:13] = -np.take_along_axis(p_o, nearest[..., None, None], axis=2)[:, :, 0]
        if N >= 2:
            idx = k_nearest(x, self.neighbours, self.range)  # (B, N, K)
            has = idx >= 0
            safe = np.where(has, idx, 0)
            b = np.arange(B)[:, None, None]
            xj, vj = x[b, safe], v[b, safe]  # (B, N, K, 3)
            slots = np.zeros((B, N, self.neighbours, SLOT_FEATURES))
            slots[..., 0] = has
            slots[..., 1:4] = np.where(has[..., None], xj - x[:, :, None], 0.0)
            slots[..., 4:7] = np.where(has[..., None], vj - v[:, :, None], 0.0)
            out[..., OWN_FEATURES:] = slots.reshape(B, N, -1)
        return np.where(np.isfinite(out), out, 0.0)

    def alive(self) -> np.ndarray:
        """(B, N) bool: the agents still in the swarm (not vanished)."""
        return np.isfinite(self._live().x).all(axis=2)

    def law_command(self) -> np.ndarray:
        """The named law's command now, (B, N, 3): its chain's output, filter and saturation included."""
        return np.array(self._live().evaluation.applied)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Apply ``action`` (B, N, 3) over one period; returns (observations, rewards (B, N), ended).

        Any other shape, or a component that is not finite, is a ValueError (:func:`action_array`);
        before :meth:`reset`, or after the episode's end, a RuntimeError saying to call reset();
        a state or reward that overflows, a :class:`~swarmfield.errors.DivergenceError`."""
        st = self._live()
        if st.done:
            raise RuntimeError("the episode has ended: call reset() to start another")
        a = action_array(action, (self.swarms, self.n_agents, 3))
        if not np.isfinite(a).all():
            raise ValueError("action: every component must be finite")
        if self.action == "residual":
            a = self.law_command() + a
        going = st.advance(st.saturate(np.where(np.isfinite(a), a, 0.0)))
        reward, overflow = self._reward.take()
        lost = ~np.isfinite(st.x).all(axis=2) & ~st.vanished[None]  # gone, and not by a fault
        bad = lost if overflow is None else lost | overflow
        if bad.any():
            b, i = (int(k) for k in np.argwhere(bad)[0])
            where = f"agent {i}" + (f" of swarm {b}" if self.swarms > 1 else "")
            raise DivergenceError(
                f"{where} at t = {st.t:.6g} s: the state or the reward is no longer finite (an overflow); "
                "the episode cannot go on: call reset() (and bound the actions: action_bound or swarm.max_acceleration)"
            )
        return self.observe(), reward, not going

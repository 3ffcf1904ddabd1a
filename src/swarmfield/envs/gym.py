"""Gymnasium environments: the whole swarm, one agent among law-following others, and B swarms at once.

Observations, actions and rewards are those of :class:`~swarmfield.envs.task.SwarmTask`. An action
whose shape is not the action space's is a ValueError naming the shape expected (nothing is
reshaped: a transposed or flattened array would command the wrong agents and axes). Every
environment is seeded by ``reset(seed=...)`` (Gymnasium's ``np_random``, which draws each
episode's run seed and start) and deterministic: the same seed and actions give the same
episode, bit for bit. An action of the right shape outside the action space's box is clipped
to it; a bool, complex or string action is a ValueError naming the dtype. ``step`` before
``reset``, or after the episode ended, is a RuntimeError saying to call reset(). ``render_mode``
is accepted as Gymnasium passes it: None only (``metadata["render_modes"]`` is empty; pictures
come from ``swarmfield run --video`` or ``--view``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from swarmfield.envs.task import SwarmTask, action_array, clip_to, episode_seed, whole_number

__all__ = ["SwarmGymEnv", "SingleAgentEnv", "SwarmVectorEnv"]


def _observation_space(task: SwarmTask, shape: tuple[int, ...]) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float64)


def check_render_mode(render_mode, metadata: dict) -> None:
    """Refuse a ``render_mode`` not in ``metadata["render_modes"]`` (None, no rendering, is always
    accepted), in a ValueError listing the modes there are."""
    if render_mode is not None and render_mode not in metadata["render_modes"]:
        raise ValueError(
            f"render_mode: {render_mode!r} is not supported (metadata['render_modes'] is {metadata['render_modes']!r}: "
            "only None; draw a run with swarmfield run --video or --view)"
        )


def _in_space(action, space: spaces.Box, what: str = "action") -> np.ndarray:
    """``action`` checked (shape, dtype, finite) and clipped to ``space``'s box."""
    return clip_to(action_array(action, space.shape, what), space.low, space.high, what)


def _info(task: SwarmTask) -> dict[str, Any]:
    """The info of a one-swarm env: ``t``, ``alive`` (N,) and ``law_command`` (N, 3), the swarm's
    rows of the task's batch of one (as the observation and the action are)."""
    st = task.stepper
    return {"t": st.t, "alive": task.alive()[0], "law_command": task.law_command()[0]}


class SwarmGymEnv(gym.Env):
    """The whole swarm as one Gymnasium agent: observation (N, D), action (N, 3), reward the mean of the agents'.

    Parameters
    ----------
    scenario : a built-in name, a file or a loaded scenario.
    **options : those of :class:`~swarmfield.envs.task.SwarmTask` (``action``, ``law``,
        ``neighbours``, ``reward``, ``start_jitter``, ``action_bound``).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario, render_mode: str | None = None, **options):
        check_render_mode(render_mode, self.metadata)
        self.render_mode = render_mode
        self.task = SwarmTask(scenario, **options)
        N, D = self.task.n_agents, self.task.obs_size
        self.observation_space = _observation_space(self.task, (N, D))
        bound = np.repeat(self.task.action_bound[:, None], 3, axis=1)
        self.action_space = spaces.Box(-bound, bound, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=episode_seed(seed))
        obs = self.task.reset(self.np_random)[0]
        return obs, _info(self.task)

    def step(self, action):
        obs, reward, ended = self.task.step(_in_space(action, self.action_space)[None])
        alive = self.task.alive()[0]
        r = float(reward[0][alive].mean()) if alive.any() else 0.0
        return obs[0], r, not alive.any(), ended, _info(self.task)


class SingleAgentEnv(gym.Env):
    """One agent of the swarm learns; the others follow the scenario's law (their own command).

    Parameters
    ----------
    scenario : as :class:`SwarmGymEnv`; agent : the index of the learning agent (0-based).
    **options : as :class:`SwarmGymEnv`.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario, agent: int = 0, render_mode: str | None = None, **options):
        check_render_mode(render_mode, self.metadata)
        self.render_mode = render_mode
        self.task = SwarmTask(scenario, **options)
        self.agent = whole_number(agent, "agent", 0, self.task.n_agents - 1)
        self.observation_space = _observation_space(self.task, (self.task.obs_size,))
        bound = np.full(3, self.task.action_bound[self.agent])
        self.action_space = spaces.Box(-bound, bound, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=episode_seed(seed))
        obs = self.task.reset(self.np_random)
        return obs[0, self.agent], _info(self.task)

    def step(self, action):
        # the others' actions: their law's command itself (acceleration), or no residual
        mine = _in_space(action, self.action_space)  # checked before anything is asked of the episode
        others = self.task.law_command() if self.task.action == "acceleration" else np.zeros((1, self.task.n_agents, 3))
        others[0, self.agent] = mine
        obs, reward, ended = self.task.step(others)
        alive = bool(self.task.alive()[0, self.agent])
        return obs[0, self.agent], float(reward[0, self.agent]), not alive, ended, _info(self.task)


class SwarmVectorEnv(VectorEnv):
    """B swarms in one array step (:class:`~swarmfield.engine.stepper.Stepper` over (B, N, 3)).

    Each sub-environment is a :class:`SwarmGymEnv`'s swarm; all B share one run (one array step),
    so their episodes have the scenario's duration and end together. Autoreset is Gymnasium's
    next-step mode: the call after the last one of an episode resets every swarm and ignores its
    actions. ``info`` follows Gymnasium's vector API: each key an array of B values with its mask
    ``_key`` (``t``, the time, the same in every swarm). ``reset(seed=...)`` takes an int or a
    list of B ints; the swarms share one run, so a list seeds the batch as a whole (the same list,
    the same episode), not each swarm as a :class:`SwarmGymEnv` of that seed would be.

    Parameters
    ----------
    scenario : as :class:`SwarmGymEnv`; num_envs : B, a whole number with B N at most
        :data:`~swarmfield.envs.task.MAX_AGENT_STEPS`.
    **options : as :class:`SwarmGymEnv`.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, scenario, num_envs: int = 8, render_mode: str | None = None, **options):
        check_render_mode(render_mode, self.metadata)
        self.render_mode = render_mode
        num_envs = whole_number(num_envs, "num_envs")
        try:
            self.task = SwarmTask(scenario, swarms=num_envs, **options)
        except ValueError as exc:  # the task's name for B is this class's num_envs
            text = str(exc)
            if not text.startswith("swarms:"):
                raise
            raise ValueError("num_envs:" + text[len("swarms:") :]) from None
        self.num_envs = num_envs
        N, D = self.task.n_agents, self.task.obs_size
        self.single_observation_space = _observation_space(self.task, (N, D))
        bound = np.repeat(self.task.action_bound[:, None], 3, axis=1)
        self.single_action_space = spaces.Box(-bound, bound, dtype=np.float64)
        self.observation_space = _observation_space(self.task, (self.num_envs, N, D))
        self.action_space = spaces.Box(
            np.broadcast_to(-bound, (self.num_envs, N, 3)),
            np.broadcast_to(bound, (self.num_envs, N, 3)),
            dtype=np.float64,
        )
        self._ended = False

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, (list, tuple)):  # Gymnasium's vector form: one seed per sub-environment
            if len(seed) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds (one per swarm), got {len(seed)}")
            seeds = [whole_number(k, f"seed[{i}]", 0) for i, k in enumerate(seed)]
            self._np_random = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seeds)))
            self._np_random_seed = seeds[0]
        else:
            super().reset(seed=episode_seed(seed))
        self._ended = False
        return self.task.reset(self.np_random), self._info()

    def _info(self) -> dict[str, np.ndarray]:
        """Gymnasium's vector info: each key's B values and its mask ``_key`` (every swarm has it)."""
        B = self.num_envs
        return {"t": np.full(B, self.task.stepper.t), "_t": np.ones(B, dtype=bool)}

    def step(self, actions):
        B = self.num_envs
        actions = _in_space(actions, self.action_space, "actions")  # checked even when ignored
        if self._ended:  # next-step autoreset
            obs, info = self.reset()
            return obs, np.zeros(B), np.zeros(B, dtype=bool), np.zeros(B, dtype=bool), info
        obs, reward, ended = self.task.step(actions)
        alive = self.task.alive()
        counted = np.where(alive, reward, 0.0).sum(axis=1)
        r = np.divide(counted, alive.sum(axis=1), out=np.zeros(B), where=alive.any(axis=1))
        self._ended = ended or not alive.any(axis=1).all()
        terminated = ~alive.any(axis=1)
        truncated = np.full(B, ended) & ~terminated
        if self._ended and not ended:
            truncated = ~terminated  # one swarm gone whole: the shared run ends for all
        return obs, r, terminated, truncated, self._info()

"""Gymnasium environments: the whole swarm, one agent among law-following others, and B swarms at once.

Observations, actions and rewards are those of :class:`~swarmfield.envs.task.SwarmTask`. An action
whose shape is not the action space's is a ValueError naming the shape expected (nothing is
reshaped: a transposed or flattened array would command the wrong agents and axes). Every
environment is seeded by ``reset(seed=...)`` (Gymnasium's ``np_random``, which draws each
episode's run seed and start) and deterministic: the same seed and actions give the same
episode, bit for bit.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from swarmfield.envs.task import SwarmTask, action_array

__all__ = ["SwarmGymEnv", "SingleAgentEnv", "SwarmVectorEnv"]


def _observation_space(task: SwarmTask, shape: tuple[int, ...]) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float64)


def _info(task: SwarmTask) -> dict[str, Any]:
    st = task.stepper
    return {"t": st.t, "alive": task.alive(), "law_command": task.law_command()}


class SwarmGymEnv(gym.Env):
    """The whole swarm as one Gymnasium agent: observation (N, D), action (N, 3), reward the mean of the agents'.

    Parameters
    ----------
    scenario : a built-in name, a file or a loaded scenario.
    **options : those of :class:`~swarmfield.envs.task.SwarmTask` (``action``, ``law``,
        ``neighbours``, ``reward``, ``start_jitter``, ``action_bound``).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario, **options):
        self.task = SwarmTask(scenario, **options)
        N, D = self.task.n_agents, self.task.obs_size
        self.observation_space = _observation_space(self.task, (N, D))
        bound = np.repeat(self.task.action_bound[:, None], 3, axis=1)
        self.action_space = spaces.Box(-bound, bound, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.task.reset(self.np_random)[0]
        return obs, _info(self.task)

    def step(self, action):
        obs, reward, ended = self.task.step(action_array(action, self.action_space.shape)[None])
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

    def __init__(self, scenario, agent: int = 0, **options):
        self.task = SwarmTask(scenario, **options)
        if not 0 <= int(agent) < self.task.n_agents:
            raise ValueError(f"agent: must be in 0..{self.task.n_agents - 1} (got {agent!r})")
        self.agent = int(agent)
        self.observation_space = _observation_space(self.task, (self.task.obs_size,))
        bound = np.full(3, self.task.action_bound[self.agent])
        self.action_space = spaces.Box(-bound, bound, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.task.reset(self.np_random)
        return obs[0, self.agent], _info(self.task)

    def step(self, action):
        # the others' actions: their law's command itself (acceleration), or no residual
        others = self.task.law_command() if self.task.action == "acceleration" else np.zeros((1, self.task.n_agents, 3))
        others[0, self.agent] = action_array(action, self.action_space.shape)
        obs, reward, ended = self.task.step(others)
        alive = bool(self.task.alive()[0, self.agent])
        return obs[0, self.agent], float(reward[0, self.agent]), not alive, ended, _info(self.task)


class SwarmVectorEnv(VectorEnv):
    """B swarms in one array step (:class:`~swarmfield.engine.stepper.Stepper` over (B, N, 3)).

    Each sub-environment is a :class:`SwarmGymEnv`'s swarm; all B share one run (one array step),
    so their episodes have the scenario's duration and end together. Autoreset is Gymnasium's
    next-step mode: the call after the last one of an episode resets every swarm and ignores its
    actions.

    Parameters
    ----------
    scenario : as :class:`SwarmGymEnv`; num_envs : B.
    **options : as :class:`SwarmGymEnv`.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, scenario, num_envs: int = 8, **options):
        self.task = SwarmTask(scenario, swarms=num_envs, **options)
        self.num_envs = int(num_envs)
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

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._ended = False
        return self.task.reset(self.np_random), {"t": 0.0}

    def step(self, actions):
        B = self.num_envs
        actions = action_array(actions, self.action_space.shape, "actions")  # checked even when ignored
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
        return obs, r, terminated, truncated, {"t": self.task.stepper.t}

"""A PettingZoo ``ParallelEnv``: one agent per UAV, each with its own observation, action and reward.

Agents are named ``uav_0`` ... ``uav_{N-1}`` (0-based, the scenario's order). Observations,
actions and rewards are those of :class:`~swarmfield.envs.task.SwarmTask`; an agent that vanishes
(a ``faults`` entry) is terminated and leaves ``agents``; every agent is truncated at the end of
the scenario's duration. Each agent's action has shape (3,), exactly, of real numbers: any other
shape or dtype is a ValueError naming the agent and what was expected; one outside its action
space's box is clipped to it. ``step`` takes a dict with one action for each live agent (``agents``),
as PettingZoo's parallel API does: anything but a dict, an unknown or departed agent, or a live agent
left out is a ValueError naming ``actions`` (and the agents). ``reset(seed=...)`` takes None or a
whole number >= 0 of any integer type (numpy's too); anything else is a ValueError naming ``seed``.
``step`` before ``reset`` is a RuntimeError saying to call reset().
``render_mode``: None only (``metadata["render_modes"]`` is empty).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarmfield.envs.task import SwarmTask, action_array, clip_to, episode_seed

__all__ = ["SwarmParallelEnv"]


class SwarmParallelEnv(ParallelEnv):
    """The swarm of ``scenario`` as a PettingZoo parallel environment.

    Parameters
    ----------
    scenario : a built-in name, a file or a loaded scenario.
    **options : those of :class:`~swarmfield.envs.task.SwarmTask` (``action``, ``law``,
        ``neighbours``, ``reward``, ``start_jitter``, ``action_bound``).
    """

    metadata = {"name": "swarmfield_v0", "render_modes": []}

    def __init__(self, scenario, render_mode: str | None = None, **options):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: {render_mode!r} is not supported (metadata['render_modes'] is "
                f"{self.metadata['render_modes']!r}: only None; draw a run with swarmfield run --video or --view)"
            )
        self.task = SwarmTask(scenario, **options)
        self.possible_agents = [f"uav_{i}" for i in range(self.task.n_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._rng = np.random.default_rng()
        # one space object per agent, the same at every call (PettingZoo seeds them)
        self._observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, shape=(self.task.obs_size,), dtype=np.float64) for a in self.possible_agents
        }
        self._action_spaces = {
            a: spaces.Box(
                -np.full(3, self.task.action_bound[i]), np.full(3, self.task.action_bound[i]), dtype=np.float64
            )
            for a, i in self._index.items()
        }

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        seed = episode_seed(seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        obs = self.task.reset(self._rng)[0]
        self.agents = list(self.possible_agents)
        return {a: obs[i] for a, i in self._index.items()}, self._infos()

    def _infos(self) -> dict:
        command = self.task.law_command()[0]
        return {a: {"t": self.task.stepper.t, "law_command": command[self._index[a]]} for a in self.agents}

    def step(self, actions: dict):
        """One action for each live agent (a dict agent -> action); returns PettingZoo's five dicts."""
        st = self.task.stepper
        if st is None:
            raise RuntimeError("no episode yet: call reset() before step()")
        if st.done:
            raise RuntimeError("the episode has ended: call reset() to start another")
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"actions: expected a dict agent -> action (of the live agents {self.agents[:3]}...), "
                f"got {type(actions).__name__}"
            )
        unknown = [k for k in actions if k not in self.agents]
        if unknown:
            raise ValueError(f"actions: {unknown[0]!r} is not a live agent")
        a = np.zeros((1, self.task.n_agents, 3))
        for agent, act in actions.items():
            space, what = self._action_spaces[agent], f"actions[{agent!r}]"
            a[0, self._index[agent]] = clip_to(action_array(act, (3,), what), space.low, space.high, what)
        missing = [g for g in self.agents if g not in actions]
        if missing:  # PettingZoo's parallel API: one action per live agent, as parallel_api_test steps
            shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            raise ValueError(f"actions: no action for the live agents {shown} (give one for each of env.agents)")
        live = list(self.agents)
        obs, reward, ended = self.task.step(a)
        alive = self.task.alive()[0]
        observations = {g: obs[0, self._index[g]] for g in live}
        rewards = {g: float(reward[0, self._index[g]]) for g in live}
        terminations = {g: not bool(alive[self._index[g]]) for g in live}
        truncations = {g: bool(ended) and not terminations[g] for g in live}
        infos = {g: {"t": self.task.stepper.t} for g in live}
        self.agents = [g for g in live if not (terminations[g] or truncations[g])]
        return observations, rewards, terminations, truncations, infos

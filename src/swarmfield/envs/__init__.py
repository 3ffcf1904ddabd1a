"""Reinforcement-learning environments over swarmfield's runs (the ``rl`` extra: Gymnasium, PettingZoo).

- :class:`SwarmParallelEnv`: PettingZoo ``ParallelEnv``, one agent per UAV.
- :class:`SwarmGymEnv`: Gymnasium, the whole swarm as one agent.
- :class:`SingleAgentEnv`: Gymnasium, one agent learning among law-following others.
- :class:`SwarmVectorEnv`: Gymnasium ``VectorEnv``, B swarms in one array step.

What they observe, do and earn: :mod:`swarmfield.envs.task`; ``docs/envs.md`` has examples.
"""

from __future__ import annotations

from importlib import import_module

from swarmfield.extras import missing_extra

__all__ = ["SwarmParallelEnv", "SwarmGymEnv", "SingleAgentEnv", "SwarmVectorEnv", "SwarmTask"]

_WHERE = {
    "SwarmParallelEnv": "swarmfield.envs.parallel",
    "SwarmGymEnv": "swarmfield.envs.gym",
    "SingleAgentEnv": "swarmfield.envs.gym",
    "SwarmVectorEnv": "swarmfield.envs.gym",
    "SwarmTask": "swarmfield.envs.task",
}


def __getattr__(name: str):
    # imported on first use: the environments need the ``rl`` extra, the task does not
    if name not in _WHERE:
        raise AttributeError(f"module 'swarmfield.envs' has no attribute {name!r}")
    try:
        return getattr(import_module(_WHERE[name]), name)
    except ModuleNotFoundError as err:
        missing = missing_extra(err, f"swarmfield.envs.{name}")
        if missing is None:
            raise
        raise missing from None

"""Two policies on the thesis's Case I through the PettingZoo environment: random, and the law itself.

Trains nothing: it shows the loop a learner would run and what the reward says. The action is a
residual on the thesis's law, so a zero residual flies the law (the trajectory of
``swarmfield run case1 --set controller.sample_period=0.01``) and a random residual disturbs it.

    pip install ".[rl]"              # in the clone's root; from a wheel: pip install "swarmfield[rl]"
    python examples/rl_policies.py [--duration SECONDS] [--seed N]
"""

from __future__ import annotations

import argparse

import numpy as np

from swarmfield.envs import SwarmParallelEnv
from swarmfield.scenario.load import load_scenario


def episode(env: SwarmParallelEnv, policy, seed: int) -> float:
    """The swarm's return (the sum of every agent's reward over the episode)."""
    observations, _ = env.reset(seed=seed)
    total = 0.0
    while env.agents:
        actions = {agent: policy(agent, observations[agent]) for agent in env.agents}
        observations, rewards, _, _, _ = env.step(actions)
        total += sum(rewards.values())
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="episode length, s (Case I's own: 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    scenario = load_scenario("case1", [f"duration={args.duration}", "controller.sample_period=0.01"])
    env = SwarmParallelEnv(scenario, action="residual", reward={"alignment": 1.0, "separation": 10.0, "effort": 0.01})
    rng = np.random.default_rng(args.seed)

    def random_policy(agent, _obs):
        space = env.action_space(agent)
        return rng.uniform(space.low, space.high)

    def law_policy(_agent, _obs):
        return np.zeros(3)  # no residual: the thesis's law

    print(f"Case I, {args.duration:g} s, control period 0.01 s, {len(env.possible_agents)} agents")
    print(f"random return: {episode(env, random_policy, args.seed):.6g}")
    print(f"law-following return: {episode(env, law_policy, args.seed):.6g}")


if __name__ == "__main__":
    main()

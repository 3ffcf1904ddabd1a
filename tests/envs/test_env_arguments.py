"""Seeds, actions and start jitter the environments are given: numpy integers are seeds, anything
else is a ValueError naming the argument; a parallel step wants one action per live agent."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from swarmfield.envs import SingleAgentEnv, SwarmGymEnv, SwarmParallelEnv, SwarmVectorEnv  # noqa: E402

SHORT = "case1"
OPTIONS = {}


def _envs():
    return [
        SwarmGymEnv(SHORT, **OPTIONS),
        SingleAgentEnv(SHORT, agent=1, **OPTIONS),
        SwarmVectorEnv(SHORT, num_envs=2, **OPTIONS),
        SwarmParallelEnv(SHORT, **OPTIONS),
    ]


def _first(obs):
    return obs["uav_0"] if isinstance(obs, dict) else obs


@pytest.mark.parametrize("kind", [np.int64, np.int32, np.uint8])
def test_a_numpy_integer_seed_is_that_seed(kind):
    for env, again in zip(_envs(), _envs()):
        got = _first(env.reset(seed=kind(3))[0])
        want = _first(again.reset(seed=3)[0])
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", [-1, 1.5, np.float64(2.0), True, "3", np.int64(-4)])
def test_a_seed_that_is_no_whole_number_at_least_zero_names_seed(seed):
    for env in _envs():
        with pytest.raises(ValueError, match=r"^seed: "):
            env.reset(seed=seed)


def test_a_parallel_step_that_is_no_dict_names_actions():
    env = SwarmParallelEnv(SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^actions: expected a dict agent -> action.*ndarray"):
        env.step(np.zeros((env.task.n_agents, 3)))
    assert env.task.stepper.t == 0.0


def test_a_parallel_step_leaving_out_live_agents_lists_them():
    env = SwarmParallelEnv(SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^actions: no action for the live agents uav_1, uav_2"):
        env.step({"uav_0": np.zeros(3)})
    assert env.task.stepper.t == 0.0
    env.step({a: np.zeros(3) for a in env.agents})  # one for each: it steps
    assert env.task.stepper.t > 0.0


@pytest.mark.parametrize("jitter", [1e300, 1e6])
def test_a_start_jitter_beyond_the_scenarios_scale_is_refused(jitter):
    for make in (SwarmGymEnv, SwarmParallelEnv):
        with pytest.raises(ValueError, match=r"^start_jitter: must be at most \d"):
            make(SHORT, start_jitter=jitter)
    SwarmGymEnv(SHORT, start_jitter=0.5).reset(seed=0)  # within: taken

"""The RL environments: the APIs' own checkers, the law-following policy is the simulator, seeding, rewards."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test  # noqa: E402

from swarmfield.engine.run import simulate  # noqa: E402
from swarmfield.engine.stepper import Stepper  # noqa: E402
from swarmfield.envs import SingleAgentEnv, SwarmGymEnv, SwarmParallelEnv, SwarmTask, SwarmVectorEnv  # noqa: E402
from swarmfield.scenario.generators import build_swarm  # noqa: E402
from swarmfield.scenario.load import load_scenario  # noqa: E402

SHORT = ["controller.sample_period=0.01", "duration=0.5"]


@pytest.fixture(scope="module")
def short():
    return load_scenario("case1", SHORT)


def test_parallel_env_passes_pettingzoo_api_test(short):
    parallel_api_test(SwarmParallelEnv(short, start_jitter=0.2), num_cycles=100)


@pytest.mark.parametrize("action", ["acceleration", "residual"])
def test_gym_envs_pass_gymnasiums_checker(short, action):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its advice on unbounded observations and unnormalised actions
        check_env(SwarmGymEnv(short, action=action, start_jitter=0.2), skip_render_check=True)
        check_env(SingleAgentEnv(short, agent=3, action=action), skip_render_check=True)


@pytest.mark.parametrize("make", [lambda scn: SwarmGymEnv(scn), lambda scn: SingleAgentEnv(scn, agent=2)])
def test_a_one_swarm_envs_info_is_the_swarms_not_a_batch_of_one(short, make):
    """info['alive'] was (1, N) and info['law_command'] (1, N, 3): a batch axis the env has not."""
    env = make(short)
    n = short.n_agents
    _, info = env.reset(seed=1)
    assert info["alive"].shape == (n,) and info["alive"].dtype == bool and info["alive"].all()
    assert info["law_command"].shape == (n, 3)
    *_, info = env.step(env.action_space.sample())
    assert info["alive"].shape == (n,) and info["law_command"].shape == (n, 3)


def test_a_stepper_on_its_own_commands_is_the_simulator():
    scn = load_scenario("case1", ["controller.sample_period=0.02", "controller.law=olfati_saber", "duration=1.5"])
    st = Stepper(scn, fields=("positions", "velocities"))
    while st.advance():
        pass
    mine, ref = st.result()[0], simulate(scn)
    np.testing.assert_array_equal(mine.positions, ref.positions)
    np.testing.assert_array_equal(mine.velocities, ref.velocities)


def test_the_law_following_policy_flies_the_simulators_trajectory():
    """Zero residual on the thesis's law: every observation is the state of ``swarmfield run`` at the
    same sampled controller (to rounding: none, it is the same arithmetic)."""
    scn = load_scenario("case1", ["controller.sample_period=0.01", "duration=2"])
    ref = simulate(scn)
    env = SwarmGymEnv(scn, action="residual")
    obs, _ = env.reset(seed=0)
    hold = 10
    np.testing.assert_array_equal(obs[:, 0:3], ref.positions[0])
    k, ended = 0, False
    while not ended:
        obs, _, _, ended, _ = env.step(np.zeros((5, 3)))
        k += 1
        np.testing.assert_allclose(obs[:, 0:3], ref.positions[min(k * hold, len(ref.t) - 1)], rtol=0, atol=1e-12)
        np.testing.assert_allclose(obs[:, 3:6], ref.velocities[min(k * hold, len(ref.t) - 1)], rtol=0, atol=1e-12)
    assert k == env.task.episode_steps == 200


def test_the_alignment_reward_is_the_integral_of_the_velocity_error():
    scn = load_scenario("case1", ["controller.sample_period=0.01", "duration=1"])
    ref = simulate(scn)
    env = SwarmParallelEnv(scn, action="residual", reward={"alignment": 1.0, "separation": 0.0})
    env.reset(seed=1)
    total = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        _, rewards, _, _, _ = env.step({a: np.zeros(3) for a in env.agents})
        for a, r in rewards.items():
            total[a] += r
    e = ref.velocities - ref.targets[0]
    expected = -scn.dt * np.einsum("tnk,tnk->n", e, e)  # every sample, left Riemann sum, dt each
    np.testing.assert_allclose([total[f"uav_{i}"] for i in range(5)], expected, rtol=1e-12)


def test_seeded_and_deterministic(short):
    def episode(seed):
        env = SwarmGymEnv(short, start_jitter=0.3)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        for _ in range(10):
            obs, r, *_ = env.step(env.action_space.sample())
            seen.append(obs)
        return np.stack(seen)

    np.testing.assert_array_equal(episode(4), episode(4))
    assert not np.array_equal(episode(4)[0], episode(5)[0])  # another seed, another start


def test_observation_layout_and_sensing_range():
    scn = load_scenario("case1", [*SHORT, "swarm.sensing_range=3.0", "obstacles=[{position: [50, 0, 0]}]"])
    task = SwarmTask(scn, neighbours=2)
    obs = task.reset(np.random.default_rng(0))[0]
    x = task.stepper.x[0]
    assert obs.shape == (5, 13 + 7 * 2)
    np.testing.assert_array_equal(obs[:, 0:3], x)
    np.testing.assert_array_equal(obs[:, 9], 1.0)
    np.testing.assert_allclose(obs[:, 10:13], np.array([50.0, 0.0, 0.0]) - x)
    d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.diag(np.full(5, np.inf))
    for i in range(5):
        order = [j for j in np.argsort(d[i], kind="stable") if d[i, j] <= 3.0][:2]
        for slot in range(2):
            flag, rel = obs[i, 13 + 7 * slot], obs[i, 14 + 7 * slot : 17 + 7 * slot]
            if slot < len(order):
                assert flag == 1.0
                np.testing.assert_allclose(rel, x[order[slot]] - x[i])
            else:
                assert flag == 0.0 and not rel.any()


def test_vector_env_runs_b_swarms_each_as_it_would_alone(short):
    vec = SwarmVectorEnv(short, num_envs=3, action="residual", start_jitter=0.3)
    obs, _ = vec.reset(seed=2)
    assert obs.shape == (3, 5, vec.task.obs_size) and vec.action_space.shape == (3, 5, 3)
    starts = np.array(vec.task.stepper.x)
    steps, ended = 0, np.zeros(3, dtype=bool)
    while not ended.all():
        obs, rewards, terminated, ended, _ = vec.step(np.zeros((3, 5, 3)))
        steps += 1
        assert rewards.shape == (3,) and not terminated.any()
    assert steps == vec.task.episode_steps
    final = obs[..., 0:3]
    alone = Stepper(vec.task.stepper.scenario, starts[1:2], build_swarm(short).velocities[None])
    while alone.advance():
        pass
    np.testing.assert_array_equal(final[1], alone.x[0])  # a swarm of the batch is that start alone
    _, rewards, *_ = vec.step(np.zeros((3, 5, 3)))  # next-step autoreset: a new episode, no reward
    assert not rewards.any() and vec.task.stepper.t == 0.0


def test_a_vanished_agent_leaves_the_parallel_env():
    scn = load_scenario("case1", [*SHORT, "faults=[{agents: [2], kind: vanish, at: 0.2}]"])
    env = SwarmParallelEnv(scn)
    env.reset(seed=0)
    gone_at = None
    while env.agents:
        _, _, terminated, truncated, _ = env.step({a: np.zeros(3) for a in env.agents})
        if terminated.get("uav_2"):
            gone_at = env.task.stepper.t
            assert "uav_2" not in env.agents and len(env.agents) == 4
    assert gone_at == pytest.approx(0.2)  # the sample at its time sees it gone


@pytest.mark.parametrize(
    "options, field",
    [
        ({"action": "velocity"}, "action"),
        ({"reward": {"cohesion": 1.0}}, "reward.cohesion"),
        ({"reward": {"alignment": -1.0}}, "reward.alignment"),
        ({"neighbours": 0}, "neighbours"),
        ({"start_jitter": -1.0}, "start_jitter"),
    ],
)
def test_bad_options_name_the_field(short, options, field):
    with pytest.raises(ValueError, match=field):
        SwarmGymEnv(short, **options)


def test_an_unknown_law_names_the_field():
    from swarmfield.errors import ScenarioError

    with pytest.raises(ScenarioError, match="law"):
        SwarmParallelEnv("case1", law="no_such_law")


def test_example_prints_the_returns_of_a_random_and_a_law_following_policy():
    example = Path(__file__).parents[2] / "examples" / "rl_policies.py"
    out = subprocess.run(
        [sys.executable, str(example), "--duration", "1"], capture_output=True, text=True, check=True
    ).stdout
    returns = dict(line.split(": ") for line in out.strip().splitlines() if ": " in line)
    assert float(returns["law-following return"]) > float(returns["random return"])


#: Actions holding as many numbers as a 5-agent swarm's (5, 3) in other shapes: transposed, flat,
#: with an extra axis, too few agents; and a scalar. None may be reshaped into the agents' commands.
WRONG = [(3, 5), (15,), (5, 3, 1), (4, 3), ()]


@pytest.mark.parametrize("shape", WRONG)
def test_every_env_refuses_an_action_of_another_shape_naming_the_expected_one(short, shape):
    """Each env form, stepped with an action of the wrong shape: a ValueError naming the action
    space's shape, and the episode where it was (nothing stepped)."""
    swarm = SwarmGymEnv(short)
    swarm.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(5, 3\)"):
        swarm.step(np.zeros(shape))
    assert swarm.task.stepper.t == 0.0

    vec = SwarmVectorEnv(short, num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(2, 5, 3\)"):
        vec.step(np.zeros((2, *shape)))
    with pytest.raises(ValueError, match=r"expected shape \(2, 5, 3\)"):
        vec.step(np.zeros((5, 3)))  # one swarm's action for a batch of two
    assert vec.task.stepper.t == 0.0

    single = SingleAgentEnv(short, agent=1)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(3,\)"):
        single.step(np.zeros(shape if shape != () else (1,)))
    assert single.task.stepper.t == 0.0

    par = SwarmParallelEnv(short)
    par.reset(seed=0)
    one = {(3, 5): (1, 3), (15,): (3, 1), (5, 3, 1): (1, 3, 1), (4, 3): (4,), (): ()}[shape]
    actions = {a: np.zeros(3) for a in par.agents} | {"uav_2": np.zeros(one)}
    with pytest.raises(ValueError, match=r"uav_2.*expected shape \(3,\)"):
        par.step(actions)
    assert par.task.stepper.t == 0.0


def test_an_action_that_is_not_numbers_is_a_value_error(short):
    env = SwarmGymEnv(short)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action.*\(5, 3\)"):
        env.step([["a", "b", "c"]] * 5)
    with pytest.raises(ValueError, match=r"action.*\(5, 3\)"):
        env.step(np.zeros((5, 2)).tolist() + [[0.0]])  # ragged


UNBOUNDED = [*SHORT, "swarm.max_acceleration=null"]  # the action space's bound is action_bound's 10


def test_an_action_outside_the_box_is_clipped_to_it():
    """Without max_acceleration, 1e3 commands what the bound 10 does, bit for bit, in every env form."""
    scn = load_scenario("case1", UNBOUNDED)
    runs = []
    for value in (1e3, 10.0):
        env = SwarmGymEnv(scn)
        env.reset(seed=0)
        obs, r, *_ = env.step(np.full((5, 3), value))
        runs.append((obs, r))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    par = []
    for value in (-1e3, -10.0):
        env = SwarmParallelEnv(scn)
        env.reset(seed=0)
        obs, *_ = env.step({a: np.full(3, value) for a in env.agents})
        par.append(obs["uav_1"])
    np.testing.assert_array_equal(par[0], par[1])


def test_a_state_that_overflows_is_an_error_never_the_best_reward():
    from swarmfield.errors import DivergenceError

    env = SwarmGymEnv(load_scenario("case1", UNBOUNDED), action_bound=1e200)
    env.reset(seed=0)
    with pytest.raises(DivergenceError, match="no longer finite"):
        env.step(np.full((5, 3), 1e200))  # velocities of 1e198: |v - v*|^2 is inf


@pytest.mark.parametrize("bad", [np.ones((5, 3), complex), np.ones((5, 3), bool), np.full((5, 3), "1.5")])
def test_an_action_of_another_dtype_is_a_value_error_naming_it(short, bad):
    env = SwarmGymEnv(short)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"action: expected real numbers.*\(5, 3\).*dtype {bad.dtype}"):
        env.step(bad)
    par = SwarmParallelEnv(short)
    par.reset(seed=0)
    with pytest.raises(ValueError, match=rf"uav_0.*dtype {bad.dtype}"):
        par.step({"uav_0": bad[0]})
    assert env.task.stepper.t == 0.0 and par.task.stepper.t == 0.0


def test_step_before_reset_and_after_the_end_say_to_call_reset(short):
    envs = [
        SwarmGymEnv(short),
        SingleAgentEnv(short, agent=1),
        SwarmVectorEnv(short, num_envs=2),
        SwarmParallelEnv(short),
    ]
    acts = [np.zeros((5, 3)), np.zeros(3), np.zeros((2, 5, 3)), {"uav_0": np.zeros(3)}]
    for env, act in zip(envs, acts):
        with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
            env.step(act)
    for env, act in zip(envs[:2], acts[:2]):
        env.reset(seed=0)
        while not env.step(act)[3]:
            pass
        with pytest.raises(RuntimeError, match=r"episode has ended: call reset\(\)"):
            env.step(act)


@pytest.mark.parametrize("make", [SwarmGymEnv, SingleAgentEnv, SwarmVectorEnv, SwarmParallelEnv])
def test_render_mode_none_is_accepted_and_others_are_refused_naming_the_modes(short, make):
    assert make(short, render_mode=None).render_mode is None
    with pytest.raises(ValueError, match=r"render_mode: 'rgb_array'.*render_modes"):
        make(short, render_mode="rgb_array")


def test_vector_env_infos_are_arrays_with_masks_and_a_list_of_seeds_is_taken(short):
    vec = SwarmVectorEnv(short, num_envs=3)
    obs, info = vec.reset(seed=[1, 2, 3])
    assert info["t"].shape == (3,) and info["_t"].dtype == bool and info["_t"].all()
    _, _, _, _, info = vec.step(np.zeros((3, 5, 3)))
    np.testing.assert_allclose(info["t"], 0.01)
    again, _ = SwarmVectorEnv(short, num_envs=3).reset(seed=[1, 2, 3])
    np.testing.assert_array_equal(obs, again)
    with pytest.raises(ValueError, match="seed: expected 3 seeds"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match=r"seed\[1\]: must be a whole number"):
        vec.reset(seed=[1, 2.5, 3])


@pytest.mark.parametrize(
    "make, options, field",
    [
        (SwarmGymEnv, {"start_jitter": "x"}, "start_jitter"),
        (SwarmGymEnv, {"action_bound": None}, "action_bound"),
        (SwarmGymEnv, {"neighbours": 2.5}, "neighbours"),
        (SwarmVectorEnv, {"num_envs": 2.5}, "num_envs"),
        (SwarmVectorEnv, {"num_envs": 0}, "num_envs"),
        (SwarmVectorEnv, {"num_envs": 10**9}, "num_envs"),  # 5e9 agents: one line before any memory
        (SingleAgentEnv, {"agent": 1.7}, "agent"),
        (SingleAgentEnv, {"agent": True}, "agent"),
        (SingleAgentEnv, {"agent": 5}, "agent"),
    ],
)
def test_option_types_and_bounds_are_value_errors_naming_the_option(short, make, options, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        make(short, **options)


def test_numpy_numbers_are_taken_as_options(short):
    env = SwarmGymEnv(
        short, reward={"alignment": np.float32(1.0)}, start_jitter=np.float64(0.1), neighbours=np.int64(2)
    )
    assert env.task.weights.alignment == 1.0 and env.task.neighbours == 2
    assert SingleAgentEnv(short, agent=np.int32(2)).agent == 2

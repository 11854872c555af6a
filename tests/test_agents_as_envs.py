import numpy as np
import pytest
from _simple_spread import simple_spread
from stable_baselines3.common.vec_env import VecMonitor

from sb3_pemaddpg.common.agents_as_envs import AgentsVecEnv, make_agents_vec_env, unwrap_agents_vec_env
from sb3_pemaddpg.common.probe_envs import CountingProbeEnv, TargetProbeEnv


def _counting_vec_env(n_copies: int = 2, **kwargs) -> AgentsVecEnv:
    env_kwargs = {k: kwargs.pop(k) for k in ("max_steps", "terminate_at", "stagger") if k in kwargs}
    return AgentsVecEnv([lambda: CountingProbeEnv(**env_kwargs)] * n_copies, **kwargs)


def _zero_actions(env) -> np.ndarray:
    return np.zeros((env.num_envs, *env.action_space.shape), dtype=np.float32)


def test_shapes_and_spaces():
    env = _counting_vec_env(n_copies=2)
    assert env.num_envs == 6 and env.n_agents == 3 and env.n_copies == 2
    assert env.observation_space.shape == (3,) and env.action_space.shape == (2,)
    obs = env.reset()
    assert obs.shape == (6, 3) and obs.dtype == np.float32
    # Sub-env copy * n_agents + agent: the agent index is obs[:, 0].
    np.testing.assert_array_equal(obs[:, 0], [0, 1, 2, 0, 1, 2])
    obs, rewards, dones, infos = env.step(_zero_actions(env))
    assert obs.shape == (6, 3) and rewards.shape == (6,) and dones.shape == (6,) and len(infos) == 6


def test_agent_id_and_state_appended():
    env = _counting_vec_env(n_copies=2, agent_id=True, global_state=True)
    assert env.observation_space.shape == (3 + 3 + 2,) and env.actor_obs_dim == 6 and env.state_dim == 2
    obs = env.reset()
    np.testing.assert_array_equal(obs[:, 3:6], np.tile(np.eye(3), (2, 1)))
    np.testing.assert_array_equal(obs[:, 6:], np.tile([0, 0], (6, 1)))
    obs, *_ = env.step(_zero_actions(env))
    np.testing.assert_array_equal(obs[:, 6:], np.tile([-1, 0.5], (6, 1)))
    # The local observation stays in front.
    np.testing.assert_array_equal(obs[:, :2], np.tile([[0, 1], [1, 1], [2, 1]], (2, 1)))


def test_per_agent_rewards_equal_the_env_rewards():
    env = _counting_vec_env(n_copies=2)
    env.reset()
    actions = _zero_actions(env)
    actions[:, 0] = np.linspace(-0.5, 0.5, 6)
    _, rewards, _, infos = env.step(actions)
    expected = [10.0 * (i % 3) + 1 + actions[i, 0] for i in range(6)]
    np.testing.assert_allclose(rewards, expected, rtol=1e-6)
    # The agent's own info dict is forwarded.
    assert [info["step"] for info in infos] == [1] * 6


def test_mpe_rewards_match_the_parallel_env():
    vec_env = AgentsVecEnv([simple_spread])
    reference = simple_spread()
    vec_env.seed(3)
    obs = vec_env.reset()
    ref_obs, _ = reference.reset(seed=3)
    np.testing.assert_allclose(obs, np.stack([ref_obs[a] for a in reference.possible_agents]))
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = rng.random((3, 5), dtype=np.float32)
        obs, rewards, _, _ = vec_env.step(actions)
        ref_obs, ref_rewards, *_ = reference.step(dict(zip(reference.possible_agents, actions)))
        np.testing.assert_allclose(rewards, [ref_rewards[a] for a in reference.possible_agents], rtol=1e-6)
        np.testing.assert_allclose(obs, np.stack([ref_obs[a] for a in reference.possible_agents]), rtol=1e-6)


@pytest.mark.parametrize("terminate_at", [None, 2])
def test_truncation_termination_terminal_observation_and_auto_reset(terminate_at):
    env = _counting_vec_env(n_copies=2, max_steps=3, terminate_at=terminate_at, global_state=True)
    env.reset()
    last_step = terminate_at or 3
    for t in range(1, last_step + 1):
        obs, _, dones, infos = env.step(_zero_actions(env))
        assert dones.all() == (t == last_step) and dones.any() == (t == last_step)
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] == (terminate_at is None)
        # The terminal observation is the one of the last step, the returned one is after the reset.
        np.testing.assert_array_equal(info["terminal_observation"][:2], [i % 3, last_step])
        np.testing.assert_array_equal(info["terminal_observation"][3:], [-last_step, last_step / 2])
        assert info["is_success"] == (terminate_at is not None)
        assert info["episode_metrics"] == {"t": last_step}
    np.testing.assert_array_equal(obs[:, 1], 0)
    np.testing.assert_array_equal(obs[:, 3:], np.tile([0, 0], (6, 1)))
    assert env.get_attr("n_resets") == [2] * 6


def test_not_truncated_mid_episode():
    env = _counting_vec_env(n_copies=1, max_steps=3)
    env.reset()
    _, _, dones, infos = env.step(_zero_actions(env))
    assert not dones.any()
    assert all(not info["TimeLimit.truncated"] and "terminal_observation" not in info for info in infos)


def test_episode_info_per_agent_return():
    env = make_agents_vec_env(lambda: CountingProbeEnv(max_steps=2), n_copies=1)
    assert isinstance(env, VecMonitor) and isinstance(unwrap_agents_vec_env(env), AgentsVecEnv)
    env.reset()
    env.step(_zero_actions(env))
    _, _, dones, infos = env.step(_zero_actions(env))
    assert dones.all()
    # Agent i: (10 i + 1) + (10 i + 2).
    assert [info["episode"]["r"] for info in infos] == pytest.approx([3, 23, 43])
    assert [info["episode"]["l"] for info in infos] == [2, 2, 2]


def test_seed_determinism_and_per_copy_seeds():
    def first_obs(seed):
        env = make_agents_vec_env(lambda: CountingProbeEnv(), n_copies=2, seed=seed)
        return env.reset()

    obs = first_obs(7)
    np.testing.assert_array_equal(obs, first_obs(7))
    assert not np.array_equal(obs, first_obs(8))
    # All agents of a copy share its seed; copy 1 gets seed + 1, i.e. copy 0 of seed 8.
    assert len(set(obs[:3, 2])) == 1 and obs[0, 2] != obs[3, 2]
    assert obs[3, 2] == first_obs(8)[0, 2]
    env = _counting_vec_env(n_copies=2)
    assert list(env.seed(5)) == [5, 5, 5, 6, 6, 6]
    # Seeds are used once: a second reset continues the RNG.
    env.reset()
    assert not np.array_equal(env.reset(), first_obs(5))


def test_env_method_get_attr_set_attr():
    env = make_agents_vec_env(lambda: CountingProbeEnv(max_steps=4), n_copies=2)
    env.reset()
    assert env.get_attr("max_steps") == [4] * 6
    env.set_attr("max_steps", 9, indices=[4])
    assert env.get_attr("max_steps") == [4, 4, 4, 9, 9, 9]
    # A method runs once per copy, its result repeated for the copy's agents.
    assert env.env_method("reset", indices=[0, 1])[0][0]["agent_0"][1] == 0
    assert env.get_attr("n_resets") == [2, 2, 2, 1, 1, 1]
    states = env.env_method("state", indices=[3])
    np.testing.assert_array_equal(states[0], [0, 0])
    # Attributes under PettingZoo wrappers (mpe2's aec_to_parallel) are found too.
    assert make_agents_vec_env(simple_spread).get_attr("max_cycles") == [25] * 3


def test_agents_ending_apart_raise():
    env = _counting_vec_env(n_copies=1, max_steps=3, stagger=True)
    env.reset()
    env.step(_zero_actions(env))
    with pytest.raises(RuntimeError, match="black_death_v3"):
        env.step(_zero_actions(env))


def test_bad_input_errors():
    with pytest.raises(ValueError, match="n_copies"):
        make_agents_vec_env(TargetProbeEnv, n_copies=0)
    shared = TargetProbeEnv()
    with pytest.raises(ValueError, match="same ParallelEnv instance"):
        AgentsVecEnv([lambda: shared] * 2)
    no_state = TargetProbeEnv()
    no_state.state_space = None
    with pytest.raises(ValueError, match="global_state=False"):
        AgentsVecEnv([lambda: no_state], global_state=True)
    env = _counting_vec_env(n_copies=1)
    env.reset()
    with pytest.raises(ValueError, match="n_copies \\* n_agents"):
        env.step(np.zeros((2, 2)))

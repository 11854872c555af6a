"""Prioritized multi-agent replay: the sum-tree, proportional sampling, IS weights, priority aggregation."""

import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer, PrioritizedMultiAgentReplayBuffer, SumTree

N_AGENTS, OBS_DIM, ACT_DIM = 3, 4, 2
OBS_SPACE = spaces.Box(-1, 1, (N_AGENTS, OBS_DIM), np.float32)
ACT_SPACE = spaces.Box(-1, 1, (N_AGENTS, ACT_DIM), np.float32)


def fill(buffer, n, n_envs=1, seed=0):
    rng = np.random.default_rng(seed)
    for step in range(n):
        obs = np.full((n_envs, N_AGENTS, OBS_DIM), step, dtype=np.float32)
        buffer.add(
            obs,
            obs + 1,
            rng.uniform(-1, 1, (n_envs, N_AGENTS, ACT_DIM)),
            np.zeros(n_envs),
            np.zeros(n_envs),
            [{"agent_rewards": np.arange(N_AGENTS, dtype=np.float32) + step} for _ in range(n_envs)],
        )


@pytest.mark.parametrize("capacity", [1, 5, 8, 100])
def test_sum_tree_matches_brute_force(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    values = np.zeros(capacity)
    for _ in range(20):
        leaves = rng.integers(0, capacity, size=rng.integers(1, capacity + 1))
        new = rng.uniform(0, 10, size=len(leaves))
        tree.update(leaves, new)
        values[leaves] = new  # numpy and the tree agree on "last write wins"
        np.testing.assert_allclose(tree.total, values.sum())
        queries = rng.uniform(0, values.sum(), size=50)
        expected = np.searchsorted(np.cumsum(values), queries, side="right")
        np.testing.assert_array_equal(tree.find(queries), expected)


def test_sum_tree_never_returns_an_empty_leaf():
    tree = SumTree(8)
    tree.update(np.arange(3), np.array([0.1, 0.2, 0.3]))
    found = tree.find(np.linspace(0, np.nextafter(tree.total, 0), 1000))
    assert found.max() <= 2


def test_sum_tree_rejects_negative_values():
    with pytest.raises(ValueError, match="non-negative"):
        SumTree(4).update([0], [-1.0])


def test_multi_agent_buffer_keeps_per_agent_rewards_and_shapes():
    buffer = MultiAgentReplayBuffer(100, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=2)
    fill(buffer, 10, n_envs=2)
    data = buffer.sample(32)
    assert data.observations.shape == (32, N_AGENTS, OBS_DIM)
    assert data.actions.shape == (32, N_AGENTS, ACT_DIM)
    assert data.rewards.shape == (32, N_AGENTS)
    assert data.weights.shape == (32, 1) and th.all(data.weights == 1)
    step = data.observations[:, 0, 0]
    # the stored rewards are the agents' own: agent k's reward was k + step
    th.testing.assert_close(data.rewards, step[:, None] + th.arange(N_AGENTS, dtype=th.float32))
    th.testing.assert_close(data.next_observations, data.observations + 1)


def test_buffer_without_agent_rewards_fails_clearly():
    buffer = MultiAgentReplayBuffer(10, OBS_SPACE, ACT_SPACE, device="cpu")
    obs = np.zeros((1, N_AGENTS, OBS_DIM), np.float32)
    with pytest.raises(KeyError, match="agent_rewards"):
        buffer.add(obs, obs, np.zeros((1, N_AGENTS, ACT_DIM)), np.zeros(1), np.zeros(1), [{}])


def test_prioritized_sampling_is_proportional():
    buffer = PrioritizedMultiAgentReplayBuffer(8, OBS_SPACE, ACT_SPACE, device="cpu", alpha=1.0, epsilon=1e-9)
    fill(buffer, 4)
    keys = np.arange(4)
    buffer.update_priorities(keys, np.repeat(np.array([[1.0], [2.0], [3.0], [4.0]]), N_AGENTS, axis=1))
    np.random.seed(0)
    counts = np.zeros(4)
    for _ in range(200):
        counts += np.bincount(buffer.sample(50).indices, minlength=4)
    np.testing.assert_allclose(counts / counts.sum(), np.array([1, 2, 3, 4]) / 10, atol=0.01)


def test_new_transitions_enter_at_max_priority_and_high_td_priorities_rise():
    buffer = PrioritizedMultiAgentReplayBuffer(64, OBS_SPACE, ACT_SPACE, device="cpu", alpha=0.6)
    fill(buffer, 32)
    data = buffer.sample(16)
    errors = np.full((16, N_AGENTS), 0.01)
    errors[0] = 50.0  # one transition the critics got badly wrong
    buffer.update_priorities(data.indices, errors)
    high = data.indices[0]
    assert buffer.tree[[high]][0] == pytest.approx((50.0 + buffer.epsilon) ** 0.6)
    assert buffer.tree[[high]][0] > buffer.tree[data.indices[1:]].max()
    assert buffer.max_priority == pytest.approx(50.0 + buffer.epsilon)
    fill(buffer, 1, seed=1)  # a new transition gets the largest priority seen so far
    newest = (buffer.pos - 1) * buffer.n_envs
    assert buffer.tree[[newest]][0] == pytest.approx(buffer.max_priority**0.6)


def test_importance_weights_lie_in_zero_one_and_follow_beta():
    buffer = PrioritizedMultiAgentReplayBuffer(64, OBS_SPACE, ACT_SPACE, device="cpu", beta=0.4)
    fill(buffer, 64)
    buffer.update_priorities(np.arange(64), np.random.default_rng(0).uniform(0, 5, (64, N_AGENTS)))
    data = buffer.sample(64)
    weights = data.weights.numpy().ravel()
    assert np.all(weights > 0) and np.all(weights <= 1) and weights.max() == pytest.approx(1.0)
    # the weight is (n P(i))^-beta / max: check it against the stored priorities
    p = buffer.tree[data.indices] / buffer.tree.total
    expected = (64 * p) ** -0.4
    np.testing.assert_allclose(weights, expected / expected.max(), rtol=1e-5)
    buffer.beta = 0.0
    assert th.all(buffer.sample(16).weights == 1)


@pytest.mark.parametrize(
    ("rule", "expected"),
    [("mean", 2.0), ("max", 4.0), ("sum", 6.0), ("l2", np.sqrt(1 + 1 + 16))],
)
def test_td_aggregation_rules(rule, expected):
    buffer = PrioritizedMultiAgentReplayBuffer(
        8, OBS_SPACE, ACT_SPACE, device="cpu", alpha=1.0, td_aggregation=rule, epsilon=1e-6
    )
    fill(buffer, 2)
    buffer.update_priorities(np.array([1]), th.tensor([[1.0, -1.0, 4.0]]))  # signs do not matter
    assert buffer.tree[[1]][0] == pytest.approx(expected + 1e-6)


def test_prioritized_buffer_rejects_bad_configuration():
    with pytest.raises(ValueError, match="td_aggregation"):
        PrioritizedMultiAgentReplayBuffer(8, OBS_SPACE, ACT_SPACE, td_aggregation="median")
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        PrioritizedMultiAgentReplayBuffer(
            8, OBS_SPACE, ACT_SPACE, optimize_memory_usage=True, handle_timeout_termination=False
        )
    with pytest.raises(ValueError, match="stacked"):
        MultiAgentReplayBuffer(8, spaces.Box(-1, 1, (4,)), ACT_SPACE)
    buffer = PrioritizedMultiAgentReplayBuffer(8, OBS_SPACE, ACT_SPACE)
    fill(buffer, 2)
    with pytest.raises(ValueError, match="shape"):
        buffer.update_priorities(np.array([0, 1]), np.ones((2, N_AGENTS + 1)))


def test_prioritized_buffer_with_several_envs_keys_each_transition():
    buffer = PrioritizedMultiAgentReplayBuffer(20, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=2, alpha=1.0)
    fill(buffer, 10, n_envs=2)
    key = 7  # step 3, env 1
    errors = np.full((20, N_AGENTS), 1e-6)
    errors[key] = 100.0
    buffer.update_priorities(np.arange(20), errors)
    data = buffer.sample(64)
    assert np.mean(data.indices == key) > 0.9
    assert th.all(data.observations[data.indices == key, 0, 0] == 3)


def test_a_buffer_that_is_not_full_pickles_its_filled_rows_only():
    obs_space = spaces.Box(-1, 1, (2, 3), np.float32)
    act_space = spaces.Box(-1, 1, (2, 1), np.float32)
    buffer = PrioritizedMultiAgentReplayBuffer(20_000, obs_space, act_space, device="cpu")
    rng = np.random.default_rng(0)
    for step in range(30):
        obs = rng.uniform(-1, 1, (1, 2, 3)).astype(np.float32)
        info = {"agent_rewards": rng.normal(size=2).astype(np.float32)}
        buffer.add(obs, obs, rng.uniform(-1, 1, (1, 2, 1)), np.zeros(1), np.array([step % 7 == 6]), [info])
    buffer.update_priorities(np.arange(10), np.linspace(0.1, 3, 20).reshape(10, 2))
    rows = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    full_bytes = sum(getattr(buffer, key).nbytes for key in rows)
    pickled_rows = len(pickle.dumps(buffer)) - len(pickle.dumps(buffer.tree))
    assert pickled_rows < 0.01 * full_bytes  # 30 of 20 000 rows written
    loaded = pickle.loads(pickle.dumps(buffer))
    assert loaded.pos == 30 and not loaded.full
    for key in rows:
        assert getattr(loaded, key).shape == getattr(buffer, key).shape
        np.testing.assert_array_equal(getattr(loaded, key), getattr(buffer, key))
    np.testing.assert_array_equal(loaded.tree.tree, buffer.tree.tree)
    np.random.seed(1)
    expected = buffer.sample(8)
    np.random.seed(1)
    got = loaded.sample(8)
    np.testing.assert_array_equal(got.indices, expected.indices)
    assert th.equal(got.observations, expected.observations) and th.equal(got.weights, expected.weights)
    loaded.add(obs, obs, np.zeros((1, 2, 1)), np.zeros(1), np.array([False]), [info])  # room for the rest
    assert loaded.pos == 31

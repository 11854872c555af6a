"""The stacked env adapter on bad or unusual input: NaN actions, end flags, state() errors, padded agents."""

import functools

import numpy as np
import pytest
from gymnasium import spaces

from sb3_pemaddpg import MADDPG
from sb3_pemaddpg.common.env_adapter import ParallelEnvToGymEnv
from sb3_pemaddpg.common.probe_envs import FixedOutcomeProbe, TargetActionProbe


def test_nan_or_infinite_actions_are_refused_naming_the_agent():
    env = ParallelEnvToGymEnv(TargetActionProbe(n_agents=3))
    env.reset(seed=0)
    action = np.zeros((3, 1), np.float32)
    action[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"NaN or infinite actions for agents \['agent_1'\]"):
        env.step(action)
    action[1, 0], action[2, 0] = 0.0, np.inf
    with pytest.raises(ValueError, match="agent_2"):
        env.step(action)


class BothEndFlagsProbe(FixedOutcomeProbe):
    """The last step reports terminated and truncated together (a goal reached on the last allowed step)."""

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        if any(terminations.values()):
            truncations = dict.fromkeys(truncations, True)
        return observations, rewards, terminations, truncations, infos


def test_termination_takes_precedence_over_truncation():
    env = ParallelEnvToGymEnv(BothEndFlagsProbe(episode_length=1))
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(np.zeros((2, 1), np.float32))
    assert terminated and not truncated


def test_an_error_inside_state_surfaces():
    class BrokenState(TargetActionProbe):
        def state(self):
            return self.missing_attribute  # an AttributeError inside the env's own code

    env = ParallelEnvToGymEnv(BrokenState())
    with pytest.raises(AttributeError, match="missing_attribute"):
        env.reset(seed=0)

    class NoState(TargetActionProbe):
        def state(self):
            raise NotImplementedError  # what PettingZoo's base class does: no global state, no error

    assert "state" not in ParallelEnvToGymEnv(NoState()).reset(seed=0)[1]
    assert "state" in ParallelEnvToGymEnv(TargetActionProbe()).reset(seed=0)[1]


class HeterogeneousProbe(TargetActionProbe):
    """agent_0 observes 3 values and acts with 1, agent_1 observes 4 and acts with 2; one-step episodes,
    reward ``-sum (a - 0.5 o[0])^2`` over each agent's own action components."""

    OBS, ACT = {"agent_0": 3, "agent_1": 4}, {"agent_0": 1, "agent_1": 2}

    @functools.cache  # noqa: B019
    def observation_space(self, agent):
        return spaces.Box(-1, 1, (self.OBS[agent],), np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent):
        return spaces.Box(-1, 1, (self.ACT[agent],), np.float32)

    def _new_observations(self):
        return self._rng.uniform(-1, 1, (2, 4)).astype(np.float32)

    def _observations(self):
        return {a: self._obs[i, : self.OBS[a]] for i, a in enumerate(self.possible_agents)}

    def step(self, actions):
        for agent, action in actions.items():
            assert action.shape == (self.ACT[agent],), (agent, action.shape)  # SuperSuit unpadded it
        rewards = {a: -float(((actions[a] - 0.5 * self._obs[i, 0]) ** 2).sum()) for i, a in enumerate(self.agents)}
        self.agents = []
        done = dict.fromkeys(rewards, True)
        infos = {a: {"is_success": False} for a in rewards}
        return self._observations(), rewards, done, dict.fromkeys(rewards, False), infos


@pytest.mark.slow
def test_a_padded_model_acts_on_the_raw_envs_own_observations():
    env = HeterogeneousProbe(n_agents=2)
    policy_kwargs = dict(net_arch=[32, 32], weights_init_std=None)
    model = MADDPG(
        env,
        pad_spaces=True,
        seed=0,
        learning_starts=64,
        batch_size=32,
        learning_rate=1e-3,
        critic_learning_rate=2e-3,
        policy_kwargs=policy_kwargs,
        device="cpu",
    )
    model.learn(600)
    errors = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        actions, _ = model.predict(obs, deterministic=True)
        assert {a: actions[a].shape for a in actions} == {"agent_0": (1,), "agent_1": (2,)}
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action)
        _, rewards, _, _, _ = env.step(actions)
        errors.append(-sum(rewards.values()))
    # The same actions as the model gives the padded, stacked observation (padding is zeros at the end).
    stacked = np.stack([np.pad(obs["agent_0"], (0, 1)), obs["agent_1"]])
    np.testing.assert_array_equal(model.predict(stacked, deterministic=True)[0][0, :1], actions["agent_0"])
    assert np.mean(errors) < 0.5  # learning happened on the padded spaces (random actions: ~1.0)
    with pytest.raises(ValueError, match="agent_0"):
        model.predict({"agent_0": np.zeros(2, np.float32), "agent_1": obs["agent_1"]})

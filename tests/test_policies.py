"""Ensemble layers, actors and the MLP / attention centralized critics."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_pemaddpg.pemaddpg.policies import (
    AttentionCentralCritic,
    AttentionPolicy,
    EnsembleLinear,
    MlpCentralCritic,
    MlpPolicy,
    MultiAgentActor,
)

OBS_DIM, ACT_DIM, BATCH = 5, 2, 7


def batch(n_agents, seed=0):
    gen = th.Generator().manual_seed(seed)
    return th.randn(BATCH, n_agents, OBS_DIM, generator=gen), th.rand(BATCH, n_agents, ACT_DIM, generator=gen) * 2 - 1


def attention_critic(n_agents, **kwargs):
    th.manual_seed(0)
    return AttentionCentralCritic(n_agents, OBS_DIM, ACT_DIM, [16, 16], embed_dim=8, n_heads=2, **kwargs)


def test_ensemble_linear_equals_independent_layers():
    layer = EnsembleLinear(3, 4, 6)
    x = th.randn(3, 10, 4)
    expected = th.stack([x[i] @ layer.weight[i] + layer.bias[i] for i in range(3)])
    th.testing.assert_close(layer(x), expected)
    th.testing.assert_close(layer(x[0]), th.stack([x[0] @ layer.weight[i] + layer.bias[i] for i in range(3)]))


def test_ensemble_linear_weight_init_follows_the_paper():
    layer = EnsembleLinear(4, 256, 256, weights_init_std=0.1)
    assert layer.weight.std().item() == pytest.approx(0.1, rel=0.02)
    assert th.all(layer.bias == 0)


def test_actors_are_independent_per_agent_and_shared_when_asked():
    obs, _ = batch(3)
    actor = MultiAgentActor(3, OBS_DIM, ACT_DIM, [16])
    actions = actor(obs)
    assert actions.shape == (BATCH, 3, ACT_DIM) and actions.abs().max() <= 1
    changed = obs.clone()
    changed[:, 1] += 1.0
    moved = (actor(changed) - actions).abs().sum(dim=(0, 2))
    assert moved[1] > 0 and moved[0] == 0 and moved[2] == 0  # decentralized execution: own obs only
    shared = MultiAgentActor(3, OBS_DIM, ACT_DIM, [16], share_parameters=True)
    same_obs = obs[:, :1].expand(-1, 3, -1)
    out = shared(same_obs)
    th.testing.assert_close(out[:, 0], out[:, 2])


def test_attention_context_is_invariant_to_permuting_the_other_agents():
    critic = attention_critic(4)
    obs, act = batch(4)
    q = critic(obs, act)
    perm = th.tensor([0, 2, 3, 1])  # agent 0 fixed, the others permuted
    q_perm = critic(obs[:, perm], act[:, perm])
    th.testing.assert_close(q_perm[:, 0], q[:, 0])
    # with shared heads the critic is equivariant under any permutation of the agents
    shared = attention_critic(4, share_heads=True)
    perm = th.tensor([3, 1, 0, 2])
    th.testing.assert_close(shared(obs[:, perm], act[:, perm]), shared(obs, act)[:, perm])


def test_attention_masks_the_agent_itself():
    critic = attention_critic(3)
    obs, act = batch(3)
    embeddings = critic.embed_agents(obs, act)
    context = critic.attend(embeddings)
    changed = embeddings.clone()
    changed[:, 1] += 5.0
    # agent 1 as a key/value: seen by agents 0 and 2, never by agent 1 itself
    moved = (critic.attend(embeddings, key_embeddings=changed) - context).abs().sum(dim=(0, 2))
    assert moved[1] == 0
    assert moved[0] > 0 and moved[2] > 0


def test_attention_shared_parameters_do_not_grow_with_agents():
    def counts(n_agents, share_heads):
        critic = attention_critic(n_agents, share_heads=share_heads)
        shared = sum(p.numel() for name, p in critic.named_parameters() if not name.startswith("heads"))
        return shared, sum(p.numel() for p in critic.parameters())

    shared_3, total_3 = counts(3, False)
    shared_9, total_9 = counts(9, False)
    assert shared_3 == shared_9
    assert total_9 > total_3  # only the per-agent heads grow
    assert counts(3, True)[1] == counts(9, True)[1]  # shared heads: nothing grows
    with pytest.raises(ValueError, match="divisible"):
        AttentionCentralCritic(3, OBS_DIM, ACT_DIM, [8], embed_dim=10, n_heads=4)


def test_single_agent_attention_has_zero_context():
    critic = attention_critic(1)
    obs, act = batch(1)
    assert th.all(critic.attend(critic.embed_agents(obs, act)) == 0)
    assert th.isfinite(critic(obs, act)).all()


@pytest.mark.parametrize("critic_cls", [MlpCentralCritic, AttentionCentralCritic])
@pytest.mark.parametrize("share_heads", [False, True])
def test_q_with_own_actions_replaces_only_the_agents_own_action(critic_cls, share_heads):
    n_agents = 3
    th.manual_seed(1)
    critic = critic_cls(n_agents, OBS_DIM, ACT_DIM, [16], share_heads=share_heads)
    obs, act = batch(n_agents)
    own = th.rand(BATCH, n_agents, ACT_DIM) * 2 - 1
    q = critic.q_with_own_actions(obs, act, own)
    for i in range(n_agents):
        replaced = act.clone()
        replaced[:, i] = own[:, i]
        th.testing.assert_close(q[:, i], critic(obs, replaced)[:, i])


def test_mlp_critic_sees_every_agents_action():
    critic = MlpCentralCritic(2, OBS_DIM, ACT_DIM, [16])
    obs, act = batch(2)
    changed = act.clone()
    changed[:, 1] += 0.5
    assert (critic(obs, changed)[:, 0] - critic(obs, act)[:, 0]).abs().max() > 0


@pytest.mark.parametrize("policy_cls", [AttentionPolicy, MlpPolicy])
def test_policy_predicts_in_the_action_bounds_and_soft_updates(policy_cls):
    obs_space = spaces.Box(-1, 1, (3, OBS_DIM), np.float32)
    act_space = spaces.Box(0, 1, (3, ACT_DIM), np.float32)
    policy = policy_cls(obs_space, act_space, lambda _: 1e-3, net_arch=[16], embed_dim=8, n_heads=2)
    actions, _ = policy.predict(obs_space.sample())
    assert actions.shape == (3, ACT_DIM) and actions.min() >= 0 and actions.max() <= 1
    target_before = [p.clone() for p in policy.actor_target.parameters()]
    with th.no_grad():
        for p in policy.actor.parameters():
            p.add_(1.0)
    policy.soft_update_targets(0.25)
    for before, target, online in zip(target_before, policy.actor_target.parameters(), policy.actor.parameters()):
        th.testing.assert_close(target, 0.75 * before + 0.25 * online)


@pytest.mark.parametrize("critics_only", [False, True])
def test_soft_update_records_no_autograd_history_on_the_targets(critics_only):
    # In grad mode an in-place lerp onto tensors that require grad chained one autograd node per update
    # onto every target tensor: memory grew without bound. The targets must stay plain leaves.
    obs_space = spaces.Box(-1, 1, (3, OBS_DIM), np.float32)
    act_space = spaces.Box(-1, 1, (3, ACT_DIM), np.float32)
    policy = MlpPolicy(obs_space, act_space, lambda _: 1e-3, net_arch=[16], n_critics=2)
    targets = {"actor": policy.actor_target, "critic": policy.critic_target, "twin": policy.critic_twin_target}
    online = {"actor": policy.actor, "critic": policy.critic, "twin": policy.critic_twin}
    before = {name: [p.clone() for p in net.parameters()] for name, net in targets.items()}
    with th.no_grad():
        for net in online.values():
            for p in net.parameters():
                p.add_(1.0)
    policy.soft_update_targets(0.25, critics_only=critics_only)
    for name, net in targets.items():
        moved = not (critics_only and name == "actor")
        for old, target, source in zip(before[name], net.parameters(), online[name].parameters()):
            assert target.grad_fn is None and not target.requires_grad, name
            th.testing.assert_close(target, 0.75 * old + 0.25 * source if moved else old)


def test_policy_rejects_bad_configuration():
    obs_space = spaces.Box(-1, 1, (3, OBS_DIM), np.float32)
    act_space = spaces.Box(-1, 1, (3, ACT_DIM), np.float32)
    with pytest.raises(ValueError, match="critic_type"):
        AttentionPolicy(obs_space, act_space, lambda _: 1e-3, critic_type="transformer")
    with pytest.raises(ValueError, match="net_arch"):
        MlpPolicy(obs_space, act_space, lambda _: 1e-3, net_arch=dict(pi=[8], vf=[8]))
    with pytest.raises(ValueError, match="stacked"):
        MlpPolicy(spaces.Box(-1, 1, (OBS_DIM,)), spaces.Box(-1, 1, (ACT_DIM,)), lambda _: 1e-3)

"""
Fast tier (``pytest -m fast``): the real update, buffers and critics against an independent reference.

The reference below is written per agent with Python loops from the documented math, on copies of the
model's own weights and the very batch the model trained on, so one ``train()`` step must match it to
float precision. The optimizer is SGD in most tests: one Adam step moves every weight by about ``lr *
sign(grad)``, which hides wrong gradient magnitudes (a missing IS weight, a wrong gamma). These tests are
what mutation testing (mutmut, see the README) runs against.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pemaddpg import PEMADDPG
from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer, PrioritizedMultiAgentReplayBuffer, SumTree
from sb3_pemaddpg.common.env_adapter import ParallelEnvToGymEnv
from sb3_pemaddpg.common.probe_envs import TargetActionProbe
from sb3_pemaddpg.pemaddpg.policies import AttentionCentralCritic, MlpCentralCritic

pytestmark = pytest.mark.fast

N_AGENTS, OBS_DIM, ACT_DIM, BATCH = 3, 4, 2, 16
EMBED_DIM, N_HEADS = 8, 2
OBS_SPACE = spaces.Box(-1, 1, (N_AGENTS, OBS_DIM), np.float32)
ACT_SPACE = spaces.Box(-1, 1, (N_AGENTS, ACT_DIM), np.float32)
AGGREGATIONS = {
    "mean": lambda errors: errors.mean(axis=1),
    "max": lambda errors: errors.max(axis=1),
    "sum": lambda errors: errors.sum(axis=1),
    "l2": lambda errors: np.linalg.norm(errors, axis=1),
}


# ----------------------------------------------------------------------------------------------------------
# The reference: per-agent networks read from a state dict, Python loops over agents and heads.
# ----------------------------------------------------------------------------------------------------------


def ref_mlp(params: dict, prefix: str, member: int, x: th.Tensor) -> th.Tensor:
    """Member ``member`` of an EnsembleMLP (linear layers at even Sequential indices, ReLU between)."""
    layers = sorted({int(key.split(".")[-2]) for key in params if key.startswith(prefix + ".")})
    for n, index in enumerate(layers):
        x = x @ params[f"{prefix}.{index}.weight"][member] + params[f"{prefix}.{index}.bias"][member, 0]
        if n < len(layers) - 1:
            x = th.relu(x)
    return x


def ref_actor_pre(params: dict, net: str, i: int, obs: th.Tensor) -> th.Tensor:
    return ref_mlp(params, f"{net}.mu", i, obs[:, i])


def ref_q(params: dict, net: str, i: int, obs: th.Tensor, actions: th.Tensor, share_heads: bool = False) -> th.Tensor:
    """Agent i's Q value, shape (batch,), from either critic's documented math."""
    batch, n_agents = obs.shape[:2]
    member = 0 if share_heads else i
    if f"{net}.q.0.weight" in params:  # MADDPG's critic: one MLP on the joint observations and actions
        x = th.cat([obs.reshape(batch, -1), actions.reshape(batch, -1)], dim=1)
        if share_heads:  # a shared head is told which agent it values by a one-hot id
            x = th.cat([x, F.one_hot(th.tensor(i), n_agents).float().expand(batch, -1)], dim=1)
        return ref_mlp(params, f"{net}.q", member, x)[:, 0]
    # Attention: e_j = relu(W [o_j; a_j]), agent i attends to j != i, Q_i = head_i([e_i; x_i]).
    e = ref_embed(params, net, obs, actions)
    return ref_mlp(params, f"{net}.heads", member, th.cat([e[:, i], ref_context(params, net, i, e, e)], -1))[:, 0]


def ref_embed(params: dict, net: str, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
    return th.relu(F.linear(th.cat([obs, actions], -1), params[f"{net}.embed.0.weight"], params[f"{net}.embed.0.bias"]))


def ref_context(params: dict, net: str, i: int, e_query: th.Tensor, e_keys: th.Tensor) -> th.Tensor:
    """Agent i's context x_i: its query from ``e_query``, keys and values from the other agents' ``e_keys``."""
    batch, n_agents, embed_dim = e_query.shape
    head_dim = embed_dim // N_HEADS
    others = [j for j in range(n_agents) if j != i]
    if not others:  # nobody to attend to
        return th.zeros(batch, embed_dim)
    query = F.linear(e_query[:, i], params[f"{net}.query.weight"], params[f"{net}.query.bias"])
    # key_value stacks the key projection (first embed_dim outputs) and the value projection.
    kv_weight, kv_bias = params[f"{net}.key_value.weight"], params[f"{net}.key_value.bias"]
    keys = [F.linear(e_keys[:, j], kv_weight[:embed_dim], kv_bias[:embed_dim]) for j in others]
    values = [F.linear(e_keys[:, j], kv_weight[embed_dim:], kv_bias[embed_dim:]) for j in others]
    heads = []
    for h in range(N_HEADS):
        part = slice(h * head_dim, (h + 1) * head_dim)
        scores = th.stack([(query[:, part] * k[:, part]).sum(-1) / math.sqrt(head_dim) for k in keys], dim=1)
        weights = th.softmax(scores, dim=1)
        heads.append(sum(weights[:, n : n + 1] * v[:, part] for n, v in enumerate(values)))
    return F.linear(th.cat(heads, -1), params[f"{net}.attention_out.weight"], params[f"{net}.attention_out.bias"])


def clip(grads: list[th.Tensor], max_norm: float | None) -> list[th.Tensor]:
    if max_norm is None:
        return grads
    norm = th.linalg.vector_norm(th.stack([th.linalg.vector_norm(g) for g in grads]))
    return [g * min(1.0, max_norm / (float(norm) + 1e-6)) for g in grads]


def ref_update(
    params: dict,
    data,
    *,
    gamma: float,
    tau: float,
    actor_lr: float,
    critic_lr: float,
    penalty: float,
    optimizer: str = "sgd",
    max_grad_norm: float | None = None,
    demo=None,
    anchor_weight: float = 0.0,
    anchor_alpha: float = 2.5,
    twin: bool = False,
    smoothing_noise: th.Tensor | None = None,
    noise_clip: float = 0.5,
    actor_step: bool = True,
):
    """
    One PE-MADDPG update, per agent: critic step on sum_i mean_b w_b (Q_i - y_i)^2 with y_i from the target
    networks; actor step (against the updated critics) on sum_i [-mean_b Q_i(o, a with a_i = mu_i(o_i))
    + penalty mean(pre_i^2)], the other agents' actions kept from the buffer (with a demonstration batch,
    TD3+BC's anchor: -lambda_i Q_i + w mean (mu_i(o_i) - a_i)^2, lambda_i = alpha / mean|Q_i| detached);
    Polyak target update. With ``twin`` (MATD3): y_i from the smaller of the two target critics, both critics
    regress onto it, the TD errors are the mean of their absolute values; ``smoothing_noise`` (already scaled
    by its std) is clipped and added to every target action; ``actor_step=False``: the critics' step alone
    (a delayed update), no actor step and no target update.

    :return: the new parameters and the TD errors (batch, n_agents) of the batch before the update
    """
    params = {key: value.clone() for key, value in params.items()}
    obs, actions, next_obs = data.observations, data.actions, data.next_observations
    rewards, dones, weights = data.rewards, data.dones[:, 0], data.weights[:, 0]

    def step(keys: list[str], loss_fn, lr: float) -> None:
        leaves = {key: params[key].clone().requires_grad_(True) for key in keys}
        loss = loss_fn({**params, **leaves})
        grads = clip(list(th.autograd.grad(loss, list(leaves.values()))), max_grad_norm)
        for key, grad in zip(keys, grads):
            # SGD: p - lr g; Adam's first step (bias-corrected moments g and g^2): p - lr g / (|g| + eps).
            params[key] = params[key] - lr * (grad if optimizer == "sgd" else grad / (grad.abs() + 1e-8))

    with th.no_grad():
        next_actions = th.stack(
            [th.tanh(ref_actor_pre(params, "actor_target", j, next_obs)) for j in range(N_AGENTS)], 1
        )
        if smoothing_noise is not None:
            next_actions = (next_actions + smoothing_noise.clamp(-noise_clip, noise_clip)).clamp(-1, 1)
        targets = []
        for i in range(N_AGENTS):
            next_q = ref_q(params, "critic_target", i, next_obs, next_actions)
            if twin:
                next_q = th.minimum(next_q, ref_q(params, "critic_twin_target", i, next_obs, next_actions))
            targets.append(rewards[:, i] + gamma * (1 - dones) * next_q)
        critics = ["critic", "critic_twin"] if twin else ["critic"]
        td_errors = th.stack(
            [
                sum((ref_q(params, c, i, obs, actions) - targets[i]).abs() for c in critics) / len(critics)
                if twin
                else ref_q(params, "critic", i, obs, actions) - targets[i]
                for i in range(N_AGENTS)
            ],
            1,
        )

    def critic_loss(p):
        return sum(
            (weights * (ref_q(p, c, i, obs, actions) - targets[i]) ** 2).mean()
            for c in critics
            for i in range(N_AGENTS)
        )

    def actor_loss(p):
        loss = 0.0
        for i in range(N_AGENTS):
            pre = ref_actor_pre(p, "actor", i, obs)
            replaced = actions.clone()
            replaced[:, i] = th.tanh(pre)
            q = ref_q(p, "critic", i, obs, replaced)
            if demo is None:
                loss = loss - q.mean()
            else:
                cloning = ((th.tanh(ref_actor_pre(p, "actor", i, demo.observations)) - demo.actions[:, i]) ** 2).mean()
                loss = (
                    loss - anchor_alpha / q.abs().mean().detach().clamp_min(1e-6) * q.mean() + anchor_weight * cloning
                )
            loss = loss + penalty * (pre**2).mean()
        return loss

    step([key for key in params if key.startswith(tuple(f"{c}." for c in critics))], critic_loss, critic_lr)
    if not actor_step:
        return params, td_errors
    step([key for key in params if key.startswith("actor.")], actor_loss, actor_lr)
    for key in [key for key in params if key.startswith(("actor_target.", "critic_target.", "critic_twin_target."))]:
        online = key.replace("_target", "", 1)
        params[key] = (1 - tau) * params[key] + tau * params[online]
    return params, td_errors


# ----------------------------------------------------------------------------------------------------------
# Set-up: a tiny model whose targets differ from its online networks and whose IS weights are not all 1.
# ----------------------------------------------------------------------------------------------------------


def fill(buffer: MultiAgentReplayBuffer, n: int, seed: int = 0) -> None:
    """Random transitions with per-agent rewards, some terminal, every third of those a timeout (it bootstraps)."""
    rng = np.random.default_rng(seed)
    n_dones = 0
    for _ in range(n):
        done = bool(rng.random() < 0.4)
        n_dones += done
        buffer.add(
            rng.uniform(-1, 1, (1, N_AGENTS, OBS_DIM)).astype(np.float32),
            rng.uniform(-1, 1, (1, N_AGENTS, OBS_DIM)).astype(np.float32),
            rng.uniform(-1, 1, (1, N_AGENTS, ACT_DIM)).astype(np.float32),
            np.zeros(1),
            np.array([done]),
            [
                {
                    "agent_rewards": rng.normal(size=N_AGENTS).astype(np.float32),
                    "TimeLimit.truncated": done and n_dones % 3 == 0,
                }
            ],
        )


def make_model(policy: str = "MlpPolicy", optimizer: type[th.optim.Optimizer] | None = th.optim.SGD, **kwargs):
    env = DummyVecEnv(
        [lambda: ParallelEnvToGymEnv(TargetActionProbe(n_agents=N_AGENTS, obs_dim=OBS_DIM, act_dim=ACT_DIM))]
    )
    policy_kwargs = dict(net_arch=[8, 8], embed_dim=EMBED_DIM, n_heads=N_HEADS, **kwargs.pop("policy_kwargs", {}))
    if optimizer is not None:
        policy_kwargs["optimizer_class"] = optimizer
    kwargs = dict(dict(buffer_size=64, batch_size=BATCH, tau=0.2, gamma=0.9, per_alpha=0.7, per_beta=0.5), **kwargs)
    model = PEMADDPG(policy, env, policy_kwargs=policy_kwargs, seed=0, device="cpu", **kwargs)
    model.set_logger(configure(None, []))
    fill(model.replay_buffer, 48)
    rng = np.random.default_rng(1)
    with th.no_grad():
        # Fresh targets are copies of the online networks: move them, or target-vs-online bugs hide.
        for target in (model.policy.actor_target, model.policy.critic_target, model.policy.critic_twin_target):
            for param in [] if target is None else target.parameters():
                param.add_(th.as_tensor(rng.normal(0, 0.2, param.shape), dtype=param.dtype))
    if isinstance(model.replay_buffer, PrioritizedMultiAgentReplayBuffer):
        model.replay_buffer.update_priorities(np.arange(48), rng.uniform(0.05, 3.0, (48, N_AGENTS)))
    return model


def train_recording(model: PEMADDPG, gradient_steps: int = 1, seed: int = 3):
    """Run ``train()`` and return the batches it sampled."""
    batches = []
    sample = model.replay_buffer.sample

    def recording_sample(*args, **kwargs):
        batches.append(sample(*args, **kwargs))
        return batches[-1]

    model.replay_buffer.sample = recording_sample
    np.random.seed(seed)
    try:
        model.train(gradient_steps=gradient_steps, batch_size=BATCH)
    finally:
        del model.replay_buffer.sample
    return batches


def snapshot(model: PEMADDPG) -> dict[str, th.Tensor]:
    return {key: value.detach().clone() for key, value in model.policy.state_dict().items()}


def assert_params_match(model: PEMADDPG, expected: dict[str, th.Tensor], before: dict[str, th.Tensor]) -> None:
    after = snapshot(model)
    assert set(after) == set(expected)
    for key in after:
        th.testing.assert_close(after[key], expected[key], rtol=1e-5, atol=1e-6, msg=lambda m, k=key: f"{k}: {m}")
    # Not vacuous: every network moved well beyond the tolerance.
    nets = {key.split(".")[0] + "." for key in after}
    assert {"actor.", "critic.", "actor_target.", "critic_target."} <= nets
    for net in nets:
        moved = max(float((after[k] - before[k]).abs().max()) for k in after if k.startswith(net))
        assert moved > 1e-4, net


# ----------------------------------------------------------------------------------------------------------
# train(): one batched update against the per-agent reference.
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("policy", ["MlpPolicy", "AttentionPolicy"])
@pytest.mark.parametrize("max_grad_norm", [None, 0.05])
def test_one_update_matches_the_per_agent_reference(policy, max_grad_norm):
    # Linear schedules at progress 0.5: the learning rates and beta must follow the progress.
    model = make_model(
        policy,
        learning_rate=lambda p: 0.1 * p,
        critic_learning_rate=lambda p: 0.2 * p,
        actor_preactivation_penalty=0.1,
        max_grad_norm=max_grad_norm,
    )
    model._current_progress_remaining = 0.5
    buffer = model.replay_buffer
    leaf_mass = np.array([buffer.tree[k] for k in range(48)])
    before = snapshot(model)
    (data,) = train_recording(model)
    assert model._n_updates == 1
    # IS weights of the batch: (n P)^-beta / max with beta annealed to 0.5 + 0.5 * (1 - 0.5).
    assert buffer.beta == pytest.approx(0.75)
    w = (48 * leaf_mass[data.indices] / leaf_mass.sum()) ** -0.75
    np.testing.assert_allclose(data.weights[:, 0].numpy(), w / w.max(), rtol=1e-5)
    assert data.weights.min() < 0.9  # the weights matter in this batch
    expected, _ = ref_update(
        before, data, gamma=0.9, tau=0.2, actor_lr=0.05, critic_lr=0.1, penalty=0.1, max_grad_norm=max_grad_norm
    )
    assert_params_match(model, expected, before)


def test_one_update_with_the_defaults_matches_the_reference():
    # Adam as users get it (fused on CPU), the default pre-activation penalty, uniform replay.
    model = make_model(optimizer=None, prioritized_replay=False, learning_rate=1e-3, critic_learning_rate=2e-3)
    assert model.actor_preactivation_penalty == 1e-3
    before = snapshot(model)
    (data,) = train_recording(model)
    assert th.all(data.weights == 1)
    expected, _ = ref_update(
        before, data, gamma=0.9, tau=0.2, actor_lr=1e-3, critic_lr=2e-3, penalty=1e-3, optimizer="adam"
    )
    assert_params_match(model, expected, before)


def test_two_updates_match_two_reference_updates():
    # The second step must not see the first step's gradients (kept buffers are zeroed, not accumulated).
    model = make_model(learning_rate=0.05, critic_learning_rate=0.1, actor_preactivation_penalty=0.0)
    model._n_updates = 7  # as after an earlier train(): the counter adds up
    before = snapshot(model)
    batches = train_recording(model, gradient_steps=2)
    assert len(batches) == 2 and model._n_updates == 9
    expected = before
    for data in batches:
        expected, _ = ref_update(expected, data, gamma=0.9, tau=0.2, actor_lr=0.05, critic_lr=0.1, penalty=0.0)
    assert_params_match(model, expected, before)


def test_one_update_with_the_demonstration_anchor_matches_the_reference():
    model = make_model(learning_rate=0.05, critic_learning_rate=0.1)
    demonstrations = MultiAgentReplayBuffer(64, OBS_SPACE, ACT_SPACE, device="cpu")
    fill(demonstrations, 20, seed=5)
    # As after warm_start(anchor_alpha=1.5, anchor_decay_steps=4) and one update since: w = 1 - 1/4.
    model.demonstration_buffer, model.anchor_alpha, model.anchor_decay_steps = demonstrations, 1.5, 4
    model.anchor_active = True
    model._n_updates, model._warm_start_updates = 3, 2
    demo_batches = []
    sample = demonstrations.sample
    demonstrations.sample = lambda *args, **kwargs: demo_batches.append(sample(*args, **kwargs)) or demo_batches[-1]
    before = snapshot(model)
    (data,) = train_recording(model)
    (demo,) = demo_batches
    assert demo.observations.shape[0] == BATCH
    expected, _ = ref_update(
        before,
        data,
        gamma=0.9,
        tau=0.2,
        actor_lr=0.05,
        critic_lr=0.1,
        penalty=1e-3,
        demo=demo,
        anchor_weight=0.75,
        anchor_alpha=1.5,
    )
    assert_params_match(model, expected, before)


@pytest.mark.parametrize("policy", ["MlpPolicy", "AttentionPolicy"])
def test_twin_critics_with_delayed_actor_updates_match_the_reference(policy):
    # MATD3: the first update trains the critics only, the second also the actors and all targets.
    model = make_model(
        policy,
        twin_critics=True,
        target_policy_noise=0.4,
        target_noise_clip=0.3,
        learning_rate=0.05,
        critic_learning_rate=0.1,
        td_aggregation="max",
        per_epsilon=0.05,
    )
    assert model.critic_twin is not None
    twin_keys = [k for k in snapshot(model) if k.startswith("critic_twin.")]
    assert twin_keys and not th.equal(
        snapshot(model)["critic_twin." + twin_keys[0][12:]], snapshot(model)["critic." + twin_keys[0][12:]]
    )  # independently initialized
    before = snapshot(model)
    th.manual_seed(11)
    batches = train_recording(model, gradient_steps=2)
    th.manual_seed(11)  # the smoothing noise: the update's only draws from torch's generator
    noises = [0.4 * th.randn(BATCH, N_AGENTS, ACT_DIM) for _ in batches]
    assert max(float(n.abs().max()) for n in noises) > 0.3  # the clip matters
    kwargs = dict(gamma=0.9, tau=0.2, actor_lr=0.05, critic_lr=0.1, penalty=1e-3, twin=True, noise_clip=0.3)
    middle, _ = ref_update(before, batches[0], smoothing_noise=noises[0], actor_step=False, **kwargs)
    for key in middle:
        if not key.startswith(("critic.", "critic_twin.")):
            th.testing.assert_close(middle[key], before[key], rtol=0, atol=0)
    expected, td_errors = ref_update(middle, batches[1], smoothing_noise=noises[1], **kwargs)
    assert_params_match(model, expected, before)
    assert model._n_updates == 2
    # The second batch's priorities: (max_i of the critics' mean |td| + eps)^alpha.
    mass = np.array([model.replay_buffer.tree[k] for k in batches[1].indices])
    np.testing.assert_allclose(mass, (td_errors.numpy().max(axis=1) + 0.05) ** 0.7, rtol=1e-5)


def test_twin_critic_settings_are_checked_and_saved(tmp_path):
    with pytest.raises(ValueError, match="n_critics"):
        make_model(policy_kwargs=dict(n_critics=3))
    with pytest.raises(ValueError, match="policy_delay"):
        make_model(policy_delay=0)
    with pytest.raises(ValueError, match="target_noise_clip"):
        make_model(target_policy_noise=0.2, target_noise_clip=0.0)
    with pytest.raises(ValueError, match="twin_critics=True"):
        make_model(policy_kwargs=dict(n_critics=2))  # one setting, not a policy kwarg beside two algorithm ones
    plain = make_model()
    assert plain.critic_twin is None and plain.policy_delay == 1 and plain.target_policy_noise == 0.0
    model = make_model("AttentionPolicy", twin_critics=True)  # MATD3's three changes from one setting
    assert model.policy_delay == 2 and model.target_policy_noise == 0.2 and model.target_noise_clip == 0.5
    assert make_model(twin_critics=True, policy_delay=3).policy_delay == 3  # each still tunable
    model.save(tmp_path / "matd3.zip")
    loaded = PEMADDPG.load(tmp_path / "matd3.zip", device="cpu")
    assert loaded.policy.n_critics == 2 and loaded.policy_delay == 2 and loaded.target_policy_noise == 0.2
    assert loaded.twin_critics
    for key, value in snapshot(model).items():
        th.testing.assert_close(snapshot(loaded)[key], value, rtol=0, atol=0)
    # One optimizer steps both critics.
    optimized = {id(p) for group in loaded.critic.optimizer.param_groups for p in group["params"]}
    assert {id(p) for p in loaded.critic_twin.parameters()} <= optimized


class HalfObservation:
    """A demonstrator in the env's units: each agent's action is half its first observation entries."""

    def __init__(self):
        self.calls = []

    def predict(self, obs, deterministic=True):
        self.calls.append(obs.copy())
        return 0.5 * obs[..., :ACT_DIM] * 3.0, None  # up to 1.5: past the bounds, so the clamp matters


def test_the_queried_demonstrator_labels_the_replay_batch_of_the_anchor():
    model = make_model(learning_rate=0.05, critic_learning_rate=0.1)
    demonstrator = HalfObservation()
    model.query_demonstrator, model.anchor_demonstrator = True, demonstrator
    model.demonstration_buffer, model.anchor_alpha = MultiAgentReplayBuffer(8, OBS_SPACE, ACT_SPACE), 1.5
    model.demonstration_buffer.sample = None  # recorded demonstrations must not be drawn
    before = snapshot(model)
    (data,) = train_recording(model)
    (queried,) = demonstrator.calls
    np.testing.assert_array_equal(queried, data.observations.numpy())
    labels = th.as_tensor(1.5 * data.observations.numpy()[..., :ACT_DIM]).clamp(-1, 1)
    assert float(labels.abs().max()) == 1.0
    expected, _ = ref_update(
        before,
        data,
        gamma=0.9,
        tau=0.2,
        actor_lr=0.05,
        critic_lr=0.1,
        penalty=1e-3,
        demo=data._replace(actions=labels),
        anchor_weight=1.0,
        anchor_alpha=1.5,
    )
    assert_params_match(model, expected, before)
    model.anchor_demonstrator = None  # as after load: a clear error, not a silent plain update
    with pytest.raises(ValueError, match="anchor_demonstrator"):
        train_recording(model)


def test_train_with_an_sb3_action_noise_instead_of_the_adaptive_one():
    noise = NormalActionNoise(np.zeros(ACT_DIM), np.full(ACT_DIM, 0.1))
    model = make_model(adaptive_noise=False, action_noise=noise, learning_rate=0.05, critic_learning_rate=0.1)
    assert model.exploration_noise is None
    before = snapshot(model)
    (data,) = train_recording(model)
    expected, _ = ref_update(before, data, gamma=0.9, tau=0.2, actor_lr=0.05, critic_lr=0.1, penalty=1e-3)
    assert_params_match(model, expected, before)


class Doubling:
    """A stand-in for VecNormalize: what the buffer calls to normalize observations."""

    def normalize_obs(self, obs):
        return obs * 2


def test_train_samples_observations_normalized_by_the_vec_normalize_env():
    model = make_model()
    model._vec_normalize_env = Doubling()
    (data,) = train_recording(model)
    stored = model.replay_buffer.observations[data.indices, 0]
    np.testing.assert_allclose(data.observations.numpy(), 2 * stored)


@pytest.mark.parametrize("policy", ["MlpPolicy", "AttentionPolicy"])
def test_losses_match_the_reference_losses(policy):
    model = make_model(policy, actor_preactivation_penalty=0.0)
    params = snapshot(model)
    np.random.seed(0)
    data = model.replay_buffer.sample(BATCH)
    critic_loss, td_errors = model._critic_loss(data)
    _, expected_td = ref_update(params, data, gamma=0.9, tau=0.2, actor_lr=0, critic_lr=0, penalty=0)
    th.testing.assert_close(td_errors, expected_td, rtol=1e-5, atol=1e-6)
    assert not td_errors.requires_grad
    expected_loss = (data.weights * expected_td**2).mean(dim=0).sum()
    th.testing.assert_close(critic_loss, expected_loss, rtol=1e-5, atol=1e-6)
    # The actor loss: -sum_i mean Q_i with only agent i's action from its actor, the others' from the buffer.
    own = model.actor(data.observations).detach()
    expected_actor = 0.0
    for i in range(N_AGENTS):
        replaced = data.actions.clone()
        replaced[:, i] = own[:, i]
        expected_actor -= ref_q(params, "critic", i, data.observations, replaced).mean()
    th.testing.assert_close(model._actor_loss(data), expected_actor, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("penalty", [1e-3, 0.5])
def test_preactivation_penalty_adds_c_times_the_mean_square(penalty):
    model = make_model(actor_preactivation_penalty=penalty)
    np.random.seed(0)
    data = model.replay_buffer.sample(BATCH)
    with_penalty = model._actor_loss(data)
    model.actor_preactivation_penalty = 0.0
    without = model._actor_loss(data)
    pre = th.stack([ref_actor_pre(snapshot(model), "actor", i, data.observations) for i in range(N_AGENTS)], 1)
    expected = penalty * sum((pre[:, i] ** 2).mean() for i in range(N_AGENTS))
    assert float(expected) > 0
    th.testing.assert_close(with_penalty - without, expected, rtol=1e-4, atol=1e-8)


def test_terminal_transitions_do_not_bootstrap_and_timeouts_do():
    model = make_model(prioritized_replay=False)
    buffer = model.replay_buffer
    dones, timeouts = buffer.dones[:48, 0], buffer.timeouts[:48, 0]
    assert dones.any() and (dones * timeouts).any() and (dones * (1 - timeouts)).any()
    data = buffer._get_samples(np.arange(48), env_indices=np.zeros(48, dtype=np.int64))
    np.testing.assert_array_equal(data.dones[:, 0].numpy(), dones * (1 - timeouts))
    params = snapshot(model)
    _, td_errors = model._critic_loss(data)
    q = th.stack([ref_q(params, "critic", i, data.observations, data.actions) for i in range(N_AGENTS)], 1)
    terminal = data.dones[:, 0] == 1
    th.testing.assert_close(td_errors[terminal], q[terminal] - data.rewards[terminal], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("aggregation", sorted(AGGREGATIONS))
def test_stored_priorities_are_the_aggregated_td_errors_of_the_trained_batch(aggregation):
    model = make_model(td_aggregation=aggregation, per_epsilon=0.05, learning_rate=0.05, critic_learning_rate=0.1)
    buffer = model.replay_buffer
    old_mass = np.array([buffer.tree[k] for k in range(64)])
    old_max = buffer.max_priority
    before = snapshot(model)
    (data,) = train_recording(model)
    _, td_errors = ref_update(before, data, gamma=0.9, tau=0.2, actor_lr=0.05, critic_lr=0.1, penalty=1e-3)
    priorities = AGGREGATIONS[aggregation](np.abs(td_errors.numpy().astype(np.float64))) + 0.05
    mass = np.array([buffer.tree[k] for k in range(64)])
    np.testing.assert_allclose(mass[data.indices], priorities**0.7, rtol=1e-5)
    untouched = np.setdiff1d(np.arange(64), data.indices)
    np.testing.assert_array_equal(mass[untouched], old_mass[untouched])
    assert buffer.tree.total == pytest.approx(mass.sum())
    assert buffer.max_priority == pytest.approx(max(old_max, priorities.max()), rel=1e-5)


# ----------------------------------------------------------------------------------------------------------
# The critics' forward and q_with_own_actions against the reference.
# ----------------------------------------------------------------------------------------------------------


def make_critic(kind: str, n_agents: int = N_AGENTS, share_heads: bool = False):
    th.manual_seed(0)
    if kind == "mlp":
        return MlpCentralCritic(n_agents, OBS_DIM, ACT_DIM, [8, 8], share_heads=share_heads)
    return AttentionCentralCritic(
        n_agents, OBS_DIM, ACT_DIM, [8, 8], embed_dim=EMBED_DIM, n_heads=N_HEADS, share_heads=share_heads
    )


def critic_inputs(n_agents: int = N_AGENTS, seed: int = 0):
    g = th.Generator().manual_seed(seed)
    obs = th.rand(BATCH, n_agents, OBS_DIM, generator=g) * 2 - 1
    actions = th.rand(BATCH, n_agents, ACT_DIM, generator=g) * 2 - 1
    own = th.rand(BATCH, n_agents, ACT_DIM, generator=g) * 2 - 1
    return obs, actions, own


@pytest.mark.parametrize("kind", ["mlp", "attention"])
@pytest.mark.parametrize("share_heads", [False, True])
@pytest.mark.parametrize("n_agents", [1, N_AGENTS])
def test_critic_forward_matches_the_reference(kind, share_heads, n_agents):
    critic = make_critic(kind, n_agents, share_heads)
    params = {f"critic.{key}": value for key, value in critic.state_dict().items()}
    obs, actions, _ = critic_inputs(n_agents)
    q = critic(obs, actions)
    assert q.shape == (BATCH, n_agents)
    for i in range(n_agents):
        th.testing.assert_close(q[:, i], ref_q(params, "critic", i, obs, actions, share_heads), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", ["mlp", "attention"])
@pytest.mark.parametrize("share_heads", [False, True])
def test_q_with_own_actions_matches_the_reference_values_and_gradients(kind, share_heads):
    critic = make_critic(kind, share_heads=share_heads)
    params = {f"critic.{key}": value.detach() for key, value in critic.state_dict().items()}
    obs, actions, own = critic_inputs()
    own = own.requires_grad_(True)
    q = critic.q_with_own_actions(obs, actions, own)
    (grad,) = th.autograd.grad(q.sum(), own)
    for i in range(N_AGENTS):
        own_i = own[:, i].detach().clone().requires_grad_(True)
        replaced = th.cat([actions[:, :i], own_i[:, None], actions[:, i + 1 :]], dim=1)
        expected = ref_q(params, "critic", i, obs, replaced, share_heads)
        th.testing.assert_close(q[:, i], expected, rtol=1e-5, atol=1e-6)
        # Q_i's gradient reaches only agent i's own action, and equals the full (non-cached) gradient.
        (expected_grad,) = th.autograd.grad(expected.sum(), own_i)
        th.testing.assert_close(grad[:, i], expected_grad, rtol=1e-5, atol=1e-6)


def test_attention_attends_with_the_keys_it_is_given():
    critic = make_critic("attention")
    params = {f"critic.{key}": value for key, value in critic.state_dict().items()}
    obs, actions, own = critic_inputs()
    e_own, e_stored = critic.embed_agents(obs, own), critic.embed_agents(obs, actions)
    th.testing.assert_close(e_own, ref_embed(params, "critic", obs, own))
    contexts = {"self": critic.attend(e_own), "given": critic.attend(e_own, key_embeddings=e_stored)}
    for i in range(N_AGENTS):
        th.testing.assert_close(contexts["self"][:, i], ref_context(params, "critic", i, e_own, e_own))
        th.testing.assert_close(contexts["given"][:, i], ref_context(params, "critic", i, e_own, e_stored))


# ----------------------------------------------------------------------------------------------------------
# Buffers: the sum-tree, proportional stratified sampling, IS weights, keys, stored fields.
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("capacity", [1, 2, 7, 16])
def test_sum_tree_update_and_find_match_brute_force(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    values = np.zeros(capacity)
    for _ in range(10):
        leaves = rng.integers(0, capacity, size=rng.integers(1, 2 * capacity + 1))  # duplicates too
        # Small integers (some zero): every prefix sum is exact, so queries on the leaf boundaries are fair.
        new = rng.integers(0, 5, size=len(leaves)).astype(np.float64)
        tree.update(leaves, new)
        values[leaves] = new  # the last write wins in both
        assert tree.total == pytest.approx(values.sum())
        np.testing.assert_array_equal(tree[np.arange(capacity)], values)
        if values.sum() == 0:
            continue
        queries = np.concatenate([rng.uniform(0, values.sum(), 30), np.cumsum(values)[:-1], [0.0]])
        queries = queries[queries < values.sum()]
        np.testing.assert_array_equal(tree.find(queries), np.searchsorted(np.cumsum(values), queries, side="right"))
        assert np.all(values[tree.find(queries)] > 0)


def test_sum_tree_find_never_returns_an_empty_leaf_despite_rounding():
    # Found by search: subtracting 0.24 + 0.04 in float leaves v above the last leaf's 0.56 at the top of
    # the range, and only the empty-right-subtree guard keeps find() off the empty leaf 3.
    tree = SumTree(3)
    tree.update(np.arange(3), np.array([0.24, 0.04, 0.56]))
    np.testing.assert_array_equal(tree.find(np.array([np.nextafter(tree.total, 0), 0.0, 0.25])), [2, 0, 1])
    # Integer queries (a list) work too: find() works on a float64 copy, never on the caller's array.
    tree.update(np.arange(3), np.array([1.0, 2.0, 3.0]))
    queries = np.array([0, 1, 2, 3, 5])
    np.testing.assert_array_equal(tree.find(queries), [0, 1, 1, 2, 2])
    np.testing.assert_array_equal(queries, [0, 1, 2, 3, 5])
    np.testing.assert_array_equal(tree.find([0, 3]), [0, 2])


def test_sum_tree_rejects_bad_values_and_capacity():
    for bad in (-1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match=r"^Sum-tree values must be finite and non-negative\.$"):
            SumTree(4).update([0], [bad])
    with pytest.raises(ValueError):
        SumTree(0)
    assert SumTree(5)._n_leaves == 8 and SumTree(1)._n_leaves == 1


def prioritized_buffer(n_envs: int = 1, rows: int = 32, **kwargs) -> PrioritizedMultiAgentReplayBuffer:
    kwargs = dict(dict(alpha=0.6, beta=0.4, epsilon=0.01), **kwargs)
    # SB3's buffer_size counts transitions over all envs: rows x n_envs.
    return PrioritizedMultiAgentReplayBuffer(rows * n_envs, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=n_envs, **kwargs)


def add_keyed(buffer: MultiAgentReplayBuffer, n: int, start: int = 0) -> None:
    """Transitions whose observation encodes (step, env), so a sample tells which row it came from."""
    n_envs = buffer.n_envs
    for step in range(start, start + n):
        obs = np.zeros((n_envs, N_AGENTS, OBS_DIM), np.float32)
        obs[:, :, 0] = step
        obs[:, :, 1] = np.arange(n_envs)[:, None]
        actions = np.tile(
            np.arange(N_AGENTS * ACT_DIM, dtype=np.float32).reshape(N_AGENTS, ACT_DIM) / 10, (n_envs, 1, 1)
        )
        infos = [
            {
                "agent_rewards": np.arange(N_AGENTS, dtype=np.float32) + 10 * step + e,
                "TimeLimit.truncated": step % 4 == 1,
            }
            for e in range(n_envs)
        ]
        dones = np.full(n_envs, step % 2 == 1)
        buffer.add(obs, obs + 0.5, actions + step, np.full(n_envs, -99.0), dones, infos)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_importance_weights_and_stratified_proportional_sampling(n_envs):
    buffer = prioritized_buffer(n_envs, alpha=0.7, beta=0.6)
    add_keyed(buffer, 20)
    n = 20 * n_envs
    rng = np.random.default_rng(0)
    td = rng.uniform(0, 4, (n, N_AGENTS))
    buffer.update_priorities(np.arange(n), td)
    mass = (td.mean(axis=1) + 0.01) ** 0.7
    np.random.seed(0)
    data = buffer.sample(BATCH)
    keys = data.indices
    p = mass[keys] / mass.sum()
    np.testing.assert_allclose(data.weights[:, 0].numpy(), (n * p) ** -0.6 / ((n * p) ** -0.6).max(), rtol=1e-5)
    assert data.weights.max() == 1.0
    # Sample k falls in the k-th equal slice of the total mass.
    edges = np.concatenate([[0.0], np.cumsum(mass)])
    slice_width = mass.sum() / BATCH
    k = np.arange(BATCH)
    assert np.all(edges[keys] < (k + 1) * slice_width) and np.all(edges[keys + 1] > k * slice_width)
    # The rows returned are those of the keys: key = step * n_envs + env.
    np.testing.assert_array_equal(data.observations[:, 0, 0].numpy(), keys // n_envs)
    np.testing.assert_array_equal(data.observations[:, 0, 1].numpy(), keys % n_envs)


def test_each_slice_of_the_mass_gets_its_own_uniform_draw():
    buffer = prioritized_buffer(rows=64)
    add_keyed(buffer, 64)  # 64 equal masses, 8 per slice of a batch of 8
    np.random.seed(0)
    offsets = buffer.sample(8).indices % 8  # where in its slice each sample fell
    assert len(np.unique(offsets)) > 2  # one shared draw would put every sample at the same offset


def test_proportional_sampling_frequencies():
    buffer = prioritized_buffer(alpha=1.0)
    add_keyed(buffer, 4)
    buffer.update_priorities(np.arange(4), np.array([[1.0], [2.0], [3.0], [4.0]]).repeat(N_AGENTS, 1) - 0.01)
    np.random.seed(0)
    counts = np.bincount(np.concatenate([buffer.sample(10).indices for _ in range(300)]), minlength=4)
    np.testing.assert_allclose(counts / counts.sum(), [0.1, 0.2, 0.3, 0.4], atol=0.01)


def test_sampling_an_empty_buffer_fails_clearly():
    with pytest.raises(RuntimeError, match=r"^Cannot sample from an empty replay buffer\.$"):
        prioritized_buffer().sample(4)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_new_transitions_enter_at_the_max_priority_at_their_keys(n_envs):
    buffer = prioritized_buffer(n_envs, rows=4, alpha=0.5)
    add_keyed(buffer, 3)
    np.testing.assert_allclose(buffer.tree[np.arange(3 * n_envs)], 1.0)
    assert buffer.tree.total == pytest.approx(3 * n_envs)
    buffer.update_priorities(np.arange(3 * n_envs), np.full((3 * n_envs, N_AGENTS), 0.5))
    buffer.update_priorities(np.array([1]), np.full((1, N_AGENTS), 8.99))
    assert buffer.max_priority == pytest.approx(9.0)
    add_keyed(buffer, 2, start=3)  # fills row 3, then wraps around to row 0
    rows = np.arange(n_envs)
    np.testing.assert_allclose(buffer.tree[3 * n_envs + rows], 3.0)
    np.testing.assert_allclose(buffer.tree[rows], 3.0)
    kept = np.arange(n_envs, 3 * n_envs)
    np.testing.assert_allclose(buffer.tree[kept], np.where(kept == 1, 3.0, 0.51**0.5))


def test_update_priorities_takes_tensors_and_checks_shapes():
    buffer = prioritized_buffer(alpha=1.0, epsilon=0.01)
    add_keyed(buffer, 4)
    buffer.update_priorities(np.array([2]), th.tensor([[-1.0, 2.0, -3.0]], requires_grad=True))
    assert buffer.tree[2] == pytest.approx(2.01)  # |td| before aggregating: mean(1, 2, 3) + eps
    # float32 TD errors are aggregated in float64, as the tree stores them.
    td = th.tensor([[0.1, 0.7, 0.3]], dtype=th.float32)
    buffer.update_priorities(np.array([3]), td)
    assert buffer.tree[3] == np.abs(td.numpy().astype(np.float64)).mean() + 0.01
    with pytest.raises(ValueError, match="shape"):
        buffer.update_priorities(np.array([0, 1]), np.ones((2, N_AGENTS + 1)))


@pytest.mark.parametrize("memory_efficient", [False, True])
def test_stored_fields_come_back_at_their_keys(memory_efficient):
    n_envs = 2
    buffer = MultiAgentReplayBuffer(
        16 * n_envs,
        OBS_SPACE,
        ACT_SPACE,
        device="cpu",
        n_envs=n_envs,
        optimize_memory_usage=memory_efficient,
        handle_timeout_termination=not memory_efficient,
    )
    add_keyed(buffer, 8)
    steps, envs = np.array([0, 1, 2, 5, 5, 6]), np.array([1, 0, 1, 0, 1, 1])
    weights = np.linspace(0.1, 0.6, 6)
    data = buffer._get_samples(steps, env_indices=envs, weights=weights)
    np.testing.assert_array_equal(data.indices, steps * n_envs + envs)
    np.testing.assert_array_equal(data.observations[:, :, 0].numpy(), np.repeat(steps[:, None], N_AGENTS, 1))
    np.testing.assert_array_equal(data.observations[:, 0, 1].numpy(), envs)
    if memory_efficient:  # the next observation is the next row's observation
        np.testing.assert_array_equal(data.next_observations[:, 0, 0].numpy(), steps + 1)
    else:
        np.testing.assert_array_equal(data.next_observations[:, 0, 0].numpy(), steps + 0.5)
    base = np.arange(N_AGENTS * ACT_DIM, dtype=np.float32).reshape(N_AGENTS, ACT_DIM) / 10
    np.testing.assert_allclose(data.actions.numpy(), base[None] + steps[:, None, None])
    # Each agent's own reward, not the team reward passed to add().
    np.testing.assert_array_equal(data.rewards.numpy(), np.arange(N_AGENTS)[None] + (10 * steps + envs)[:, None])
    odd, timeout = steps % 2 == 1, steps % 4 == 1
    expected_dones = odd if memory_efficient else odd & ~timeout
    np.testing.assert_array_equal(data.dones[:, 0].numpy(), expected_dones)
    np.testing.assert_allclose(data.weights[:, 0].numpy(), weights, rtol=1e-6)
    assert data.weights.dtype == th.float32 and data.observations.dtype == th.float32
    # Without weights: all ones; without env indices: each row still comes from the env its key names.
    np.random.seed(0)
    data = buffer._get_samples(steps)
    assert th.all(data.weights == 1) and data.weights.shape == (6, 1)
    np.testing.assert_array_equal(data.observations[:, 0, 1].numpy(), data.indices % n_envs)
    np.testing.assert_array_equal(data.indices // n_envs, steps)
    assert len(np.unique(data.indices % n_envs)) == n_envs


def test_samples_are_normalized_by_the_vec_normalize_env():
    buffer = MultiAgentReplayBuffer(8, OBS_SPACE, ACT_SPACE, device="cpu")
    add_keyed(buffer, 4)
    data = buffer._get_samples(np.array([3]), env=Doubling(), env_indices=np.array([0]))
    assert float(data.observations[0, 0, 0]) == 6.0 and float(data.next_observations[0, 0, 0]) == 7.0


def test_add_without_agent_rewards_fails_clearly():
    buffer = MultiAgentReplayBuffer(8, OBS_SPACE, ACT_SPACE, device="cpu")
    obs = np.zeros((1, N_AGENTS, OBS_DIM), np.float32)
    with pytest.raises(KeyError) as error:
        buffer.add(obs, obs, np.zeros((1, N_AGENTS, ACT_DIM)), np.zeros(1), np.zeros(1), [{}])
    assert error.value.args[0] == (
        "The infos have no 'agent_rewards': the multi-agent buffer needs the stacked env adapter "
        "(sb3_pemaddpg.make_stacked_vec_env), which reports each agent's reward."
    )


def test_the_delayed_actor_update_counts_across_train_calls():
    # SB3 calls train(gradient_steps=1) once per env step: the delay must count updates, not steps of one call.
    model = make_model(twin_critics=True)
    updates = []
    for _ in range(4):
        before = {k: v.clone() for k, v in snapshot(model).items() if k.startswith("actor.")}
        model.train(gradient_steps=1, batch_size=BATCH)
        after = {k: v for k, v in snapshot(model).items() if k.startswith("actor.")}
        updates.append(any(not th.equal(before[k], after[k]) for k in before))
    assert updates == [False, True, False, True]

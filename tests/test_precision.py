"""bf16 autocast and torch.compile of the update: the same losses, TD errors and gradients as fp32 eager."""

import warnings

import numpy as np
import pytest
import torch as th

from sb3_pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_pemaddpg.common.probe_envs import TargetActionProbe
from sb3_pemaddpg.common.runtime import has_fast_bf16

N_AGENTS, OBS_DIM, BATCH = 3, 8, 256


def make_model(algo, **kwargs):
    policy_kwargs = dict(net_arch=[64, 64], embed_dim=32, n_heads=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bf16 without a fast path
        return algo(
            TargetActionProbe(n_agents=N_AGENTS, obs_dim=OBS_DIM),
            seed=0,
            device="cpu",
            policy_kwargs=policy_kwargs,
            **kwargs,
        )


def large_return_batch(model) -> MultiAgentReplayBufferSamples:
    """A batch whose Q values are ~50-100 and whose terminal rewards are +-100, as in long urban episodes."""
    for critic in (model.critic, model.critic_target):
        last = critic.heads[-1] if hasattr(critic, "heads") else critic.q[-1]
        with th.no_grad():
            last.bias.fill_(75.0)
    gen = th.Generator().manual_seed(0)
    obs = th.rand(BATCH, N_AGENTS, OBS_DIM, generator=gen) * 2 - 1
    dones = (th.rand(BATCH, 1, generator=gen) < 0.5).float()
    rewards = dones * 100.0 * th.sign(th.randn(BATCH, N_AGENTS, generator=gen)) + (1 - dones) * th.randn(
        BATCH, N_AGENTS, generator=gen
    )
    return MultiAgentReplayBufferSamples(
        observations=obs,
        actions=th.rand(BATCH, N_AGENTS, 1, generator=gen) * 2 - 1,
        next_observations=th.rand(BATCH, N_AGENTS, OBS_DIM, generator=gen) * 2 - 1,
        dones=dones,
        rewards=rewards,
        weights=th.rand(BATCH, 1, generator=gen) * 0.9 + 0.1,
        indices=np.arange(BATCH),
    )


def gradients(loss, params):
    return th.cat([g.flatten() for g in th.autograd.grad(loss, params)])


def cosine(a, b):
    return float(th.dot(a, b) / (a.norm() * b.norm()))


@pytest.mark.parametrize("algo", [PEMADDPG, MADDPG])
def test_bf16_update_agrees_with_fp32_on_large_returns(algo):
    model = make_model(algo)
    data = large_return_batch(model)
    critic_params, actor_params = list(model.critic.parameters()), list(model.actor.parameters())
    results = {}
    for precision in ("fp32", "bf16"):
        model.precision = precision
        critic_loss, td_errors = model._critic_loss(data)
        actor_loss = model._actor_loss(data)
        results[precision] = (td_errors, gradients(critic_loss, critic_params), gradients(actor_loss, actor_params))
    (td32, critic32, actor32), (td16, critic16, actor16) = results["fp32"], results["bf16"]
    assert td32.abs().mean() > 30 and td16.dtype == th.float32  # the TD errors (priorities) stay fp32
    assert float((td16 - td32).norm() / td32.norm()) <= 0.01
    assert cosine(critic16, critic32) >= 0.99
    assert cosine(actor16, actor32) >= 0.99


def test_bf16_changes_the_matmuls_but_keeps_the_q_heads_fp32():
    model = make_model(PEMADDPG)
    data = large_return_batch(model)
    model.precision = "bf16"
    with model._autocast():
        hidden = model.critic.heads[0](th.zeros(N_AGENTS, 4, 2 * 32))
        q = model.critic(data.observations, data.actions)
    assert hidden.dtype == th.bfloat16 and q.dtype == th.float32


def test_bad_precision_and_the_bf16_warning():
    with pytest.raises(ValueError, match="precision"):
        PEMADDPG(TargetActionProbe(), precision="fp16", device="cpu")
    if has_fast_bf16(th.device("cpu")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            PEMADDPG(TargetActionProbe(), precision="bf16", device="cpu")
    else:
        with pytest.warns(UserWarning, match="no fast bf16 path"):
            PEMADDPG(TargetActionProbe(), precision="bf16", device="cpu")


def test_compile_without_a_cpp_compiler_fails_early(monkeypatch):
    monkeypatch.delenv("CXX", raising=False)
    monkeypatch.setattr("shutil.which", lambda name: None)
    with pytest.raises(RuntimeError, match="C\\+\\+ compiler"):
        PEMADDPG(TargetActionProbe(), compile_losses=True, device="cpu")


@pytest.mark.slow
def test_compiled_losses_give_the_eager_update():
    eager, compiled = make_model(MADDPG, batch_size=BATCH), make_model(MADDPG, batch_size=BATCH, compile_losses=True)
    data = large_return_batch(eager)
    large_return_batch(compiled)
    (loss, td_errors), (expected_loss, expected_td) = compiled._critic_loss_fn(data), eager._critic_loss(data)
    th.testing.assert_close(loss, expected_loss, rtol=1e-5, atol=1e-4)
    th.testing.assert_close(td_errors, expected_td, rtol=1e-5, atol=1e-4)
    th.testing.assert_close(compiled._actor_loss_fn(data), eager._actor_loss(data), rtol=1e-5, atol=1e-4)
    critic_loss, _ = compiled._critic_loss_fn(data)
    th.testing.assert_close(
        gradients(critic_loss, list(compiled.critic.parameters())),
        gradients(eager._critic_loss(data)[0], list(eager.critic.parameters())),
        rtol=1e-4,
        atol=1e-5,
    )

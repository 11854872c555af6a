"""The CPU settings that ``learn()`` trains under (sb3_pemaddpg.common.runtime): threads and denormals."""

import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_pemaddpg import MADDPG, MAPPO, PEMADDPG
from sb3_pemaddpg.common import runtime
from sb3_pemaddpg.common.probe_envs import TargetActionProbe, TargetProbeEnv

FAST = dict(learning_starts=4, batch_size=4, buffer_size=64, policy_kwargs=dict(net_arch=[8, 8]), device="cpu")


class RecordSettings(BaseCallback):
    """Records torch's intra-op thread count and the denormal mode at every step of ``learn()``."""

    def __init__(self) -> None:
        super().__init__()
        self.threads: set[int] = set()
        self.flushed: set[bool] = set()

    def _on_step(self) -> bool:
        self.threads.add(th.get_num_threads())
        self.flushed.add(runtime.denormals_flushed())
        return True


def learn(algo: str, callback: BaseCallback, **kwargs) -> None:
    if algo == "MAPPO":
        model = MAPPO(TargetProbeEnv(), n_steps=8, batch_size=8, n_epochs=1, seed=0, device="cpu", **kwargs)
        model.learn(16, callback=callback)
    else:
        model = {"PEMADDPG": PEMADDPG, "MADDPG": MADDPG}[algo](
            TargetActionProbe(n_agents=2, obs_dim=3), seed=0, **FAST, **kwargs
        )
        model.learn(8, callback=callback)


@pytest.fixture
def torch_default_threads(monkeypatch):
    """torch at its own default of 2 threads, as a fresh process on a 2-core machine starts."""
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(runtime, "_TORCH_STARTUP_THREADS", 2)
    monkeypatch.setattr(runtime, "_chosen_threads", None)
    th.set_num_threads(2)


def test_the_denormal_probe_reads_the_mode_and_the_block_restores_the_callers():
    assert not runtime.denormals_flushed()
    with runtime.flush_denormals():
        assert runtime.denormals_flushed()
    assert not runtime.denormals_flushed()
    th.set_flush_denormal(True)
    try:
        with runtime.flush_denormals():
            pass
        assert runtime.denormals_flushed()  # the caller's mode, not the default
        with runtime.flush_denormals(enabled=False):
            assert runtime.denormals_flushed()
    finally:
        th.set_flush_denormal(False)


@pytest.mark.parametrize("algo", ["PEMADDPG", "MADDPG", "MAPPO"])
def test_learn_trains_on_one_thread_with_denormals_flushed_and_restores_the_callers_settings(
    algo, torch_default_threads
):
    record = RecordSettings()
    learn(algo, record)
    assert record.threads == {1} and record.flushed == {True}
    assert th.get_num_threads() == 2 and not runtime.denormals_flushed()


@pytest.mark.parametrize("algo", ["PEMADDPG", "MAPPO"])
def test_learn_keeps_a_count_the_user_chose(algo, torch_default_threads):
    th.set_num_threads(3)  # torch.set_num_threads by the user: not torch's default of 2
    record = RecordSettings()
    learn(algo, record)
    assert record.threads == {3}
    assert th.get_num_threads() == 3


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["PEMADDPG", "MAPPO"])
def test_learn_takes_the_count_and_the_denormal_mode_it_is_given(algo, torch_default_threads):
    record = RecordSettings()
    learn(algo, record, num_threads=2, flush_denormal=False)
    assert record.threads == {2} and record.flushed == {False}
    assert th.get_num_threads() == 2


@pytest.mark.parametrize("algo", ["PEMADDPG", "MAPPO"])
def test_learn_keeps_a_count_set_through_the_runtime_even_if_it_is_torchs_default(algo, torch_default_threads):
    runtime.set_num_threads(2)  # torch's default here, as the zoo's --num-threads 0 sets it
    record = RecordSettings()
    learn(algo, record)
    assert record.threads == {2}


def test_omp_num_threads_counts_as_a_choice(torch_default_threads, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert runtime.resolve_num_threads(None) == 2
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert runtime.resolve_num_threads(None) == 1
    assert runtime.resolve_num_threads(4) == 4


def test_the_threads_are_left_alone_on_another_device(torch_default_threads):
    with runtime.training_threads(th.device("cuda"), None):
        assert th.get_num_threads() == 2


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_a_bad_thread_count_is_refused_at_construction(bad):
    with pytest.raises(ValueError, match="num_threads must be an int >= 1"):
        PEMADDPG(TargetActionProbe(n_agents=2, obs_dim=3), num_threads=bad, **FAST)
    with pytest.raises(ValueError, match="num_threads must be an int >= 1"):
        MAPPO(TargetProbeEnv(), num_threads=bad)


def test_the_zoos_thread_flag_is_a_choice_that_learn_keeps(torch_default_threads):
    from pemaddpg_zoo import commandline

    commandline.set_num_threads(0)  # --num-threads 0: torch's default count
    assert runtime.resolve_num_threads(None) == 2
    commandline.set_num_threads(1)
    assert runtime.resolve_num_threads(None) == 1

"""zoo/train.py -P: the progress bar counts the run's environment steps, and a resumed run's starts at its
checkpoint's step (issue 30: a resumed run keeps its progress bar)."""

import pytest
from stable_baselines3.common.callbacks import ProgressBarCallback

from pemaddpg_zoo import callbacks, registry, train

OFF_POLICY = ["policy_kwargs:dict(net_arch=[8])", "buffer_size:1000", "batch_size:16", "learning_starts:20"]


def tiny_args(algo: str, log_folder, n_timesteps: int, *extra: str) -> list[str]:
    return [
        *("--algo", algo, "-n", str(n_timesteps), "-f", str(log_folder), "--seed", "0", "--verbose", "0"),
        *("--eval-freq", "-1", "--eval-episodes", "1", "--env-kwargs", "max_steps:50", "-params", *OFF_POLICY),
        *extra,
    ]


def train_with_bar(argv: list[str]):
    """Train ``argv`` and return the result and the progress bar's tqdm (closed, its counts kept)."""
    manager = train.experiment_manager(train.parse_args(argv))
    result = manager.train()
    (bar,) = [callback for callback in manager.callbacks if isinstance(callback, ProgressBarCallback)]
    return result, bar.pbar


@pytest.mark.slow
def test_a_resumed_run_keeps_its_progress_bar_counting_from_the_checkpoint(tmp_path, monkeypatch):
    original = callbacks.EpisodeLogCallback._on_step

    def ctrl_c_at_130(self):
        if self.num_timesteps >= 130:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(callbacks.EpisodeLogCallback, "_on_step", ctrl_c_at_130)
    stopped, bar = train_with_bar(tiny_args("maddpg", tmp_path, 300, "--checkpoint-freq", "100", "-P"))
    assert not stopped.completed and (bar.initial, bar.total) == (0, 300)
    monkeypatch.undo()

    resumed, bar = train_with_bar(["--resume", str(stopped.run_dir), "--verbose", "0", "-P"])
    assert resumed.completed and resumed.model.num_timesteps == 300
    # From the checkpoint's step to the run's budget (SB3's own bar counts the 170 steps left from 0).
    assert (bar.initial, bar.n, bar.total) == (130, 300, 300)


@pytest.mark.slow
def test_the_progress_bar_counts_environment_steps_for_agents_as_envs(tmp_path):
    result, bar = train_with_bar(tiny_args("ddpg", tmp_path, 100, "-P"))
    per_step = registry.agents_per_step(registry.get_algo("ddpg"), result.model.get_env())
    assert per_step > 1 and result.model.num_timesteps == 100 * per_step  # SB3 counts agent transitions
    assert (bar.initial, bar.n, bar.total) == (0, 100, 100)

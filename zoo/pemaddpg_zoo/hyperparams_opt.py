"""Optuna search spaces of PE-MADDPG and its baselines (rl_zoo3's ``hyperparams_opt``, for this zoo's algos).

Each sampler takes an ``optuna.Trial`` and returns hyperparameters in the form of ``hyperparams/<algo>.yml``
(constructor keyword arguments, ``policy_kwargs`` as a dict), to be laid over the YAML's entry. Only
storable values are suggested (numbers and strings: lists such as ``net_arch`` go by name), and values
derived from several suggestions (``gamma``, the initial noise scale, ``embed_dim``) are recorded as
user attributes so a study shows what was trained. :func:`hyperparams_of_params` turns a stored trial's
params back into hyperparameters through the same sampler, so nothing is converted twice.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import optuna

#: Hidden layer widths by name (categorical choices must be storable, lists are not).
NET_ARCHS: dict[str, list[int]] = {"tiny": [32, 32], "small": [64, 64], "medium": [128, 128], "big": [256, 256]}
#: Attention embedding widths; every one is divisible by every head count below.
EMBED_DIMS = [64, 128, 256]
N_HEADS = [1, 2, 4, 8]
TD_AGGREGATIONS = ["mean", "max", "sum", "l2"]
#: Overrides by name (grids, sensitivity points) that belong in ``policy_kwargs``.
POLICY_KWARGS_KEYS = ("net_arch", "embed_dim", "n_heads")

Sampler = Callable[[optuna.Trial], dict[str, Any]]


def _sample_gamma(trial: optuna.Trial) -> float:
    # Sampled as 1 - gamma on a log scale: 0.99 and 0.999 differ as much as 0.9 and 0.99 do.
    gamma = 1.0 - trial.suggest_float("one_minus_gamma", 1e-3, 0.1, log=True)
    trial.set_user_attr("gamma", gamma)
    return gamma


def _sample_off_policy(trial: optuna.Trial, critic_lr: bool = True) -> dict[str, Any]:
    """What every off-policy learner here shares: learning rates, tau, gamma, batch, buffer, widths."""
    params: dict[str, Any] = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "tau": trial.suggest_float("tau", 1e-3, 0.05, log=True),
        "gamma": _sample_gamma(trial),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
        "buffer_size": trial.suggest_categorical("buffer_size", [10_000, 20_000, 50_000, 100_000]),
        "policy_kwargs": {"net_arch": NET_ARCHS[trial.suggest_categorical("net_arch", list(NET_ARCHS))]},
    }
    if critic_lr:
        params["critic_learning_rate"] = trial.suggest_float("critic_learning_rate", 1e-5, 3e-3, log=True)
    return params


def _sample_per(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "prioritized_replay": True,
        "per_alpha": trial.suggest_float("per_alpha", 0.2, 1.0),
        "per_beta": trial.suggest_float("per_beta", 0.2, 1.0),
        "td_aggregation": trial.suggest_categorical("td_aggregation", TD_AGGREGATIONS),
    }


def _sample_adaptive_noise(trial: optuna.Trial) -> dict[str, Any]:
    """
    Bounds first, then the initial scale as a fraction of the way between them, so that
    ``noise_sigma_min < noise_sigma < noise_sigma_max`` holds for every sample (the ranges of the bounds do
    not overlap and the fraction stays inside (0, 1)).
    """
    low = trial.suggest_float("noise_sigma_min", 0.005, 0.1, log=True)
    high = trial.suggest_float("noise_sigma_max", 0.2, 1.0)
    fraction = trial.suggest_float("noise_sigma_fraction", 0.05, 0.95)
    sigma = low + fraction * (high - low)
    trial.set_user_attr("noise_sigma", sigma)
    return {
        "adaptive_noise": True,
        "noise_sigma": sigma,
        "noise_sigma_min": low,
        "noise_sigma_max": high,
        "noise_sigma_step": trial.suggest_float("noise_sigma_step", 0.005, 0.1, log=True),
    }


def _sample_fixed_noise(trial: optuna.Trial) -> dict[str, Any]:
    return {"adaptive_noise": False, "noise_sigma": trial.suggest_float("noise_sigma", 0.05, 0.5)}


def _sample_attention(trial: optuna.Trial) -> dict[str, Any]:
    embed_dim = trial.suggest_categorical("embed_dim", EMBED_DIMS)
    n_heads = trial.suggest_categorical("n_heads", N_HEADS)
    return {"policy": "AttentionPolicy", "policy_kwargs": {"embed_dim": embed_dim, "n_heads": n_heads}}


def _merge(*parts: dict[str, Any]) -> dict[str, Any]:
    """Later parts win, except ``policy_kwargs``, whose keys are merged."""
    merged: dict[str, Any] = {}
    for part in parts:
        for key, value in part.items():
            if key == "policy_kwargs":
                merged[key] = {**merged.get(key, {}), **value}
            else:
                merged[key] = value
    return merged


def sample_pemaddpg_params(trial: optuna.Trial) -> dict[str, Any]:
    """PE-MADDPG: the off-policy core, PER, adaptive noise and the attention critic."""
    parts = (_sample_off_policy(trial), _sample_per(trial), _sample_adaptive_noise(trial), _sample_attention(trial))
    return _merge(*parts)


def sample_maddpg_params(trial: optuna.Trial) -> dict[str, Any]:
    """MADDPG: uniform replay, fixed Gaussian noise, MLP critics."""
    return _merge(_sample_off_policy(trial), _sample_fixed_noise(trial))


def sample_maddpg_per_params(trial: optuna.Trial) -> dict[str, Any]:
    """MADDPG + PER."""
    return _merge(_sample_off_policy(trial), _sample_fixed_noise(trial), _sample_per(trial))


def sample_maddpg_noise_params(trial: optuna.Trial) -> dict[str, Any]:
    """MADDPG + adaptive noise."""
    return _merge(_sample_off_policy(trial), _sample_adaptive_noise(trial))


def sample_maddpg_attention_params(trial: optuna.Trial) -> dict[str, Any]:
    """MADDPG + attention critic."""
    return _merge(_sample_off_policy(trial), _sample_fixed_noise(trial), _sample_attention(trial))


def sample_ddpg_params(trial: optuna.Trial) -> dict[str, Any]:
    """Independent DDPG learners with shared parameters: one learning rate, Gaussian noise of ``noise_std``."""
    return _merge(
        _sample_off_policy(trial, critic_lr=False),
        {"noise_type": "normal", "noise_std": trial.suggest_float("noise_std", 0.05, 0.5)},
    )


def sample_mappo_params(trial: optuna.Trial) -> dict[str, Any]:
    """MAPPO: rollout length, epochs, GAE, clipping, entropy, gradient clip, widths."""
    gae_lambda = 1.0 - trial.suggest_float("one_minus_gae_lambda", 1e-3, 0.1, log=True)
    trial.set_user_attr("gae_lambda", gae_lambda)
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "n_steps": trial.suggest_categorical("n_steps", [100, 200, 400, 800]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 15]),
        "gamma": _sample_gamma(trial),
        "gae_lambda": gae_lambda,
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "ent_coef": trial.suggest_float("ent_coef", 1e-5, 0.05, log=True),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.5, 10.0, log=True),
        "policy_kwargs": {"net_arch": NET_ARCHS[trial.suggest_categorical("net_arch", list(NET_ARCHS))]},
    }


HYPERPARAMS_SAMPLER: dict[str, Sampler] = {
    "pemaddpg": sample_pemaddpg_params,
    "maddpg": sample_maddpg_params,
    "maddpg_per": sample_maddpg_per_params,
    "maddpg_noise": sample_maddpg_noise_params,
    "maddpg_attention": sample_maddpg_attention_params,
    "ddpg": sample_ddpg_params,
    "mappo": sample_mappo_params,
}


def get_sampler(algo: str) -> Sampler:
    """
    The search space of ``algo``.

    :param algo: a key of :data:`HYPERPARAMS_SAMPLER`
    :return: the sampler function
    """
    try:
        return HYPERPARAMS_SAMPLER[algo]
    except KeyError:
        known = ", ".join(sorted(HYPERPARAMS_SAMPLER))
        raise ValueError(f"No search space for algo {algo!r}; known: {known}.") from None


def hyperparams_of_params(algo: str, params: dict[str, Any]) -> dict[str, Any]:
    """
    The hyperparameters a trial with these stored ``params`` trained with (for ``--trial-id``).

    :param algo: the algo whose sampler made the trial
    :param params: ``FrozenTrial.params``
    :return: the hyperparameters, as the sampler returned them
    """
    return get_sampler(algo)(optuna.trial.FixedTrial(params))


def merge_hyperparams(base: dict[str, Any], sampled: dict[str, Any]) -> dict[str, Any]:
    """
    ``base`` (a YAML entry) overridden by ``sampled``; ``policy_kwargs`` are merged key by key, so a sampled
    ``net_arch`` keeps the YAML's other policy settings.

    :param base: the resolved hyperparameters of the algo and env
    :param sampled: a sampler's output
    :return: a new dict
    """
    base_kwargs = base.get("policy_kwargs") or {}
    if isinstance(base_kwargs, str):
        raise TypeError("merge_hyperparams needs policy_kwargs as a dict, not a string: resolve the YAML first.")
    return _merge(base, sampled)


def apply_overrides(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """
    ``base`` with single values set by name, as grids and sensitivity points give them: ``net_arch``
    (a name of :data:`NET_ARCHS` or a list), ``embed_dim`` and ``n_heads`` go into ``policy_kwargs``.

    :param base: the resolved hyperparameters (``policy_kwargs`` a dict)
    :param overrides: name -> value
    :return: a new dict
    """
    top: dict[str, Any] = {}
    policy_kwargs: dict[str, Any] = {}
    for key, value in overrides.items():
        if key == "net_arch" and isinstance(value, str):
            if value not in NET_ARCHS:
                raise ValueError(f"Unknown net_arch {value!r}; use one of {sorted(NET_ARCHS)} or a list of widths.")
            value = NET_ARCHS[value]
        (policy_kwargs if key in POLICY_KWARGS_KEYS else top)[key] = value
    return merge_hyperparams(base, {**top, **({"policy_kwargs": policy_kwargs} if policy_kwargs else {})})

"""Model files: a full SB3 save or a policy-only zip of ``zoo/export_policy.py``, and what such a zip records.

``runs`` re-exports these (``runs.load_model_file`` and friends), which is how the scripts call them.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from pemaddpg_zoo.registry import get_algo, make_env_fn

__all__ = ["POLICY_ONLY_ENTRY", "load_model_file", "load_policy_zip", "read_policy_only_info"]


#: The entry of a policy-only zip (``zoo/export_policy.py``) that records where it came from.
POLICY_ONLY_ENTRY = "zoo_policy_only.json"
#: Networks named ``<name>_target`` are the slow copies that only training reads: a policy-only zip leaves them
#: out and loading rebuilds each from its online network ``<name>``.
TARGET_SUFFIX = "_target"


def network_name(state_dict_key: str) -> str:
    """The policy's network that a state-dict key belongs to (``critic_twin_target.heads.0.bias`` ->
    ``critic_twin_target``)."""
    return state_dict_key.split(".", 1)[0]


def target_network_names(state_dict_keys: Any) -> set[str]:
    """The target networks (``actor_target``, ``critic_twin_target``, ...) among a policy's state-dict keys."""
    return {network_name(key) for key in state_dict_keys if network_name(key).endswith(TARGET_SUFFIX)}


def _restore_dropped_targets(policy: Any, loaded_keys: Any, path: str | Path) -> None:
    """Copy each online network into its target where the zip had no target; any other missing weight is an
    error (``set_parameters(exact_match=False)`` would leave it at its random initialisation without a word)."""
    missing = set(policy.state_dict()) - set(loaded_keys)
    dropped = target_network_names(missing)
    unexplained = sorted(key for key in missing if network_name(key) not in dropped)
    if unexplained:
        raise ValueError(
            f"{path} lacks the policy weights {unexplained[:5]} (of {len(unexplained)}): not a zip of "
            "this algorithm's policy, or a damaged one; export it again with zoo/export_policy.py."
        )
    for name in sorted(dropped):
        getattr(policy, name).load_state_dict(getattr(policy, name[: -len(TARGET_SUFFIX)]).state_dict())


def load_model_file(path: str | Path, algo: str, device: str = "auto") -> BaseAlgorithm:
    """
    Load a model ``.zip``: a full SB3 save, or a policy-only zip of ``zoo/export_policy.py`` (SB3's ``load``
    insists on the optimizers' state, which such a zip leaves out: its networks are loaded as SB3 would,
    without the optimizers, and its target networks are copies of the online ones; it can predict, and training
    on it starts the optimizers and targets afresh).

    :param path: the ``.zip`` (a pickle: load only files you trust)
    :param algo: the algorithm that trained it
    :param device: the torch device
    :return: the model (no env attached)
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    cls = get_algo(algo).cls
    with zipfile.ZipFile(path) as archive:
        policy_only = POLICY_ONLY_ENTRY in archive.namelist()
    if not policy_only:
        return cls.load(path, device=device)
    data, params, pytorch_variables = load_from_zip_file(path, device=device)
    # SB3's load, up to set_parameters, which here loads only the networks the zip has.
    model = cls(policy=data["policy_class"], env=None, device=device, _init_setup_model=False)
    model.__dict__.update(data)
    model._setup_model()
    model.set_parameters(params, exact_match=False, device=device)
    _restore_dropped_targets(model.policy, params["policy"], path)
    for name, value in (pytorch_variables or {}).items():
        if value is not None:
            from stable_baselines3.common.utils import recursive_setattr

            recursive_setattr(model, f"{name}.data", value.data)
    return model


def read_policy_only_info(path: str | Path) -> dict[str, Any] | None:
    """What ``zoo/export_policy.py`` recorded in a policy-only zip (algo, env, env_kwargs, source), else ``None``."""
    with zipfile.ZipFile(path) as archive:
        if POLICY_ONLY_ENTRY not in archive.namelist():
            return None
        return json.loads(archive.read(POLICY_ONLY_ENTRY))


def load_policy_zip(path: str | Path, device: str = "auto") -> tuple[BaseAlgorithm, Callable[[], Any], dict[str, Any]]:
    """
    A policy-only zip of ``zoo/export_policy.py`` with everything needed to play it: it records its algo, task
    and env settings, so nothing has to be named (the analysis scripts use it; ``evaluate.py --model`` reads the
    same record and lets its flags override it).

    :param path: the policy-only ``.zip``
    :param device: the torch device
    :return: the model, a factory of the env it was trained on (the zoo's adapter), and the zip's record
    """
    info = read_policy_only_info(path)
    if info is None:
        raise ValueError(
            f"{path} is not a policy-only zip of zoo/export_policy.py (it records no algo or env); load a full "
            "SB3 save with load_model_file(path, algo) and build its env with registry.make_env_fn"
        )
    env_fn = make_env_fn(info["env"], info.get("env_kwargs", {}))
    return load_model_file(path, info["algo"], device=device), env_fn, info

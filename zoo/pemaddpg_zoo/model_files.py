"""Model files: a policy file (``sb3_pemaddpg.common.policy_files``, what ``zoo/export_policy.py`` writes), a
full SB3 save, or an older policy-only zip (SB3's zip less the optimizers; the committed results before policy
files), and what a policy file or policy-only zip records.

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
from sb3_pemaddpg.common.policy_files import LoadedPolicy, is_policy_file, load_policy_file, read_policy_record

__all__ = [
    "POLICY_ONLY_ENTRY",
    "canonical_task",
    "load_model_file",
    "load_policy_zip",
    "read_model_file_info",
    "read_policy_only_info",
]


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


def canonical_task(env_id: str, env_kwargs: dict[str, Any] | None) -> tuple[str, dict[str, Any]]:
    """
    The task a run flew, by the name of its version: ``urban_inspection_v1`` with task v2's settings
    (``speed_control="speed"``, ``formation_cost="closing"``: the same episodes bit for bit) is
    ``urban_inspection_v2`` without them, so that a v2 policy's record says v2.

    :param env_id: the env id the run was given
    :param env_kwargs: its env settings
    :return: the env id and the settings left
    """
    env_kwargs = dict(env_kwargs or {})
    if env_id != "urban_inspection_v1":
        return env_id, env_kwargs
    from urban_uav import urban_inspection_v1, urban_inspection_v2

    if urban_inspection_v2.REWARD_WEIGHTS is not urban_inspection_v1.REWARD_WEIGHTS:
        return env_id, env_kwargs  # v2 would then differ in more than its settings
    added = {k: v for k, v in urban_inspection_v2.SETTINGS.items() if urban_inspection_v1.SETTINGS.get(k) != v}
    if not all(k in env_kwargs and env_kwargs[k] == v for k, v in added.items()):
        return env_id, env_kwargs
    return "urban_inspection_v2", {k: v for k, v in env_kwargs.items() if k not in added}


def load_model_file(path: str | Path, algo: str | None, device: str = "auto") -> BaseAlgorithm | LoadedPolicy:
    """
    Load a model file: a policy file (``zoo/export_policy.py``: the actors alone, a :class:`LoadedPolicy` with
    ``predict``), a full SB3 save, or an older policy-only zip (SB3's ``load`` insists on the optimizers' state,
    which such a zip leaves out: its networks are loaded as SB3 would, without the optimizers, and its target
    networks are copies of the online ones; it can predict, and training on it starts the optimizers and
    targets afresh).

    :param path: the file (an SB3 ``.zip`` is a pickle: load only files you trust; a policy file is not one)
    :param algo: the algorithm that trained it (a policy file records it: ``None`` takes the recorded one)
    :param device: the torch device
    :return: the model (no env attached), or the policy file's policy
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    if is_policy_file(path):
        loaded = load_policy_file(path, device=device)
        trained_by = loaded.record["algorithm"]
        if algo is not None and get_algo(algo).cls.__name__ != trained_by:
            raise ValueError(
                f"{path} holds a {trained_by} policy, not --algo {algo}'s: pass --algo {loaded.record['algo']}."
            )
        return loaded
    if algo is None:
        raise ValueError(f"{path} is not a policy file: name the algorithm that trained it (--algo).")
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


def read_model_file_info(path: str | Path) -> dict[str, Any] | None:
    """
    What a model file records: a policy file's record, or what ``zoo/export_policy.py`` recorded in an older
    policy-only zip (both have ``algo``, ``env``, ``env_kwargs``); ``None`` for a full SB3 save.

    :param path: the model file
    :raises ValueError: for a policy file of an unknown format version
    """
    if is_policy_file(path):
        return read_policy_record(path)
    with zipfile.ZipFile(path) as archive:
        if POLICY_ONLY_ENTRY not in archive.namelist():
            return None
        return json.loads(archive.read(POLICY_ONLY_ENTRY))


#: The name of :func:`read_model_file_info` before policy files (the scripts of ``results/`` call it).
read_policy_only_info = read_model_file_info


def load_policy_zip(
    path: str | Path, device: str = "auto"
) -> tuple[BaseAlgorithm | LoadedPolicy, Callable[[], Any], dict[str, Any]]:
    """
    A policy file or an older policy-only zip with everything needed to play it: it records its algo, task and
    env settings, so nothing has to be named (the analysis scripts use it; ``evaluate.py --model`` reads the
    same record and lets its flags override it).

    :param path: the policy file or policy-only ``.zip``
    :param device: the torch device
    :return: the policy (or model), a factory of the env it was trained on (the zoo's adapter), and the record
    """
    info = read_model_file_info(path)
    if info is None:
        raise ValueError(
            f"{path} is not a policy-only zip of zoo/export_policy.py (it records no algo or env); load a full "
            "SB3 save with load_model_file(path, algo) and build its env with registry.make_env_fn"
        )
    env_fn = make_env_fn(info["env"], info.get("env_kwargs", {}))
    return load_model_file(path, info["algo"], device=device), env_fn, info

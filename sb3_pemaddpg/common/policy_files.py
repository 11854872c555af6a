"""One policy file format: the trained actors and a JSON record of what they are, for committing, evaluating and
sharing a policy without its critics, optimizers, target networks or buffers.

A policy file is a zip (conventionally named ``<name>.policy.zip``) with two entries:

- ``record.json``: the record (:data:`FORMAT_VERSION`; readable without torch, e.g. ``unzip -p f record.json``):
  ``format``, ``format_version``, ``algorithm`` (the class, e.g. ``PEMADDPG``), ``algo`` (the caller's name for
  it, e.g. the zoo's ``maddpg_per``), ``policy_class`` and ``policy_kwargs`` (the policy's own constructor
  parameters, as ``policy.save()`` records them, less the optimizer and the learning-rate schedules),
  ``observation_space`` and ``action_space`` (Boxes: shape, dtype, bounds with ``"inf"``/``"-inf"``),
  ``agent_ids``, ``agent_observation_sizes``, ``agent_action_sizes``, ``n_agents`` (``None`` where the model
  has none: the agents-as-envs policies of DDPG and MAPPO),
  ``env`` and ``env_kwargs`` (the task the policy flies), ``seed``, ``steps``, ``num_timesteps``, ``commit``,
  ``observation_normalization`` (a ``VecNormalize``'s observation statistics, or ``None``), ``actor_keys`` and
  ``saved_with`` (commit, package and torch versions at saving), plus anything else the caller recorded;
- ``actor.pt``: the actors' weights, a flat state dict of the policy's actor entries (``actor.*`` of
  PE-MADDPG, MADDPG and DDPG; the features extractor, policy net, action net and ``log_std`` of MAPPO), written
  by ``torch.save`` and read with ``weights_only=True``.

Neither entry is an arbitrary pickle: a policy file holds tensors and JSON, and loading imports classes only from
``torch``, ``stable_baselines3`` and ``sb3_pemaddpg``. :func:`load_policy_file` rebuilds the policy with its own
class (the network builder of training), loads the actors (critics stay at their initialisation: acting never
reads them) and returns a :class:`LoadedPolicy` whose ``predict(obs, deterministic=True)`` gives the trained
model's actions bit for bit.
"""

from __future__ import annotations

import importlib
import io
import json
import pathlib
import subprocess
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import VecNormalize

import sb3_pemaddpg

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "RECORD_ENTRY",
    "WEIGHTS_ENTRY",
    "LoadedPolicy",
    "actor_state_dict",
    "is_policy_file",
    "load_policy_file",
    "read_policy_record",
    "save_policy_file",
]

#: The ``format`` entry of every record, so that a policy file is told apart from SB3's model zips.
FORMAT = "sb3_pemaddpg.policy_file"
#: The record layout this module writes; :func:`load_policy_file` refuses any other.
FORMAT_VERSION = 1
RECORD_ENTRY, WEIGHTS_ENTRY = "record.json", "actor.pt"
#: The packages whose classes a record may name (policy classes, activations, features extractors).
_TRUSTED_MODULES = ("torch.", "stable_baselines3.", "sb3_pemaddpg.")
#: Constructor parameters left out of the record: the spaces have their own entries, and the optimizer and the
#: learning-rate schedules only train (loading passes SB3's dummy schedule, as ``Policy.load`` does).
_NOT_RECORDED = frozenset(
    {"observation_space", "action_space", "lr_schedule", "critic_lr_schedule", "optimizer_class", "optimizer_kwargs"}
)
#: MAPPO's (SB3's ``ActorCriticPolicy``'s) state-dict entries that acting reads; the value side is left out.
_ACTOR_CRITIC_ACTOR_PREFIXES = (
    "features_extractor.",
    "pi_features_extractor.",
    "mlp_extractor.policy_net.",
    "action_net.",
    "log_std",
)
#: The entries the library fills in; a caller's record may not set them.
_LIBRARY_KEYS = frozenset(
    {
        "format",
        "format_version",
        "algorithm",
        "policy_class",
        "policy_kwargs",
        "observation_space",
        "action_space",
        "num_timesteps",
        "observation_normalization",
        "actor_keys",
        "saved_with",
    }
)


# ------------------------------------------------------------------------------------------ actors
def _is_actor_key(policy: BasePolicy, key: str) -> bool:
    if isinstance(policy, ActorCriticPolicy):
        return key.startswith(_ACTOR_CRITIC_ACTOR_PREFIXES)
    # PE-MADDPG/MADDPG (MultiAgentPolicy) and DDPG (TD3Policy) keep their actors in `actor`; `actor_target` is
    # read only by training.
    return key.startswith("actor.")


def actor_state_dict(policy: BasePolicy) -> dict[str, th.Tensor]:
    """
    The entries of ``policy.state_dict()`` that acting reads, on the CPU.

    :param policy: a PE-MADDPG/MADDPG ``MultiAgentPolicy``, DDPG's ``TD3Policy`` or MAPPO's ``ActorCriticPolicy``
    :return: ``{key: tensor}``, keys as in the policy's state dict (e.g. ``actor.mu.0.weight``)
    :raises TypeError: for a policy without a known actor
    """
    if not isinstance(policy, ActorCriticPolicy) and not isinstance(getattr(policy, "actor", None), th.nn.Module):
        raise TypeError(
            f"{type(policy).__name__} has no actor this format knows (an `actor` module or SB3's ActorCriticPolicy)."
        )
    return {key: value.detach().cpu() for key, value in policy.state_dict().items() if _is_actor_key(policy, key)}


# ------------------------------------------------------------------------------------------ JSON values
def _class_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _import_class(name: str, what: str) -> type:
    """The class ``module.QualName`` from a trusted package (:data:`_TRUSTED_MODULES`)."""
    if not name.startswith(_TRUSTED_MODULES):
        raise ValueError(f"The policy file names {what} {name!r}, outside {_TRUSTED_MODULES}: refused.")
    module_name, _, qualname = name.rpartition(".")
    try:
        value: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            value = getattr(value, part)
    except (ImportError, AttributeError) as error:
        raise ValueError(f"The policy file names {what} {name!r}, which this installation lacks ({error}).") from error
    if not isinstance(value, type):
        raise ValueError(f"The policy file names {what} {name!r}, which is not a class.")
    return value


def _to_json(value: Any, where: str) -> Any:
    """A constructor parameter as JSON: classes as ``{"__class__": "module.QualName"}``, tuples as lists."""
    if isinstance(value, type):
        return {"__class__": _class_name(value)}
    if isinstance(value, Mapping):
        return {str(key): _to_json(item, f"{where}.{key}") for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_json(item, f"{where}[{i}]") for i, item in enumerate(value)]
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(
        f"{where} = {value!r} has no JSON form (only classes, numbers, strings, lists and dicts do): a policy "
        "file cannot record it."
    )


def _from_json(value: Any, where: str) -> Any:
    if isinstance(value, dict):
        if set(value) == {"__class__"}:
            return _import_class(value["__class__"], where)
        return {key: _from_json(item, f"{where}.{key}") for key, item in value.items()}
    if isinstance(value, list):
        return [_from_json(item, where) for item in value]
    return value


def _bounds_json(values: np.ndarray) -> Any:
    """Box bounds as standard JSON (``"inf"``/``"-inf"`` for infinite ones); float32 values round-trip exactly."""

    def bound(item: Any) -> Any:
        if isinstance(item, list):
            return [bound(x) for x in item]
        return item if np.isfinite(item) else ("inf" if item > 0 else "-inf")

    return bound(values.tolist())


def _json_text(value: Any, indent: str = "") -> str:
    """Indented JSON with each list of numbers (a space's bounds, the statistics) on one line."""
    inner = indent + "  "
    if isinstance(value, dict) and value:
        items = [f"{inner}{json.dumps(key)}: {_json_text(item, inner)}" for key, item in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and value and any(isinstance(item, (dict, list)) for item in value):
        if all(isinstance(item, list) for item in value) and not any(
            isinstance(x, (dict, list)) for item in value for x in item
        ):
            return "[\n" + ",\n".join(inner + json.dumps(item, allow_nan=False) for item in value) + f"\n{indent}]"
        return "[\n" + ",\n".join(inner + _json_text(item, inner) for item in value) + f"\n{indent}]"
    return json.dumps(value, allow_nan=False)


def _space_to_json(space: spaces.Space, what: str) -> dict[str, Any]:
    if not isinstance(space, spaces.Box):
        raise ValueError(f"The {what} is {space}; a policy file records Box spaces only.")
    return {
        "type": "Box",
        "shape": list(space.shape),
        "dtype": str(space.dtype),
        "low": _bounds_json(space.low),
        "high": _bounds_json(space.high),
    }


def _space_from_json(data: Mapping[str, Any]) -> spaces.Box:
    if data.get("type") != "Box":
        raise ValueError(f"The policy file records a {data.get('type')!r} space; this version reads Box spaces only.")
    dtype = np.dtype(data["dtype"])
    low = np.array(data["low"], dtype=np.float64).astype(dtype)  # float("inf") parses the strings
    high = np.array(data["high"], dtype=np.float64).astype(dtype)
    return spaces.Box(low=low.reshape(data["shape"]), high=high.reshape(data["shape"]), dtype=dtype)


def _git_commit() -> str | None:
    """``git rev-parse HEAD`` of the package's checkout, ``None`` outside git."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=pathlib.Path(sb3_pemaddpg.__file__).parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _normalization_record(model: BaseAlgorithm, vec_normalize: VecNormalize | None) -> dict[str, Any] | None:
    """A ``VecNormalize``'s observation statistics as JSON (float64 values round-trip exactly), or ``None``."""
    normalizer = vec_normalize if vec_normalize is not None else model.get_vec_normalize_env()
    if normalizer is None or not normalizer.norm_obs:
        return None
    obs_rms = normalizer.obs_rms
    if isinstance(obs_rms, dict):
        raise ValueError("The VecNormalize normalizes dict observations; a policy file records Box observations only.")
    if tuple(obs_rms.mean.shape) != tuple(model.observation_space.shape or ()):
        raise ValueError(
            f"The VecNormalize's statistics have shape {obs_rms.mean.shape}, the model's observations "
            f"{model.observation_space.shape}: it normalized another env."
        )
    return {
        "mean": np.asarray(obs_rms.mean, dtype=np.float64).tolist(),
        "var": np.asarray(obs_rms.var, dtype=np.float64).tolist(),
        "count": float(obs_rms.count),
        "epsilon": float(normalizer.epsilon),
        "clip_obs": float(normalizer.clip_obs),
    }


# ------------------------------------------------------------------------------------------ save
def save_policy_file(
    model: BaseAlgorithm,
    path: str | pathlib.Path,
    record: Mapping[str, Any],
    vec_normalize: VecNormalize | None = None,
) -> pathlib.Path:
    """
    Write ``model``'s actors and a record of them as a policy file (the module docstring has the layout).

    :param model: a PEMADDPG, MADDPG, DDPG or MAPPO model
    :param path: the file to write (``.zip`` added when missing; ``<name>.policy.zip`` by convention)
    :param record: what the library cannot know, JSON-serializable: ``env`` (the task's id, e.g.
        ``urban_inspection_v2``; required) and ``env_kwargs``; optionally ``algo`` (default: the class name in
        lower case), ``seed`` (default ``model.seed``), ``steps`` (environment steps; default
        ``model.num_timesteps``), ``commit`` (the code that trained it; default ``git rev-parse HEAD``),
        ``agent_ids`` (default the model's) and anything else (a label, the run it came from)
    :param vec_normalize: the ``VecNormalize`` the model acted through (default: the model's own, if any): its
        observation statistics are recorded and applied by :meth:`LoadedPolicy.predict`
    :return: the file written
    :raises ValueError: for a record without ``env``, one that sets an entry the library fills in, or a
        constructor parameter with no JSON form
    """
    if not isinstance(record.get("env"), str) or not record["env"]:
        raise ValueError("The record needs 'env': the id of the task the policy flies (e.g. 'urban_inspection_v2').")
    clash = sorted(_LIBRARY_KEYS & set(record))
    if clash:
        raise ValueError(f"The record sets {clash}, which save_policy_file fills in from the model; drop them.")
    policy = model.policy
    weights = actor_state_dict(policy)
    kwargs = {key: value for key, value in policy._get_constructor_parameters().items() if key not in _NOT_RECORDED}
    shape = tuple(model.observation_space.shape or ())
    n_agents = shape[0] if len(shape) == 2 else None  # stacked (n_agents, obs_dim); agents-as-envs: one agent's
    agent_ids = record.get("agent_ids", getattr(model, "agent_ids", None) or None)
    commit = _git_commit()
    full: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "algorithm": type(model).__name__,
        "algo": type(model).__name__.lower(),
        "policy_class": _class_name(type(policy)),
        "policy_kwargs": _to_json(kwargs, "policy_kwargs"),
        "observation_space": _space_to_json(model.observation_space, "observation space"),
        "action_space": _space_to_json(model.action_space, "action space"),
        "agent_ids": list(agent_ids) if agent_ids is not None else None,
        # The agents' own sizes: smaller than the stacked ones when the adapter padded the spaces.
        "agent_observation_sizes": _to_json(getattr(model, "agent_observation_sizes", None), "sizes"),
        "agent_action_sizes": _to_json(getattr(model, "agent_action_sizes", None), "sizes"),
        "n_agents": n_agents,
        "env": None,  # the caller's (checked above); here for the entries' order
        "env_kwargs": {},
        "seed": model.seed,
        "steps": int(model.num_timesteps),
        "num_timesteps": int(model.num_timesteps),
        "commit": commit,
        "observation_normalization": _normalization_record(model, vec_normalize),
        "actor_keys": sorted(weights),
        "saved_with": {"commit": commit, "sb3_pemaddpg": sb3_pemaddpg.__version__, "torch": th.__version__},
    }
    full.update(_to_json(dict(record), "record"))
    text = _json_text(full)
    buffer = io.BytesIO()
    th.save(weights, buffer)
    path = pathlib.Path(path)
    path = path if path.suffix == ".zip" else path.with_name(path.name + ".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(RECORD_ENTRY, text + "\n")
        archive.writestr(WEIGHTS_ENTRY, buffer.getvalue())
    return path


# ------------------------------------------------------------------------------------------ load
def is_policy_file(path: str | pathlib.Path) -> bool:
    """Whether ``path`` is a policy file of this module (a zip with :data:`RECORD_ENTRY` and :data:`WEIGHTS_ENTRY`)."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return {RECORD_ENTRY, WEIGHTS_ENTRY} <= set(archive.namelist())


def read_policy_record(path: str | pathlib.Path) -> dict[str, Any]:
    """
    A policy file's record, its format checked.

    :param path: the policy file
    :return: the record
    :raises ValueError: for a file that is not a policy file, or one of another format version
    """
    if not is_policy_file(path):
        raise ValueError(f"{path} is not a policy file (a zip with {RECORD_ENTRY} and {WEIGHTS_ENTRY}).")
    with zipfile.ZipFile(path) as archive:
        record = json.loads(archive.read(RECORD_ENTRY))
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ValueError(f"{path}: {RECORD_ENTRY} does not describe a policy file (format is not {FORMAT!r}).")
    if record.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has policy file format version {record.get('format_version')!r}; this sb3-pemaddpg "
            f"({sb3_pemaddpg.__version__}) reads version {FORMAT_VERSION}."
        )
    return record


class LoadedPolicy:
    """
    A policy file's actors with SB3's ``predict`` (what ``model.predict`` gives, bit for bit).

    :param policy: the rebuilt policy, its actors loaded
    :param record: the file's record
    """

    def __init__(self, policy: BasePolicy, record: dict[str, Any]):
        self.policy = policy
        self.record = record
        self.observation_space = policy.observation_space
        self.action_space = policy.action_space
        self.device = policy.device
        self.agent_ids: list[str] | None = record.get("agent_ids")
        self.agent_observation_sizes: dict[str, int] = dict(record.get("agent_observation_sizes") or {})
        self.agent_action_sizes: dict[str, int] = dict(record.get("agent_action_sizes") or {})
        #: The environment steps the policy trained for (the record's ``steps``).
        self.num_timesteps = int(record.get("steps", record.get("num_timesteps", 0)))
        normalization = record.get("observation_normalization")
        self._obs_mean: np.ndarray | None = None
        self._obs_var: np.ndarray | None = None
        self._epsilon, self._clip_obs = 0.0, 0.0
        if normalization is not None:
            self._obs_mean = np.asarray(normalization["mean"], dtype=np.float64)
            self._obs_var = np.asarray(normalization["var"], dtype=np.float64)
            self._epsilon, self._clip_obs = float(normalization["epsilon"]), float(normalization["clip_obs"])

    @property
    def actor(self) -> th.nn.Module:
        """The actors' module (``policy.actor``; MAPPO: the whole policy)."""
        actor = getattr(self.policy, "actor", None)
        return actor if isinstance(actor, th.nn.Module) else self.policy

    def __repr__(self) -> str:
        return f"LoadedPolicy({self.record['algorithm']} {type(self.policy).__name__} on {self.record.get('env')})"

    def normalization_arrays(self) -> tuple[np.ndarray | None, np.ndarray | None, float]:
        """
        The recorded observation normalization as arrays: the mean, ``sqrt(var + epsilon)`` and the clip, each
        of the observations' shape (``None, None, 0.0`` when none was recorded).
        """
        if self._obs_mean is None or self._obs_var is None:
            return None, None, 0.0
        return self._obs_mean, np.sqrt(self._obs_var + self._epsilon), self._clip_obs

    def normalize_obs(self, observation: np.ndarray) -> np.ndarray:
        """
        The recorded ``VecNormalize`` statistics applied as ``VecNormalize.normalize_obs`` applies them (the
        observation unchanged when none were recorded).

        :param observation: raw observations, shape ``(..., *observation_space.shape)``
        :return: the observations the actors read (float32 when normalized)
        """
        mean, std, clip_obs = self.normalization_arrays()
        if mean is None or std is None:
            return observation
        return np.clip((observation - mean) / std, -clip_obs, clip_obs).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray | dict[str, np.ndarray], tuple[np.ndarray, ...] | None]:
        """
        The actions for raw observations (SB3's ``predict`` signature; the recorded normalization applied first).

        :param observation: one observation of ``observation_space`` or a batch of them (stacked algorithms:
            ``(n_agents, obs_dim)`` or ``(n_envs, n_agents, obs_dim)``; agents-as-envs: ``(n_agents, dim)``), or for
            stacked algorithms a dict agent -> ``(own_obs_dim,)`` / ``(n_envs, own_obs_dim)``
        :param state: unused (no recurrence)
        :param episode_start: unused
        :param deterministic: the mean action of a stochastic policy (MAPPO); the others are deterministic
        :return: the actions in the env's bounds, of the same form as ``observation``, and the state
        """
        if not isinstance(observation, dict):
            return self.policy.predict(self.normalize_obs(np.asarray(observation)), state, episode_start, deterministic)
        if not self.agent_ids or len(self.observation_space.shape or ()) != 2:
            raise ValueError("Dict observations need a stacked multi-agent policy (PE-MADDPG, MADDPG) with agent ids.")
        if set(observation) != set(self.agent_ids):
            raise ValueError(
                f"The observation dict has agents {sorted(observation)}, the policy was built for {self.agent_ids}."
            )
        stacked = np.stack([self._padded(agent, observation[agent]) for agent in self.agent_ids], axis=-2)
        actions, state = self.predict(stacked, state, episode_start, deterministic)
        assert isinstance(actions, np.ndarray)  # an array observation gives array actions
        sizes = self.agent_action_sizes
        return {agent: actions[..., i, : sizes.get(agent)] for i, agent in enumerate(self.agent_ids)}, state

    def _padded(self, agent: str, observation: np.ndarray) -> np.ndarray:
        """One agent's observation zero-padded to the stacked width, as SuperSuit pads it (``PEMADDPG.predict``)."""
        observation = np.asarray(observation)
        width = (self.observation_space.shape or (0,))[-1]
        own = self.agent_observation_sizes.get(agent, width)
        if observation.shape[-1:] not in ((own,), (width,)):
            raise ValueError(f"Agent {agent!r}'s observation has shape {observation.shape}; expected (..., {own}).")
        if observation.shape[-1] == width:
            return observation
        return np.pad(observation, [(0, 0)] * (observation.ndim - 1) + [(0, width - own)])


def load_policy_file(path: str | pathlib.Path, device: th.device | str = "cpu") -> LoadedPolicy:
    """
    Rebuild a policy file's policy (its own class and constructor parameters, as ``Policy.load`` does) with the
    recorded actor weights.

    :param path: a file of :func:`save_policy_file`
    :param device: the torch device (``"auto"``: a GPU when there is one)
    :return: the policy, with ``predict`` and the record
    :raises ValueError: for a file of another format version, one that lacks a weight the policy needs (or has one
        it does not), a weight of the wrong shape, or a class outside torch, SB3 and sb3-pemaddpg
    """
    device = get_device(device)
    record = read_policy_record(path)
    policy_class = _import_class(record["policy_class"], "the policy class")
    if not issubclass(policy_class, BasePolicy):
        raise ValueError(f"{path}: {record['policy_class']} is not an SB3 policy.")
    with zipfile.ZipFile(path) as archive:
        weights = th.load(io.BytesIO(archive.read(WEIGHTS_ENTRY)), map_location=device, weights_only=True)
    kwargs = _from_json(record["policy_kwargs"], "policy_kwargs")
    # Building the policy initialises its critics from torch's global generator: fork it, so that loading a
    # file leaves the caller's random streams as they were.
    with th.random.fork_rng(devices=[]):
        policy = policy_class(
            observation_space=_space_from_json(record["observation_space"]),
            action_space=_space_from_json(record["action_space"]),
            lr_schedule=BasePolicy._dummy_schedule,
            **kwargs,
        )
    expected = actor_state_dict(policy)
    missing, unexpected = sorted(set(expected) - set(weights)), sorted(set(weights) - set(expected))
    if missing or unexpected:
        raise ValueError(
            f"{path} does not hold this policy's actors: missing weights {missing}, unexpected weights {unexpected} "
            f"(a damaged file, or one of another architecture than {record['policy_class']} with the recorded "
            "policy_kwargs)."
        )
    wrong = [
        f"{key}: file {tuple(weights[key].shape)}, policy {tuple(value.shape)}"
        for key, value in expected.items()
        if weights[key].shape != value.shape
    ]
    if wrong:
        raise ValueError(f"{path} has weights of the wrong shape: {wrong}.")
    result = policy.load_state_dict(weights, strict=False)
    assert not result.unexpected_keys  # checked above: every file key is an actor key of the policy
    policy.to(device)
    policy.set_training_mode(False)
    return LoadedPolicy(policy, record)

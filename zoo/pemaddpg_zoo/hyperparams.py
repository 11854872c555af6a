"""The zoo's hyperparameters: reading ``hyperparams/<algo>.yml`` (rl-zoo format), checking the keys against the
algorithm's constructor, ``-params`` overrides, ``dict(...)`` strings (read as literals, never run) and
schedules (rl_zoo3's preprocessing), and building the model.
"""

from __future__ import annotations

import ast
import copy
import inspect
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import StoreDict as _ZooStoreDict
from rl_zoo3.utils import get_class_by_name
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import VecEnv
from torch import nn, optim

from pemaddpg_zoo.registry import get_algo

REPO_ROOT = Path(__file__).resolve().parents[2]  # zoo/pemaddpg_zoo/ -> the repository
HYPERPARAMS_DIR = REPO_ROOT / "hyperparams"

#: Keys of a hyperparameter entry that the zoo consumes (the others go to the algorithm's constructor).
ZOO_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "noise_type", "noise_std")
#: Constructor parameters set by command-line flags, never by the hyperparameters.
FLAG_PARAMETERS = {
    "env": "--env",
    "seed": "--seed",
    "verbose": "--verbose",
    "device": "--device",
    "tensorboard_log": "-tb",
}
#: Hyperparameters that may be schedules (``lin_<initial value>``), converted with rl-zoo's parser.
SCHEDULE_KEYS = ("learning_rate", "critic_learning_rate", "clip_range", "clip_range_vf")
#: Hyperparameters given as ``dict(...)`` strings (rl-zoo format), read by :func:`literal_value`.
KWARGS_KEYS = ("policy_kwargs", "replay_buffer_kwargs", "env_kwargs")
#: Where the class names of those strings may come from (``nn.ReLU``, ``th.optim.Adam``), and their prefix.
CLASS_MODULES = {"nn": nn, "th.optim": optim}


class StoreDict(_ZooStoreDict):
    """
    rl-zoo's ``key:value`` argparse action, values read by :func:`literal_value` (rl-zoo ``eval``s them),
    with an error naming the value it cannot parse.
    """

    def __call__(self, parser, namespace, values, option_string=None):
        parsed = {}
        for item in values:
            key, sep, value = item.partition(":")
            if not sep:
                parser.error(f"{option_string}: {item!r} is not key:value")
            try:
                parsed[key] = literal_value(value)
            except ValueError as error:
                parser.error(f"{option_string}: cannot parse {item!r}: {error}")
        setattr(namespace, self.dest, parsed)


# ------------------------------------------------------------------------------- literal values
def _class_by_name(node: ast.expr) -> type:
    name = ast.unparse(node)
    prefix, _, attr = name.replace("torch.", "th.", 1).rpartition(".")
    prefix = {"th.nn": "nn"}.get(prefix, prefix)
    value = getattr(CLASS_MODULES[prefix], attr, None) if prefix in CLASS_MODULES else None
    if not isinstance(value, type):
        raise ValueError(f"{name!r} is not a class of torch.nn or torch.optim (nn.<Name>, th.optim.<Name>)")
    return value


def _literal(node: ast.expr) -> Any:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _literal(node.operand)
        if isinstance(operand, (int, float)) and not isinstance(operand, bool):
            return -operand if isinstance(node.op, ast.USub) else operand
    elif isinstance(node, (ast.List, ast.Tuple)):
        items = [_literal(item) for item in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    elif isinstance(node, ast.Dict) and None not in node.keys:
        return {_literal(key): _literal(value) for key, value in zip(node.keys, node.values)}  # type: ignore[arg-type]
    elif isinstance(node, ast.Call) and ast.unparse(node.func) == "dict" and not node.args:
        if all(keyword.arg for keyword in node.keywords):
            return {keyword.arg: _literal(keyword.value) for keyword in node.keywords}
    elif isinstance(node, (ast.Name, ast.Attribute)):
        return _class_by_name(node)
    raise ValueError(f"{ast.unparse(node)!r} is not a literal, a dict(key=value, ...) or a torch.nn/optim class")


def literal_value(text: str) -> Any:
    """
    A hyperparameter written as a Python expression (rl-zoo's format, e.g. ``dict(net_arch=[64, 64],
    activation_fn=nn.Tanh)``), read without running code: numbers, strings, booleans, ``None``, lists,
    tuples, dicts, ``dict(key=value, ...)`` and the classes of ``torch.nn`` and ``torch.optim`` by name.
    :func:`literal_repr` writes such values back.

    :param text: the expression
    :return: its value
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise ValueError(f"{text!r} is not a Python expression ({error.msg})") from None
    return _literal(tree.body)


def literal_repr(value: Any) -> str:
    """The expression :func:`literal_value` reads back as ``value`` (``config.yml`` keeps kwargs this way)."""
    if isinstance(value, dict):
        if all(isinstance(key, str) and key.isidentifier() for key in value):
            return "dict(" + ", ".join(f"{key}={literal_repr(item)}" for key, item in value.items()) + ")"
        return "{" + ", ".join(f"{literal_repr(key)}: {literal_repr(item)}" for key, item in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(literal_repr(item) for item in value) + "]"
    if isinstance(value, tuple):
        items = [literal_repr(item) for item in value]
        return "(" + ", ".join(items) + ("," if len(items) == 1 else "") + ")"
    if isinstance(value, type):
        for prefix, module in CLASS_MODULES.items():
            if getattr(module, value.__name__, None) is value:
                return f"{prefix}.{value.__name__}"
        raise ValueError(f"{value!r} cannot be recorded in config.yml: only classes of torch.nn and torch.optim can.")
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return repr(value)
    raise ValueError(f"{value!r} cannot be recorded in config.yml: use literals, dicts, lists and torch classes.")


# --------------------------------------------------------------------------------- hyperparameters
def constructor_parameters(cls: type) -> set[str]:
    """The keyword parameters of ``cls``'s constructor, following ``**kwargs`` up the class hierarchy."""
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(vars(klass)["__init__"]).parameters.values()
        names.update(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return names - {"self", "_init_setup_model"}


def read_hyperparams(algo: str, env_id: str, conf_file: str | None = None) -> tuple[dict[str, Any], str]:
    """
    :param algo: the algorithm
    :param env_id: the env id (its entry is used, else ``default``)
    :param conf_file: the YAML file (default ``hyperparams/<algo>.yml``)
    :return: a copy of the entry, and where it came from (for messages)
    """
    path = Path(conf_file) if conf_file else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        # The zoo reads the repository's hyperparams/ (rl-zoo's layout), which a non-editable install lacks.
        hint = "" if conf_file else " (install the repository with pip install -e, or pass -conf)"
        raise FileNotFoundError(f"Hyperparameter file {path} not found{hint}.")
    with open(path) as file:
        entries = yaml.safe_load(file) or {}
    if not isinstance(entries, dict):
        raise ValueError(f"{path} must map env ids to hyperparameters, got {type(entries).__name__}.")
    key = env_id if env_id in entries else "default"
    if key not in entries:
        raise ValueError(f"No hyperparameters for {env_id!r} nor 'default' in {path}.")
    return dict(entries[key] or {}), f"{path} [{key}]"


def check_hyperparams(algo: str, hyperparams: dict[str, Any], source: str = "the hyperparameters") -> None:
    """
    Refuse keys that are neither constructor parameters of the algorithm nor zoo keys, keys set by flags,
    and values that contradict the variant's fixed settings.
    """
    spec = get_algo(algo)
    known = constructor_parameters(spec.cls) - set(FLAG_PARAMETERS)
    for key, value in hyperparams.items():
        if key in FLAG_PARAMETERS:
            raise ValueError(f"Hyperparameter {key!r} in {source} is set with {FLAG_PARAMETERS[key]}, not in the YAML.")
        if key not in known and key not in ZOO_KEYS:
            import difflib

            close = difflib.get_close_matches(key, sorted(known | set(ZOO_KEYS)), n=3)
            hint = f" Did you mean {close}?" if close else ""
            raise ValueError(
                f"Unknown hyperparameter {key!r} in {source}: not a parameter of {spec.cls.__name__} nor a zoo key "
                f"{list(ZOO_KEYS)}.{hint}"
            )
        if key in spec.fixed_kwargs and value != spec.fixed_kwargs[key]:
            raise ValueError(
                f"Algo {algo!r} fixes {key}={spec.fixed_kwargs[key]!r}; {source} sets {key}={value!r}. Remove it."
            )


def parse_kwargs(key: str, value: Any) -> dict[str, Any]:
    """A ``dict(...)`` string of the YAML (rl-zoo format) as a dict, read by :func:`literal_value`."""
    if isinstance(value, str):
        try:
            value = literal_value(value)
        except ValueError as error:
            raise ValueError(f"Malformed {key} {value!r}: {error}") from None
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"Malformed {key}: expected a dict (e.g. 'dict(net_arch=[256, 256])'), got {value!r}.")
    return value


def budget_of(hyperparams: dict[str, Any], requested: int, source: str) -> int:
    """
    The environment steps to train: ``-n`` when given (``> 0``), else the hyperparameters' ``n_timesteps``.

    :param hyperparams: the resolved hyperparameters
    :param requested: ``-n`` (``<= 0``: not given)
    :param source: where the hyperparameters came from, for the error
    :raises ValueError: neither gives a positive budget
    """
    n_timesteps = requested if requested > 0 else int(hyperparams.get("n_timesteps", 0))
    if n_timesteps <= 0:
        raise ValueError(f"No n_timesteps in {source}; pass -n.")
    return n_timesteps


def resolve_hyperparams(
    algo: str,
    env_id: str,
    conf_file: str | None = None,
    overrides: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    base: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], str]:
    """
    The run's hyperparameters in YAML form (strings kept, as saved in ``config.yml``), checked.

    :param algo: the algorithm
    :param env_id: the env id
    :param conf_file: the YAML file (default ``hyperparams/<algo>.yml``)
    :param overrides: ``-params`` values, over the YAML's
    :param env_kwargs: ``--env-kwargs``, merged key by key over the YAML's ``env_kwargs``
    :param base: hyperparameters to start from instead of the YAML (a resumed run's ``config.yml``)
    :return: the hyperparameters (``env_kwargs`` always a dict) and where they came from
    """
    get_algo(algo)
    if base is not None:
        hyperparams, source = dict(base), "the trained agent's config.yml"
    else:
        hyperparams, source = read_hyperparams(algo, env_id, conf_file)
    if overrides:
        hyperparams.update(overrides)
        source += " or -params"
    check_hyperparams(algo, hyperparams, source)
    hyperparams["env_kwargs"] = {**parse_kwargs("env_kwargs", hyperparams.get("env_kwargs")), **(env_kwargs or {})}
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if key in hyperparams:
            parse_kwargs(key, hyperparams[key])  # fail now, not after the env is built
    return hyperparams, source


def _action_noise(noise_type: str, noise_std: float, env: VecEnv) -> ActionNoise:
    # The noise has the action space's whole shape ((n_agents, act_dim) for stacked envs), unlike rl-zoo's
    # `noise_type` handling, which assumes a flat action space.
    shape = env.action_space.shape
    noise_classes = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
    if noise_type.strip() not in noise_classes:
        raise ValueError(f"Unknown noise_type {noise_type!r}; choose one of {sorted(noise_classes)}.")
    return noise_classes[noise_type.strip()](mean=np.zeros(shape), sigma=float(noise_std) * np.ones(shape))


def model_kwargs(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> dict[str, Any]:
    """
    Constructor keyword arguments from resolved hyperparameters: schedules, ``dict(...)`` strings, action
    noise and the variant's fixed settings; the zoo keys are dropped.
    """
    spec = get_algo(algo)
    kwargs = {key: value for key, value in hyperparams.items() if key not in ZOO_KEYS}
    for key in SCHEDULE_KEYS:
        if kwargs.get(key) is not None:
            try:
                kwargs[key] = ExperimentManager._preprocess_schedules({"learning_rate": kwargs[key]})["learning_rate"]
            except ValueError as error:
                raise ValueError(f"Invalid {key} {kwargs[key]!r}: use a number or 'lin_<initial value>'.") from error
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if key in kwargs:
            # A copy: SB3 algorithms add entries to their policy_kwargs, which must not reach config.yml.
            kwargs[key] = copy.deepcopy(parse_kwargs(key, kwargs[key]))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if isinstance(kwargs.get("policy"), str) and "." in kwargs["policy"]:
        kwargs["policy"] = get_class_by_name(kwargs["policy"])
    noise = (hyperparams["noise_type"], hyperparams.get("noise_std", 0.1)) if "noise_type" in hyperparams else None
    noise = noise or spec.default_noise
    if noise is not None and noise[0]:
        kwargs["action_noise"] = _action_noise(noise[0], noise[1], env)
    kwargs.update(spec.fixed_kwargs)
    return kwargs


def create_model(
    algo: str,
    env: VecEnv,
    hyperparams: dict[str, Any],
    seed: int | None = None,
    device: str = "auto",
    tensorboard_log: str | None = None,
    verbose: int = 1,
) -> BaseAlgorithm:
    """
    Build a model from resolved hyperparameters (see :func:`resolve_hyperparams`).

    :param algo: the algorithm
    :param env: the VecEnv (from :func:`registry.make_vec_env_for`)
    :param hyperparams: the resolved hyperparameters, YAML form
    :param seed: the model's seed
    :param device: the torch device
    :param tensorboard_log: the TensorBoard folder (``None``: none)
    :param verbose: verbosity
    :return: the model
    """
    spec = get_algo(algo)
    kwargs = model_kwargs(algo, hyperparams, env)
    try:
        return spec.cls(env=env, seed=seed, device=device, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs)
    except TypeError as error:
        name = spec.cls.__name__
        raise ValueError(f"Cannot build {name} from the hyperparameters (check policy_kwargs): {error}") from None

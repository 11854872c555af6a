"""Export the decentralized actors of a (PE-)MADDPG model as standalone ONNX policies.

Under centralized training and decentralized execution only the actors fly: :func:`export_onnx` writes
them, with the action scaling to each agent's bounds (and a saved ``VecNormalize``'s observation
normalization) baked in, as an ONNX graph that :class:`sb3_pemaddpg.deploy.onnx_policy.OnnxPolicy` (numpy and
onnxruntime only) or any ONNX runtime runs without torch. Needs the ``[deploy]`` extra
(``pip install "sb3-pemaddpg[deploy]"``: onnx, onnxscript, onnxruntime).
"""

from __future__ import annotations

import contextlib
import json
import logging
import pathlib
import pickle
import warnings
from collections.abc import Iterator
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

import sb3_pemaddpg
from sb3_pemaddpg.common.policy_files import LoadedPolicy
from sb3_pemaddpg.deploy.onnx_policy import INPUT_NAME, METADATA_KEY, OUTPUT_NAME, deploy_extra_error
from sb3_pemaddpg.pemaddpg.pemaddpg import PEMADDPG
from sb3_pemaddpg.pemaddpg.policies import EnsembleLinear, MultiAgentActor

#: The ONNX opset of the exported graphs (ONNX Runtime >= 1.14 runs it).
OPSET_VERSION = 18
#: The version of the metadata layout (``METADATA_KEY``) that
#: :class:`~sb3_pemaddpg.deploy.onnx_policy.OnnxPolicy` reads.
METADATA_FORMAT = 1


class _ExportedActor(nn.Module):
    """
    A copy of the actors' layers for export, with observation normalization, padding and action scaling.

    ``agent=None``: every agent's actor (the batched ensemble), observations ``(batch, n_agents, obs_dim)``
    -> actions ``(batch, n_agents, act_dim)``. One agent (``member`` given): that actor alone, its own
    observation ``(batch, own_obs_dim)`` (zero-padded to ``obs_dim`` as SuperSuit pads it) -> its own action
    ``(batch, own_act_dim)``.

    :param actor: the model's actors
    :param low: the action lower bounds, ``(n_agents, act_dim)`` (joint) or ``(own_act_dim,)`` (one agent)
    :param high: the action upper bounds, same shape
    :param obs_mean: ``VecNormalize``'s observation mean, shape of the stacked (joint) or padded (one agent)
        observation, or ``None`` without normalization
    :param obs_std: ``sqrt(var + epsilon)`` of ``VecNormalize``, same shape
    :param clip_obs: ``VecNormalize``'s observation clip
    :param member: one agent's ensemble member (``None``: all agents)
    :param own_obs_dim: that agent's own observation width (``< obs_dim`` when padded)
    :param own_act_dim: that agent's own action width
    """

    low: th.Tensor
    high: th.Tensor
    obs_mean: th.Tensor
    obs_std: th.Tensor

    def __init__(
        self,
        actor: MultiAgentActor,
        low: np.ndarray,
        high: np.ndarray,
        obs_mean: np.ndarray | None = None,
        obs_std: np.ndarray | None = None,
        clip_obs: float = 10.0,
        member: int | None = None,
        own_obs_dim: int | None = None,
        own_act_dim: int | None = None,
    ):
        super().__init__()
        self.member, self.joint = member, member is None
        self.normalize, self.clip_obs = obs_mean is not None, float(clip_obs)
        self.pad_obs = 0
        self.own_act_dim = own_act_dim
        ensemble = actor.mu
        if not self.joint:
            assert own_obs_dim is not None  # given with `member`
            self.pad_obs = cast(EnsembleLinear, ensemble[0]).in_features - int(own_obs_dim)
        # The pre-Tanh layers (MultiAgentActor.pre_activation), then Tanh as MultiAgentActor.forward applies it.
        self.steps: list[tuple[str, int]] = []
        activations = nn.ModuleList()
        for layer in list(ensemble)[: ensemble.n_linear_modules]:
            if isinstance(layer, EnsembleLinear):
                weight, bias = layer.weight.detach().cpu().float(), layer.bias.detach().cpu().float()
                if not self.joint:  # one member, or the one shared by all agents
                    index = member if layer.n_members > 1 else 0
                    weight, bias = weight[index], bias[index]
                n = sum(kind == "linear" for kind, _ in self.steps)
                self.register_buffer(f"weight_{n}", weight.clone().contiguous())
                self.register_buffer(f"bias_{n}", bias.clone().contiguous())
                self.steps.append(("linear", n))
            elif next(layer.parameters(), None) is None:
                activations.append(layer)
                self.steps.append(("activation", len(activations) - 1))
            else:
                raise TypeError(f"Cannot export the actor layer {layer!r}: only EnsembleLinear and activations are.")
        self.activations = activations
        self.register_buffer("low", th.as_tensor(low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(high, dtype=th.float32))
        if self.normalize:
            self.register_buffer("obs_mean", th.as_tensor(obs_mean, dtype=th.float32))
            self.register_buffer("obs_std", th.as_tensor(obs_std, dtype=th.float32))

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """
        :param obs: ``(batch, n_agents, obs_dim)`` (joint) or ``(batch, own_obs_dim)`` (one agent)
        :return: actions in the agents' bounds, ``(batch, n_agents, act_dim)`` or ``(batch, own_act_dim)``
        """
        if self.pad_obs:
            obs = nn.functional.pad(obs, (0, self.pad_obs))
        if self.normalize:
            obs = th.clamp((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
        x = obs.transpose(0, 1) if self.joint else obs  # ensembles take (n_members, batch, dim)
        for kind, index in self.steps:
            if kind == "linear":
                x = th.matmul(x, getattr(self, f"weight_{index}")) + getattr(self, f"bias_{index}")
            else:
                x = self.activations[index](x)
        actions = th.tanh(x.transpose(0, 1) if self.joint else x)
        if not self.joint:
            actions = actions[:, : self.own_act_dim]
        # SB3's BasePolicy.unscale_action, as model.predict applies it; the clamp keeps the last bit of the
        # runtime's rounding (its fused form of this line) inside the bounds, as torch's Tanh stays inside [-1, 1].
        return th.clamp(self.low + 0.5 * (actions + 1.0) * (self.high - self.low), self.low, self.high)


def _space_json(low: np.ndarray, high: np.ndarray) -> dict[str, Any]:
    """A Box's shape and bounds as standard JSON: infinite bounds as the strings ``"inf"`` / ``"-inf"``."""

    def bounds(values: Any) -> Any:
        if isinstance(values, list):
            return [bounds(value) for value in values]
        return values if np.isfinite(values) else ("inf" if values > 0 else "-inf")

    return {"shape": list(low.shape), "low": bounds(low.tolist()), "high": bounds(high.tolist())}


def _observation_normalization(
    model: PEMADDPG, vec_normalize: VecNormalize | str | pathlib.Path | None
) -> VecNormalize | None:
    """The ``VecNormalize`` whose observation statistics the graph bakes in, checked, or ``None``."""
    if vec_normalize is None:
        vec_normalize = model.get_vec_normalize_env()
    elif isinstance(vec_normalize, (str, pathlib.Path)):
        with open(vec_normalize, "rb") as file:  # SB3's VecNormalize.save format (a pickle: trusted files only)
            vec_normalize = pickle.load(file)
    if vec_normalize is None:
        return None
    if not isinstance(vec_normalize, VecNormalize):
        raise TypeError(
            f"vec_normalize must be a VecNormalize (or the path of one saved with VecNormalize.save), "
            f"got {type(vec_normalize).__name__}."
        )
    if not vec_normalize.norm_obs:
        return None
    if isinstance(vec_normalize.obs_rms, dict):
        raise ValueError("The VecNormalize normalizes dict observations; the actors take stacked Box observations.")
    shape = tuple(vec_normalize.obs_rms.mean.shape)
    if shape != tuple(model.observation_space.shape):
        raise ValueError(
            f"The VecNormalize's observation statistics have shape {shape}, the model's observations "
            f"{model.observation_space.shape}: it normalized another env. Pass the VecNormalize saved with this model."
        )
    return vec_normalize


def _normalization_arrays(
    model: PEMADDPG | LoadedPolicy, vec_normalize: VecNormalize | str | pathlib.Path | None
) -> tuple[np.ndarray | None, np.ndarray | None, float]:
    """The observation mean, standard deviation and clip the graph bakes in (``None, None, 0.0``: none)."""
    if isinstance(model, LoadedPolicy):
        if vec_normalize is not None:
            raise ValueError(
                "A policy file carries its own observation normalization (its record): pass no vec_normalize."
            )
        return model.normalization_arrays()
    normalizer = _observation_normalization(model, vec_normalize)
    if normalizer is None:
        return None, None, 0.0
    assert not isinstance(normalizer.obs_rms, dict)  # refused by `_observation_normalization`
    return (
        normalizer.obs_rms.mean,
        np.sqrt(normalizer.obs_rms.var + normalizer.epsilon),
        float(normalizer.clip_obs),
    )


def export_onnx(
    model: PEMADDPG | LoadedPolicy,
    path: str | pathlib.Path,
    agent: str | None = None,
    vec_normalize: VecNormalize | str | pathlib.Path | None = None,
    metadata: dict[str, Any] | None = None,
) -> pathlib.Path:
    """
    Write a PE-MADDPG or MADDPG model's actors as a standalone ONNX graph (opset :data:`OPSET_VERSION`).

    - ``agent=None``: one graph with every agent's actor, input ``"observations"`` of shape
      ``(batch, n_agents, obs_dim)`` (stacked in ``model.agent_ids`` order, padded widths for a
      ``pad_spaces=True`` model), output ``"actions"`` ``(batch, n_agents, act_dim)`` in each agent's
      bounds: what ``model.predict(obs, deterministic=True)`` returns. For simulation and evaluation.
    - ``agent="<id>"``: that agent's actor alone, ``(batch, own_obs_dim) -> (batch, own_act_dim)`` in the
      agent's own (unpadded) spaces, the padding done inside the graph: the file that goes onto that UAV.

    The batch axis is dynamic. The observations are the env's raw ones: a ``VecNormalize``'s observation
    normalization (``vec_normalize``, or the model's own env when it has one) is baked in. The metadata
    entry ``"sb3_pemaddpg"`` (JSON) records the agent ids, the spaces, the agents' own sizes, the
    normalization and the package version; :class:`~sb3_pemaddpg.deploy.onnx_policy.OnnxPolicy` reads it.

    :param model: a trained ``PEMADDPG`` or ``MADDPG`` model, or one's policy file
        (:func:`~sb3_pemaddpg.common.policy_files.load_policy_file`: its actors and its recorded normalization)
    :param path: the ``.onnx`` file to write (``.onnx`` added when missing)
    :param agent: an agent id of ``model.agent_ids`` (``None``: all agents in one graph)
    :param vec_normalize: the ``VecNormalize`` the model was trained with (or the path of its saved
        statistics) when the model has no env attached; ``None``: the model's own, if any
    :param metadata: more JSON-serializable entries recorded under ``"extra"`` (e.g. the run it came from)
    :return: the file written
    :raises TypeError: for a model that is not PE-MADDPG or MADDPG (MAPPO, the DDPG baseline)
    :raises ValueError: for an unknown agent, or a ``VecNormalize`` of other observations
    :raises ImportError: when the ``[deploy]`` extra (onnx, onnxscript) is not installed
    """
    actor = getattr(model, "actor", None)
    if not isinstance(actor, MultiAgentActor):  # MAPPO's and DDPG's models, or policy files of theirs
        what = (
            f"a policy file of {model.record['algorithm']}" if isinstance(model, LoadedPolicy) else type(model).__name__
        )
        raise TypeError(
            f"export_onnx exports the decentralized actors of PEMADDPG and MADDPG models, got {what} (MAPPO's and "
            "the DDPG baseline's shared policies are not supported; PEMADDPG's and MADDPG's policy files are)."
        )
    obs_box, act_box = model.observation_space, model.action_space
    assert isinstance(obs_box, spaces.Box) and isinstance(act_box, spaces.Box) and model.agent_ids is not None
    if agent is not None and agent not in model.agent_ids:
        raise ValueError(f"Unknown agent {agent!r}; the model's agents are {model.agent_ids}.")
    try:
        import onnx
        import onnxscript  # noqa: F401 (torch's ONNX exporter needs it)
    except ImportError as error:
        raise deploy_extra_error("Exporting to ONNX", error) from error
    mean, std, clip_obs = _normalization_arrays(model, vec_normalize)
    path = pathlib.Path(path)
    path = path if path.suffix == ".onnx" else path.with_name(path.name + ".onnx")

    n_agents, obs_dim = obs_box.shape
    act_dim = act_box.shape[1]
    low, high = act_box.low, act_box.high
    obs_low, obs_high = obs_box.low, obs_box.high
    obs_sizes = {a: int(model.agent_observation_sizes.get(a, obs_dim)) for a in model.agent_ids}
    act_sizes = {a: int(model.agent_action_sizes.get(a, act_dim)) for a in model.agent_ids}
    if agent is None:
        module = _ExportedActor(actor, low, high, mean, std, clip_obs)
        example = th.zeros(2, n_agents, obs_dim)
        obs_space, act_space = _space_json(obs_low, obs_high), _space_json(low, high)
    else:
        i, own_obs, own_act = model.agent_ids.index(agent), obs_sizes[agent], act_sizes[agent]
        module = _ExportedActor(
            actor,
            low[i, :own_act],
            high[i, :own_act],
            None if mean is None else mean[i],
            None if std is None else std[i],
            clip_obs,
            i,
            own_obs,
            own_act,
        )
        example = th.zeros(2, own_obs)
        obs_space = _space_json(obs_low[i, :own_obs], obs_high[i, :own_obs])
        act_space = _space_json(low[i, :own_act], high[i, :own_act])
    info = {
        "format": METADATA_FORMAT,
        "kind": "joint" if agent is None else "agent",
        "agent": agent,
        "agent_ids": list(model.agent_ids),
        "observation_space": obs_space,
        "action_space": act_space,
        "stacked_observation_shape": [n_agents, obs_dim],
        "stacked_action_shape": [n_agents, act_dim],
        "agent_observation_sizes": obs_sizes,
        "agent_action_sizes": act_sizes,
        "padded": any(size != obs_dim for size in obs_sizes.values()) or any(s != act_dim for s in act_sizes.values()),
        "observation_normalization": None if mean is None else "VecNormalize (baked in)",
        "algorithm": model.record["algorithm"] if isinstance(model, LoadedPolicy) else type(model).__name__,
        "policy": type(model.policy).__name__,
        "num_timesteps": int(model.num_timesteps),
        "package_version": sb3_pemaddpg.__version__,
        "torch_version": th.__version__,
        "extra": dict(metadata or {}),
    }
    module.eval()
    with warnings.catch_warnings(), _quiet_exporter_logs():
        for category in (FutureWarning, DeprecationWarning, UserWarning):  # the exporter's notes on torch internals
            warnings.simplefilter("ignore", category)
        program = th.onnx.export(
            module,
            (example,),
            None,
            dynamo=True,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_shapes=({0: th.export.Dim("batch")},),
            opset_version=OPSET_VERSION,
            external_data=False,
            verbose=False,
        )
    assert program is not None  # `dynamo=True` always returns an ONNXProgram
    proto = _strip_exporter_annotations(program.model_proto)
    proto.doc_string = f"sb3-pemaddpg {info['algorithm']} actor of {agent or 'every agent'} ({model.agent_ids})"
    onnx.helper.set_model_props(
        proto,
        {
            METADATA_KEY: json.dumps(info, allow_nan=False),
            "agent_ids": json.dumps(list(model.agent_ids)),
            "agent": agent or "",
            "sb3_pemaddpg_version": sb3_pemaddpg.__version__,
        },
    )
    onnx.checker.check_model(proto, full_check=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(proto, path)
    return path


def _strip_exporter_annotations(proto: Any) -> Any:
    """
    Drop the exporter's per-node annotations (torch stack traces with this machine's paths, FX node names):
    they were half of a small actor's file and tell the runtime nothing.

    :param proto: the exported ``onnx.ModelProto`` (changed in place)
    :return: ``proto``
    """
    graph = proto.graph
    for items in (graph.node, graph.initializer, graph.value_info, graph.input, graph.output):
        for item in items:
            del item.metadata_props[:]
    del graph.metadata_props[:]
    return proto


@contextlib.contextmanager
def _quiet_exporter_logs() -> Iterator[None]:
    """Silence torch's ONNX exporter's log lines for the export (e.g. its notes on torchvision's missing ops)."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)

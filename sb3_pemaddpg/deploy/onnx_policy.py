"""Run an exported actor (:func:`sb3_pemaddpg.export_onnx`) on ONNX Runtime, without torch.

This module imports only numpy and onnxruntime (and the standard library), so that a flight computer
needs neither torch nor Stable-Baselines3. ``OnnxPolicy(path).predict(obs)`` takes the same dict or
stacked observations as ``model.predict`` and returns the same actions.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any, cast

import numpy as np

#: The graphs' input and output names.
INPUT_NAME, OUTPUT_NAME = "observations", "actions"
#: The ONNX metadata entry (JSON) that describes an exported policy.
METADATA_KEY = "sb3_pemaddpg"
#: The layouts of that entry this runtime reads.
SUPPORTED_FORMATS = (1,)


def deploy_extra_error(what: str, error: ImportError) -> ImportError:
    """The error to raise when a package of the ``[deploy]`` extra is missing, naming the extra."""
    return ImportError(
        f"{what} needs the [deploy] extra, which is not installed ({error}): "
        'pip install "sb3-pemaddpg[deploy]" (onnx, onnxscript, onnxruntime).'
    )


class OnnxPolicy:
    """
    An exported actor file on ONNX Runtime, with ``model.predict``'s interface.

    A joint file (``export_onnx(model, path)``) takes stacked observations ``(n_agents, obs_dim)`` or
    ``(n_envs, n_agents, obs_dim)``, or a dict agent -> ``(obs_dim,)`` / ``(n_envs, obs_dim)``; each agent's
    observation of a padded model (``pad_spaces=True``) is zero-padded to the stacked width, and the dict
    form returns each agent's action without the padding, as ``model.predict`` does. An agent's file
    (``export_onnx(model, path, agent="leader")``) takes that agent's observation ``(obs_dim,)`` or
    ``(batch, obs_dim)`` (or a dict holding it under the agent's id) and returns its action.

    :param path: the ``.onnx`` file written by :func:`sb3_pemaddpg.export_onnx`
    :param intra_op_num_threads: ONNX Runtime's threads per call (1: the fastest for these small networks
        on a busy machine; ``None``: ONNX Runtime's default, one per core)
    :param providers: ONNX Runtime's execution providers (``None``: the CPU)
    """

    def __init__(
        self, path: str | pathlib.Path, intra_op_num_threads: int | None = 1, providers: list[str] | None = None
    ):
        try:
            import onnxruntime as ort
        except ImportError as error:
            raise deploy_extra_error("OnnxPolicy", error) from error
        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"No ONNX file at {self.path} (write one with sb3_pemaddpg.export_onnx).")
        options = ort.SessionOptions()
        if intra_op_num_threads is not None:
            options.intra_op_num_threads = intra_op_num_threads
            options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(self.path), options, providers=providers or ["CPUExecutionProvider"])
        custom = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in custom:
            raise ValueError(f"{self.path} was not written by sb3_pemaddpg.export_onnx (no {METADATA_KEY!r} metadata).")
        #: The exporter's description: kind, agent ids, spaces, sizes, normalization, versions, ``extra``.
        self.metadata: dict[str, Any] = json.loads(custom[METADATA_KEY])
        if self.metadata.get("format") not in SUPPORTED_FORMATS:
            raise ValueError(
                f"{self.path} has metadata format {self.metadata.get('format')}; this runtime reads "
                f"{SUPPORTED_FORMATS}. Upgrade sb3-pemaddpg."
            )
        self.agent: str | None = self.metadata["agent"]
        self.agent_ids: list[str] = list(self.metadata["agent_ids"])
        self.agent_observation_sizes: dict[str, int] = dict(self.metadata["agent_observation_sizes"])
        self.agent_action_sizes: dict[str, int] = dict(self.metadata["agent_action_sizes"])
        #: The shape of one observation the graph takes: ``(n_agents, obs_dim)`` or the agent's ``(obs_dim,)``.
        self.observation_shape: tuple[int, ...] = tuple(self.metadata["observation_space"]["shape"])
        #: The action bounds, ``(n_agents, act_dim)`` or the agent's ``(act_dim,)``.
        self.action_low = np.asarray(self.metadata["action_space"]["low"], dtype=np.float32)
        self.action_high = np.asarray(self.metadata["action_space"]["high"], dtype=np.float32)

    @property
    def is_joint(self) -> bool:
        """Whether the file holds every agent's actor (else one agent's, :attr:`agent`)."""
        return self.agent is None

    def __repr__(self) -> str:
        who = "all agents" if self.is_joint else f"agent {self.agent!r}"
        return f"OnnxPolicy({str(self.path)!r}, {who}, observation {self.observation_shape})"

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray | dict[str, np.ndarray], None]:
        """
        The actions for ``observation``, in the agents' bounds (SB3's ``predict`` signature).

        :param observation: a joint file: stacked ``(n_agents, obs_dim)`` / ``(n_envs, n_agents, obs_dim)``
            or a dict agent -> ``(obs_dim,)`` / ``(n_envs, obs_dim)``; an agent's file: ``(obs_dim,)`` /
            ``(batch, obs_dim)`` or a dict holding it under the agent's id
        :param state: unused (no recurrence)
        :param episode_start: unused
        :param deterministic: unused: the actors are deterministic
        :return: the actions, of the same form as ``observation`` (float32), and ``None``
        """
        if isinstance(observation, dict):
            if self.is_joint:
                return self._predict_joint_dict(observation), None
            return self._predict_agent_dict(observation), None
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.shape == self.observation_shape
        if not single and obs.shape[1:] != self.observation_shape:
            who = "stacked (n_agents, obs_dim) observations" if self.is_joint else f"agent {self.agent!r}'s observation"
            raise ValueError(
                f"Observation of shape {obs.shape}; this policy takes {who} of shape {self.observation_shape} "
                f"or a batch (n, {', '.join(map(str, self.observation_shape))})."
            )
        actions = self._run(obs[None] if single else obs)
        return (actions[0] if single else actions), None

    def _run(self, obs: np.ndarray) -> np.ndarray:
        return self.session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(obs, dtype=np.float32)})[0]

    def _predict_joint_dict(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if set(observation) != set(self.agent_ids):
            raise ValueError(
                f"The observation dict has agents {sorted(observation)}, the policy was exported for {self.agent_ids}."
            )
        width = self.observation_shape[-1]
        stacked = np.stack([self._padded(agent, observation[agent], width) for agent in self.agent_ids], axis=-2)
        single = stacked.ndim == 2
        actions = self._run(stacked[None] if single else stacked)
        actions = actions[0] if single else actions
        return {agent: actions[..., i, : self.agent_action_sizes[agent]] for i, agent in enumerate(self.agent_ids)}

    def _padded(self, agent: str, observation: np.ndarray, width: int) -> np.ndarray:
        """One agent's observation ``(..., own_dim)`` zero-padded to the stacked ``width``, as SuperSuit pads it."""
        obs = np.asarray(observation, dtype=np.float32)
        own = self.agent_observation_sizes[agent]
        if obs.ndim not in (1, 2) or obs.shape[-1] not in (own, width):
            raise ValueError(f"Agent {agent!r}'s observation has shape {obs.shape}; the policy expects (..., {own}).")
        if obs.shape[-1] == width:
            return obs
        return np.pad(obs, [(0, 0)] * (obs.ndim - 1) + [(0, width - own)])

    def _predict_agent_dict(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.agent not in observation:
            raise ValueError(
                f"The observation dict has agents {sorted(observation)}; this file is agent {self.agent!r}'s actor."
            )
        actions, _ = self.predict(observation[self.agent])
        return {self.agent: cast(np.ndarray, actions)}  # an array observation: array actions

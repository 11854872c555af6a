"""ONNX export of the decentralized actors (sb3_pemaddpg.export_onnx), the torch-free runtime (OnnxPolicy),
zoo/export.py and zoo/evaluate.py --onnx."""

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.vec_env import VecNormalize

import sb3_pemaddpg
from pemaddpg_zoo import commandline, evaluate, export, export_policy, runs
from sb3_pemaddpg import MADDPG, PEMADDPG, OnnxPolicy, ParallelEnvToGymEnv, export_onnx, make_stacked_vec_env
from sb3_pemaddpg.common.policy_files import load_policy_file, save_policy_file
from sb3_pemaddpg.common.probe_envs import TargetActionProbe
from sb3_pemaddpg.mappo import MAPPO
from urban_uav import urban_inspection_v1, urban_inspection_v2

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(buffer_size=100, seed=0, policy_kwargs=dict(net_arch=[16, 16]))
URBAN_KWARGS = {"max_steps": 30}


def urban_env():
    return urban_inspection_v1.parallel_env(**URBAN_KWARGS)


def spread_actors(model, std: float = 0.4) -> None:
    """Redraw the actors' weights (seeded) so that their actions cover the bounds, saturation included: an
    untrained actor's actions all sit near the middle, where a wrong scaling or tanh could go unseen."""
    generator = th.Generator().manual_seed(1)
    with th.no_grad():
        for parameter in model.actor.parameters():
            parameter.copy_(th.randn(parameter.shape, generator=generator) * std)


def random_observations(model, n: int = 1000, seed: int = 0) -> np.ndarray:
    """``n`` stacked observations uniform in the model's observation bounds (clipped to [-3, 3])."""
    low, high = np.clip(model.observation_space.low, -3, 3), np.clip(model.observation_space.high, -3, 3)
    return np.random.default_rng(seed).uniform(low, high, (n, *low.shape)).astype(np.float32)


def assert_actions_close(actual, expected, low, high):
    """The issue's tolerance: atol 1e-5 + rtol 1e-5 x (high - low), per action component."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape and actual.dtype == np.float32
    error = np.abs(actual - expected)
    bound = 1e-5 + 1e-5 * (np.asarray(high) - np.asarray(low))
    assert np.all(error <= bound), f"max error {error.max():.3g} over tolerance {np.min(bound):.3g}"


@pytest.fixture(scope="module")
def urban_attention(tmp_path_factory):
    """PE-MADDPG (attention critic) on task v1, its joint file and follower_1's file."""
    model = PEMADDPG(urban_env(), **TINY)
    spread_actors(model)
    folder = tmp_path_factory.mktemp("urban")
    return model, export_onnx(model, folder / "joint.onnx"), export_onnx(model, folder / "follower_1", "follower_1")


@pytest.fixture(scope="module")
def mpe2_mlp(tmp_path_factory):
    """MADDPG (MLP critic) on mpe2's simple_spread, whose continuous actions lie in [0, 1]."""
    from mpe2 import simple_spread_v4

    model = MADDPG(simple_spread_v4.parallel_env(N=3, continuous_actions=True, max_cycles=25), **TINY)
    spread_actors(model)
    folder = tmp_path_factory.mktemp("mpe2")
    return model, export_onnx(model, folder / "joint.onnx"), export_onnx(model, folder / "agent_2.onnx", "agent_2")


@pytest.mark.slow
@pytest.mark.parametrize("case", ["urban_attention", "mpe2_mlp"])
def test_exported_actions_equal_the_torch_models(case, request):
    model, joint_path, agent_path = request.getfixturevalue(case)
    low, high = model.action_space.low, model.action_space.high
    obs = random_observations(model)
    expected, _ = model.predict(obs, deterministic=True)
    assert expected.std() > 0.3 * (high - low).mean() / 2  # the actions spread over the bounds
    joint = OnnxPolicy(joint_path)
    assert_actions_close(joint.predict(obs)[0], expected, low, high)
    assert_actions_close(joint.predict(obs[7])[0], expected[7], low[0], high[0])  # one unbatched observation
    agents = model.agent_ids
    as_dict = {agent: obs[:5, i] for i, agent in enumerate(agents)}
    expected_dict, _ = model.predict(as_dict, deterministic=True)
    actual_dict, _ = joint.predict(as_dict)
    assert set(actual_dict) == set(agents)
    for i, agent in enumerate(agents):
        assert_actions_close(actual_dict[agent], expected_dict[agent], low[i], high[i])
    # The agent's own file: its observation alone in, its action out.
    alone = OnnxPolicy(agent_path)
    i = agents.index(alone.agent)
    assert alone.agent == agents[-1] and alone.observation_shape == (model.observation_space.shape[1],)
    assert_actions_close(alone.predict(obs[:, i])[0], expected[:, i], low[i], high[i])
    assert_actions_close(alone.predict(obs[3, i])[0], expected[3, i], low[i], high[i])
    assert_actions_close(alone.predict({alone.agent: obs[3, i]})[0][alone.agent], expected[3, i], low[i], high[i])


@pytest.mark.slow
def test_mpe2_bounds_are_baked_into_the_files(mpe2_mlp):
    model, joint_path, agent_path = mpe2_mlp
    actions, _ = OnnxPolicy(joint_path).predict(random_observations(model))
    assert actions.min() >= 0.0 and actions.max() <= 1.0 and actions.min() < 0.1 and actions.max() > 0.9
    assert OnnxPolicy(agent_path).metadata["action_space"]["low"] == [0.0] * 5
    # mpe2's unbounded observations: standard JSON (no Infinity), the bounds as strings.
    props = {p.key: p.value for p in onnx.load(agent_path).metadata_props}

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    info = json.loads(props["sb3_pemaddpg"], parse_constant=refuse)
    assert set(info["observation_space"]["low"]) == {"-inf"} and set(info["observation_space"]["high"]) == {"inf"}


@pytest.mark.slow
def test_the_files_are_valid_onnx_with_a_dynamic_batch_and_metadata(urban_attention):
    model, joint_path, agent_path = urban_attention
    for path, kind, shape in ((joint_path, "joint", [3, 105]), (agent_path, "agent", [105])):
        proto = onnx.load(path)
        onnx.checker.check_model(proto, full_check=True)
        assert max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")) >= 18
        (graph_input,), (graph_output,) = proto.graph.input, proto.graph.output
        assert (graph_input.name, graph_output.name) == ("observations", "actions")
        dims = graph_input.type.tensor_type.shape.dim
        assert dims[0].dim_param and not dims[0].dim_value and [d.dim_value for d in dims[1:]] == shape
        assert graph_output.type.tensor_type.shape.dim[0].dim_param == dims[0].dim_param
        props = {p.key: p.value for p in proto.metadata_props}
        assert json.loads(props["agent_ids"]) == ["leader", "follower_0", "follower_1"]
        assert props["sb3_pemaddpg_version"] == sb3_pemaddpg.__version__
        info = json.loads(props["sb3_pemaddpg"])
        assert info["kind"] == kind and info["observation_space"]["shape"] == shape
        assert info["algorithm"] == "PEMADDPG" and info["policy"] == "AttentionPolicy"
        assert info["package_version"] == sb3_pemaddpg.__version__ and info["observation_normalization"] is None
        # Any batch size, straight on ONNX Runtime.
        session = ort.InferenceSession(str(path))
        for batch in (1, 13):
            out = session.run(None, {"observations": np.zeros((batch, *shape), np.float32)})[0]
            assert out.shape[0] == batch
    assert json.loads(dict((p.key, p.value) for p in onnx.load(agent_path).metadata_props)["sb3_pemaddpg"])[
        "action_space"
    ]["shape"] == [3]
    # One agent's file holds that agent's weights only.
    assert os.path.getsize(agent_path) < 0.5 * os.path.getsize(joint_path)


class MismatchedSpacesProbe(TargetActionProbe):
    """agent_0 observes 3 values and acts with 1, agent_1 observes 4 and acts with 2 (pad_spaces=True pads)."""

    def observation_space(self, agent):
        return spaces.Box(-1, 1, (3 if agent == "agent_0" else 4,), np.float32)

    def action_space(self, agent):
        return spaces.Box(-2, 2, (1 if agent == "agent_0" else 2,), np.float32)

    def _new_observations(self):
        return self._rng.uniform(-1, 1, (2, 4)).astype(np.float32)

    def _observations(self):
        return {a: self._obs[i, : self.observation_space(a).shape[0]] for i, a in enumerate(self.possible_agents)}

    def rewards(self, actions):
        return np.zeros(2), False


# In the fast tier: it kills the mutant that bakes agent 0's normalization into another agent's file.
def test_padded_shared_actor_with_observation_normalization_baked_in(tmp_path):
    env = VecNormalize(make_stacked_vec_env(MismatchedSpacesProbe, pad_spaces=True), norm_reward=False)
    rng = np.random.default_rng(0)
    # Small variances put some normalized observations beyond the clip (5, not SB3's default 10).
    env.obs_rms.mean, env.obs_rms.var = rng.normal(0, 0.5, (2, 4)), rng.choice([1e-3, 0.1, 2.0], (2, 4))
    env.clip_obs = 5.0
    model = MADDPG(env, buffer_size=100, seed=0, policy_kwargs=dict(net_arch=[16], share_actor_parameters=True))
    spread_actors(model, std=1.0)
    joint = OnnxPolicy(export_onnx(model, tmp_path / "joint.onnx"))  # the model's own VecNormalize
    env.save(tmp_path / "vecnormalize.pkl")
    alone = OnnxPolicy(export_onnx(model, tmp_path / "agent_0.onnx", "agent_0", tmp_path / "vecnormalize.pkl"))
    assert joint.metadata["padded"] and joint.metadata["observation_normalization"]
    raw = random_observations(model)
    raw[:, 0, 3] = 0.0  # agent_0's padding, as SuperSuit pads it
    low, high = model.action_space.low, model.action_space.high
    normalized = env.normalize_obs(raw)
    assert np.mean(np.abs(normalized) == 5.0) > 0.1  # the clip matters
    expected, _ = model.predict(normalized, deterministic=True)  # the model sees normalized obs
    assert_actions_close(joint.predict(raw)[0], expected, low, high)
    # Dicts of the agents' own observations: padded by the runtime, actions unpadded.
    actions, _ = joint.predict({"agent_0": raw[:, 0, :3], "agent_1": raw[:, 1]})
    assert actions["agent_0"].shape == (1000, 1) and actions["agent_1"].shape == (1000, 2)
    assert_actions_close(actions["agent_0"], expected[:, 0, :1], low[0, :1], high[0, :1])
    assert_actions_close(actions["agent_1"], expected[:, 1], low[1], high[1])
    # agent_0's own file: 3 observations in (padded in the graph), 1 action out.
    assert alone.observation_shape == (3,) and alone.action_low.shape == (1,)
    assert_actions_close(alone.predict(raw[:, 0, :3])[0], expected[:, 0, :1], low[0, :1], high[0, :1])
    # agent_1's own file bakes in agent_1's normalization, not agent 0's.
    other = OnnxPolicy(export_onnx(model, tmp_path / "agent_1.onnx", "agent_1", tmp_path / "vecnormalize.pkl"))
    assert_actions_close(other.predict(raw[:, 1])[0], expected[:, 1], low[1], high[1])
    with pytest.raises(ValueError, match="another env"):
        export_onnx(model, tmp_path / "x.onnx", vec_normalize=VecNormalize(make_stacked_vec_env(TargetActionProbe)))
    # The model's policy file: its actors and its recorded normalization give the same graph's actions.
    loaded = load_policy_file(save_policy_file(model, tmp_path / "p.policy.zip", {"env": "probe", "commit": "x"}))
    from_file = OnnxPolicy(export_onnx(loaded, tmp_path / "from_file.onnx"))
    assert from_file.metadata["algorithm"] == "MADDPG" and from_file.metadata["observation_normalization"]
    assert_actions_close(from_file.predict(raw)[0], expected, low, high)
    with pytest.raises(ValueError, match="carries its own observation normalization"):
        export_onnx(loaded, tmp_path / "x.onnx", vec_normalize=tmp_path / "vecnormalize.pkl")


def test_seeded_urban_episodes_replayed_through_the_files(urban_attention):
    model, joint_path, agent_path = urban_attention
    stacked_env = ParallelEnvToGymEnv(urban_env())
    observations, actions = [], []
    for seed in runs.EVAL_SEEDS[:5]:
        obs, _ = stacked_env.reset(seed=seed)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            observations.append(obs)
            actions.append(action)
            obs, _, terminated, truncated, _ = stacked_env.step(action)
            done = terminated or truncated
    observations, actions = np.stack(observations), np.stack(actions)
    assert len(observations) > 5 * 5
    low, high = model.action_space.low, model.action_space.high
    assert_actions_close(OnnxPolicy(joint_path).predict(observations)[0], actions, low, high)
    replayed = np.stack([OnnxPolicy(agent_path).predict(obs[2])[0] for obs in observations])
    assert_actions_close(replayed, actions[:, 2], low[2], high[2])


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.mark.slow
def test_the_runtime_runs_with_torch_unimportable(urban_attention):
    model, joint_path, agent_path = urban_attention
    obs = random_observations(model, n=4)
    code = f"""
import json, sys
sys.modules["torch"] = None  # any `import torch` now raises ImportError
import numpy as np
from sb3_pemaddpg import OnnxPolicy
obs = np.array({obs.tolist()}, dtype=np.float32)
joint, alone = OnnxPolicy({str(joint_path)!r}), OnnxPolicy({str(agent_path)!r})
heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "stable_baselines3", "gymnasium")
               and sys.modules[m] is not None)
print(json.dumps({{"joint": joint.predict(obs)[0].tolist(), "alone": alone.predict(obs[:, 2])[0].tolist(),
                  "heavy": heavy}}))
"""
    result = run_python(code)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["heavy"] == []
    expected, _ = model.predict(obs, deterministic=True)
    low, high = model.action_space.low, model.action_space.high
    assert_actions_close(np.float32(out["joint"]), expected, low, high)
    assert_actions_close(np.float32(out["alone"]), expected[:, 2], low[2], high[2])


def test_a_missing_deploy_extra_is_named(urban_attention, tmp_path, monkeypatch):
    model, joint_path, _ = urban_attention
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # `import onnxruntime` now raises ImportError
    with pytest.raises(ImportError, match=r'OnnxPolicy needs the \[deploy\] extra.*install "sb3-pemaddpg\[deploy\]"'):
        OnnxPolicy(joint_path)
    monkeypatch.setitem(sys.modules, "onnxscript", None)
    with pytest.raises(ImportError, match=r"Exporting to ONNX needs the \[deploy\] extra.*onnxscript"):
        export_onnx(model, tmp_path / "x.onnx")


def test_the_package_keeps_its_public_names():
    assert set(sb3_pemaddpg.__all__) <= set(dir(sb3_pemaddpg))
    for name in sb3_pemaddpg.__all__:
        assert getattr(sb3_pemaddpg, name).__name__ == name
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        sb3_pemaddpg.Nope  # noqa: B018


def test_clear_errors(urban_attention, tmp_path):
    model, joint_path, agent_path = urban_attention
    with pytest.raises(TypeError, match="PEMADDPG and MADDPG models, got DDPG"):
        export_onnx(DDPG("MlpPolicy", gym.make("Pendulum-v1"), buffer_size=10), tmp_path / "x.onnx")
    with pytest.raises(TypeError, match="got MAPPO"):
        export_onnx(MAPPO(urban_env(), n_steps=8), tmp_path / "x.onnx")
    with pytest.raises(ValueError, match="Unknown agent 'wingman'.*leader"):
        export_onnx(model, tmp_path / "x.onnx", agent="wingman")
    joint, alone = OnnxPolicy(joint_path), OnnxPolicy(agent_path)
    with pytest.raises(ValueError, match=r"shape \(3, 104\).*\(3, 105\)"):
        joint.predict(np.zeros((3, 104)))
    with pytest.raises(ValueError, match=r"shape \(2, 3, 105\)"):
        alone.predict(np.zeros((2, 3, 105)))
    with pytest.raises(ValueError, match="agents"):
        joint.predict({"leader": np.zeros(105)})
    with pytest.raises(ValueError, match="expects"):
        joint.predict({"leader": np.zeros(105), "follower_0": np.zeros(10), "follower_1": np.zeros(105)})
    with pytest.raises(ValueError, match="follower_1"):
        alone.predict({"leader": np.zeros(105)})
    with pytest.raises(FileNotFoundError, match="export_onnx"):
        OnnxPolicy(tmp_path / "missing.onnx")
    plain = tmp_path / "plain.onnx"
    x, y = (onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, [1]) for name in "xy")
    identity = onnx.helper.make_graph([onnx.helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    onnx.save(onnx.helper.make_model(identity, opset_imports=[onnx.helper.make_opsetid("", 18)]), plain)
    with pytest.raises(ValueError, match="not written by sb3_pemaddpg.export_onnx"):
        OnnxPolicy(plain)
    with pytest.raises(ValueError, match="shared agents-as-envs policy"):
        export.main(["--algo", "mappo", "-f", str(tmp_path), "-o", str(tmp_path / "x.onnx")])


@pytest.mark.slow
def test_zoo_export_and_evaluate_onnx_without_a_torch_model(urban_attention, tmp_path, monkeypatch, capsys):
    model = urban_attention[0]
    # A run folder as zoo/train.py lays it out (see pemaddpg_zoo.runs): the final model and its config.
    run_dir = tmp_path / "logs" / "pemaddpg" / "urban_inspection_v1_1"
    run_dir.mkdir(parents=True)
    model.save(run_dir / "urban_inspection_v1.zip")
    (run_dir / "config.yml").write_text(yaml.safe_dump({"env_kwargs": URBAN_KWARGS, "seed": 0}))
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    # A bare file name: under the run folder it came from, never in the current folder.
    run_args = ["--algo", "pemaddpg", "--env", "urban_inspection_v1", "-f", str(tmp_path / "logs")]
    joint_path = export.main([*run_args, "-o", "joint.onnx"])
    assert joint_path == run_dir / "export" / "joint.onnx" and not (tmp_path / "joint.onnx").exists()
    assert f"wrote {joint_path}\n" in capsys.readouterr().out
    joint = OnnxPolicy(joint_path)
    assert joint.is_joint and joint.metadata["extra"]["env_kwargs"] == URBAN_KWARGS
    assert joint.metadata["extra"]["algo"] == "pemaddpg" and joint.metadata["extra"]["run_dir"] == str(run_dir)
    obs = random_observations(model, n=50)
    low, high = model.action_space.low, model.action_space.high
    assert_actions_close(joint.predict(obs)[0], model.predict(obs, deterministic=True)[0], low, high)
    # A policy-only zip of zoo/export_policy.py, one agent.
    info = {"algo": "pemaddpg", "env": "urban_inspection_v1", "env_kwargs": URBAN_KWARGS}
    policy_zip = export_policy.export_policy(model, tmp_path / "policy.zip", info)
    # --model: a bare name under the log folder's export/ (.onnx added); said so when it overwrites.
    for how in ("wrote", "overwrote"):
        leader_path = export.main(["--model", str(policy_zip), "--agent", "leader", "-o", "leader"])
        assert leader_path == Path("logs") / "export" / "leader.onnx"
        assert f"{how} {leader_path}\n" in capsys.readouterr().out
    # A path with a folder is written as given, ./ included.
    assert export.main(["--model", str(policy_zip), "--agent", "leader", "-o", "./here.onnx"]) == Path("here.onnx")
    assert (tmp_path / "here.onnx").is_file() and "wrote here.onnx\n" in capsys.readouterr().out
    leader = OnnxPolicy(tmp_path / leader_path)
    assert leader.agent == "leader" and leader.path.suffix == ".onnx"
    assert_actions_close(leader.predict(obs[:, 0])[0], model.predict(obs, deterministic=True)[0][:, 0], low[0], high[0])
    capsys.readouterr()

    torch_result = evaluate.main(
        ["--algo", "pemaddpg", "--env", "urban_inspection_v1", "--run-dir", str(run_dir), "-n", "2"]
    )

    def no_torch_model(*args, **kwargs):
        raise AssertionError("evaluate.py --onnx loaded a torch model")

    monkeypatch.setattr(runs, "load_model", no_torch_model)
    monkeypatch.setattr(runs, "load_model_file", no_torch_model)
    monkeypatch.setattr(PEMADDPG, "load", no_torch_model)
    onnx_result = evaluate.main(["--onnx", str(joint_path), "-n", "2"])  # algo, env and settings from the file
    out = capsys.readouterr().out
    # Under logs/, not ./joint/ beside the file (nor in the current folder).
    output_dir = Path("logs") / "evaluations" / "onnx_joint"
    assert "MCR" in out and f"wrote {output_dir / 'eval_metrics.json'}\n" in out
    assert onnx_result["output_dir"] == output_dir and (tmp_path / output_dir / "eval_metrics.json").is_file()
    assert not (tmp_path / "joint").exists()
    assert onnx_result["env"] == "urban_inspection_v1" and onnx_result["env_kwargs"] == URBAN_KWARGS
    for flown, reference in zip(onnx_result["episodes"], torch_result["episodes"]):
        assert flown["seed"] == reference["seed"] and flown["length"] == reference["length"] <= 30
        assert flown["end_cause"] == reference["end_cause"]
        assert flown["team_reward"] == pytest.approx(reference["team_reward"], rel=1e-4, abs=1e-4)
    with pytest.raises(ValueError, match="joint file"):
        evaluate.main(["--onnx", str(leader.path), "-n", "1"])


def test_the_output_path_of_export(tmp_path):
    run_dir = tmp_path / "logs" / "pemaddpg" / "urban_inspection_v1_1"
    output_path = commandline.output_path  # export.py's and export_policy.py's -o
    assert output_path("team.onnx", run_dir, ".onnx") == run_dir / "export" / "team.onnx"
    assert output_path("team", Path("logs"), ".onnx") == Path("logs/export/team.onnx")
    assert output_path("logs/x.onnx", run_dir, ".onnx") == Path("logs/x.onnx")
    assert output_path("./x", run_dir, ".onnx") == Path("x.onnx")  # the current folder, when asked for
    assert output_path(str(tmp_path / "x.onnx"), run_dir, ".onnx") == tmp_path / "x.onnx"
    assert output_path("p.policy", run_dir, ".zip") == run_dir / "export" / "p.policy.zip"
    assert output_path("p.policy.zip", run_dir, ".zip") == run_dir / "export" / "p.policy.zip"


def test_a_committed_policy_file_exports_to_the_actions_it_flies(tmp_path, capsys):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    policy_file = os.path.join(root, "results/learning_v1/policies/pemaddpg_v2_from_scratch_best_of_3_seeds.policy.zip")
    path = export.main(["--model", policy_file, "-o", str(tmp_path / "team.onnx")])
    assert f"wrote {path}" in capsys.readouterr().out
    onnx_policy, loaded = OnnxPolicy(path), load_policy_file(policy_file)
    assert onnx_policy.metadata["extra"]["env"] == "urban_inspection_v2"
    env = make_stacked_vec_env(urban_inspection_v2.parallel_env)
    obs, observations = env.reset(), []
    for _ in range(50):  # states the policy flies into, not only the start
        actions, _ = loaded.predict(obs, deterministic=True)
        observations.append(obs[0])
        obs, _, _, _ = env.step(actions)
    batch = np.stack(observations)
    low, high = loaded.action_space.low, loaded.action_space.high
    assert_actions_close(onnx_policy.predict(batch)[0], loaded.predict(batch, deterministic=True)[0], low, high)

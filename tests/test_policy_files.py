"""The policy file format (sb3_pemaddpg.common.policy_files): the actors alone and a JSON record, loaded with the
trained model's actions; zoo/export_policy.py writes it, evaluate.py --model flies it; the committed zips of
results/learning_v1/policies/ and their converted policy files act the same."""

import csv
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecNormalize

from pemaddpg_zoo import episodes, evaluate, export_policy, model_files, registry, runs, seeds, train
from sb3_pemaddpg import MADDPG, MAPPO, PEMADDPG, make_stacked_vec_env
from sb3_pemaddpg.common import policy_files
from sb3_pemaddpg.common.policy_files import load_policy_file, read_policy_record, save_policy_file
from sb3_pemaddpg.common.probe_envs import TargetActionProbe, TargetProbeEnv
from sb3_pemaddpg.ddpg import make_ddpg_baseline
from urban_uav import urban_inspection_v2

SMALL = dict(net_arch=[8, 8])
RECORD = {"env": "probe", "env_kwargs": {"n_agents": 2}, "seed": 3, "label": "a probe", "source": {"run": [1, 2]}}
ROOT = Path(__file__).resolve().parents[1]
POLICIES = ROOT / "results" / "learning_v1" / "policies"


def build(name: str):
    small = dict(SMALL)  # SB3's DDPG writes its n_critics into the dict it is given
    if name == "PEMADDPG":
        return PEMADDPG(TargetActionProbe(n_agents=2, obs_dim=3), policy_kwargs=small, seed=0)
    if name == "MADDPG-twin":
        return MADDPG(TargetActionProbe(n_agents=2, obs_dim=3), policy_kwargs=small, twin_critics=True, seed=0)
    if name == "MAPPO":
        return MAPPO(TargetProbeEnv(), n_steps=8, policy_kwargs=small, seed=0)
    return make_ddpg_baseline(TargetProbeEnv, policy_kwargs=small, seed=0)


def spread(policy, std: float = 0.7) -> None:
    """Redraw every weight (seeded): fresh actors sit near the middle of the bounds, where a wrong scaling or a
    weight left at its initialisation could go unseen."""
    generator = th.Generator().manual_seed(1)
    with th.no_grad():
        for parameter in policy.parameters():
            parameter.copy_(th.randn(parameter.shape, generator=generator) * std)


def observations(model, n: int = 16) -> np.ndarray:
    low, high = np.clip(model.observation_space.low, -3, 3), np.clip(model.observation_space.high, -3, 3)
    return np.random.default_rng(0).uniform(low, high, (n, *low.shape)).astype(np.float32)


def rewrite(path: Path, target: Path, weights=None, record=None) -> Path:
    """A copy of a policy file with its weights or its record replaced."""
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(target, "w") as copy:
        for name in source.namelist():
            data = source.read(name)
            if name == policy_files.WEIGHTS_ENTRY and weights is not None:
                buffer = io.BytesIO()
                th.save(weights, buffer)
                data = buffer.getvalue()
            if name == policy_files.RECORD_ENTRY and record is not None:
                data = json.dumps(record).encode()
            copy.writestr(name, data)
    return target


@pytest.mark.parametrize("name", ["PEMADDPG", "MADDPG-twin", "MAPPO", "DDPG"])
def test_a_saved_file_gives_the_models_actions(name, tmp_path):
    model = build(name)
    spread(model.policy)
    path = save_policy_file(model, tmp_path / "policy", RECORD)
    assert path.name == "policy.zip" and policy_files.is_policy_file(path)
    th.manual_seed(123)
    before = th.rand(1)
    th.manual_seed(123)
    loaded = load_policy_file(path)
    assert th.equal(th.rand(1), before)  # loading leaves the caller's random stream alone
    obs = observations(model)
    expected, _ = model.predict(obs, deterministic=True)
    got, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(got, expected)
    single, _ = loaded.predict(obs[0], deterministic=True)
    np.testing.assert_array_equal(single, expected[0])
    if name in ("PEMADDPG", "MADDPG-twin"):
        assert loaded.agent_ids == model.agent_ids and loaded.agent_action_sizes == model.agent_action_sizes
        as_dict = {agent: obs[:, i] for i, agent in enumerate(model.agent_ids)}
        expected_dict, _ = model.predict(as_dict, deterministic=True)
        got_dict, _ = loaded.predict(as_dict)
        for agent in model.agent_ids:
            np.testing.assert_array_equal(got_dict[agent], expected_dict[agent])


@pytest.mark.parametrize("name", ["PEMADDPG", "MADDPG-twin"])
def test_the_file_holds_the_actors_only(name, tmp_path):
    model = build(name)
    path = save_policy_file(model, tmp_path / "policy.zip", RECORD)
    with zipfile.ZipFile(path) as archive:
        assert sorted(archive.namelist()) == ["actor.pt", "record.json"]
        weights = th.load(io.BytesIO(archive.read("actor.pt")), weights_only=True)
    actor_keys = {f"actor.{key}" for key in model.policy.actor.state_dict()}
    assert set(weights) == actor_keys and read_policy_record(path)["actor_keys"] == sorted(actor_keys)
    for key, value in weights.items():
        assert th.equal(value, model.policy.state_dict()[key])
    # Twin critics (MATD3) and the target networks stay out.
    assert any(key.startswith("critic_twin.") for key in model.policy.state_dict()) == (name == "MADDPG-twin")


def test_a_file_is_about_the_size_of_its_actors(tmp_path):
    # The task's networks ([256, 256], three agents) against the full save.
    model = PEMADDPG(urban_inspection_v2.parallel_env(max_steps=10), buffer_size=10, seed=0)
    path = save_policy_file(model, tmp_path / "policy.zip", {"env": "urban_inspection_v2"})
    model.save(tmp_path / "full.zip")
    actor_bytes = sum(p.numel() * p.element_size() for p in model.policy.actor.parameters())
    assert 0.9 * actor_bytes < path.stat().st_size < actor_bytes + 50_000 < 1.2e6
    assert path.stat().st_size < (tmp_path / "full.zip").stat().st_size / 5


def test_a_file_without_a_weight_or_of_another_version_is_refused(tmp_path):
    model = build("MADDPG-twin")
    path = save_policy_file(model, tmp_path / "policy.zip", RECORD)
    with zipfile.ZipFile(path) as archive:
        weights = th.load(io.BytesIO(archive.read("actor.pt")), weights_only=True)
    lost = sorted(weights)[-1]
    damaged = rewrite(path, tmp_path / "damaged.zip", weights={k: v for k, v in weights.items() if k != lost})
    with pytest.raises(ValueError, match=rf"missing weights \['{lost}'\]"):
        load_policy_file(damaged)
    extra = rewrite(path, tmp_path / "extra.zip", weights={**weights, "critic.q.0.weight": th.zeros(1)})
    with pytest.raises(ValueError, match=r"unexpected weights \['critic.q.0.weight'\]"):
        load_policy_file(extra)
    first = sorted(weights)[0]
    resized = rewrite(path, tmp_path / "resized.zip", weights={**weights, first: th.zeros(3)})
    with pytest.raises(ValueError, match=rf"wrong shape: \['{first}: file \(3,\)"):
        load_policy_file(resized)
    record = read_policy_record(path)
    newer = rewrite(path, tmp_path / "newer.zip", record={**record, "format_version": 2})
    with pytest.raises(ValueError, match="format version 2; .* reads version 1"):
        load_policy_file(newer)
    with pytest.raises(ValueError, match="format version 2"):
        model_files.read_model_file_info(newer)
    foreign = rewrite(path, tmp_path / "foreign.zip", record={**record, "policy_class": "os.system"})
    with pytest.raises(ValueError, match="outside"):
        load_policy_file(foreign)
    with pytest.raises(ValueError, match="not a policy file"):
        read_policy_record(tmp_path / "missing.zip")


def test_the_record_round_trips(tmp_path):
    model = build("MADDPG-twin")
    path = save_policy_file(model, tmp_path / "policy.zip", {**RECORD, "steps": 40, "commit": "abc"})
    record = read_policy_record(path)
    for key, value in {**RECORD, "steps": 40, "commit": "abc"}.items():
        assert record[key] == value
    assert record["algorithm"] == "MADDPG" and record["algo"] == "maddpg" and record["num_timesteps"] == 0
    assert record["policy_class"] == "sb3_pemaddpg.pemaddpg.policies.MlpPolicy"
    assert record["policy_kwargs"]["n_critics"] == 2 and record["policy_kwargs"]["net_arch"] == [8, 8]
    assert record["policy_kwargs"]["activation_fn"] == {"__class__": "torch.nn.modules.activation.ReLU"}
    assert record["agent_ids"] == model.agent_ids and record["observation_normalization"] is None
    assert record["saved_with"]["torch"] == th.__version__
    loaded = load_policy_file(path)
    assert loaded.record == record and loaded.num_timesteps == 40
    assert loaded.policy.n_critics == 2 and loaded.policy.activation_fn is th.nn.ReLU
    for built, original in (
        (loaded.observation_space, model.observation_space),
        (loaded.action_space, model.action_space),
    ):
        assert built == original and built.dtype == original.dtype
    # Standard JSON (no NaN or Infinity), infinite bounds as strings.
    json.loads(zipfile.ZipFile(path).read("record.json"), parse_constant=lambda name: pytest.fail(name))
    unbounded = spaces.Box(-np.inf, np.inf, (2, 3), np.float32)
    as_json = policy_files._space_to_json(unbounded, "space")
    assert (
        as_json["low"][0][0] == "-inf" and policy_files._space_from_json(json.loads(json.dumps(as_json))) == unbounded
    )
    # Defaults: the model's seed and steps; HEAD's commit; the library's entries are its own.
    plain = read_policy_record(save_policy_file(model, tmp_path / "plain", {"env": "probe"}))
    assert plain["seed"] == 0 and plain["steps"] == 0 and plain["commit"] == plain["saved_with"]["commit"]
    with pytest.raises(ValueError, match="needs 'env'"):
        save_policy_file(model, tmp_path / "x", {"env_kwargs": {}})
    with pytest.raises(ValueError, match=r"sets \['policy_class'\]"):
        save_policy_file(model, tmp_path / "x", {"env": "probe", "policy_class": "mine"})
    with pytest.raises(ValueError, match="no JSON form"):
        save_policy_file(model, tmp_path / "x", {"env": "probe", "callback": print})


def test_vec_normalize_statistics_are_recorded_and_applied(tmp_path):
    env = VecNormalize(make_stacked_vec_env(lambda: TargetActionProbe(n_agents=2, obs_dim=3)), norm_reward=False)
    model = PEMADDPG(env, policy_kwargs=SMALL, seed=0, learning_starts=5, buffer_size=50, batch_size=4)
    model.learn(12)
    spread(model.policy)
    path = save_policy_file(model, tmp_path / "policy.zip", RECORD)
    assert read_policy_record(path)["observation_normalization"]["mean"] == env.obs_rms.mean.tolist()
    loaded = load_policy_file(path)
    # Near the statistics, and far enough out that VecNormalize's clip acts.
    raw = np.concatenate([observations(model) * 3, observations(model) * 50])
    expected, _ = model.predict(env.normalize_obs(raw), deterministic=True)
    np.testing.assert_array_equal(loaded.predict(raw)[0], expected)
    assert not np.array_equal(loaded.predict(raw)[0], model.predict(raw, deterministic=True)[0])


def test_a_file_flies_the_models_episodes(tmp_path):
    """'Reproduces': identical seeded urban_inspection_v2 episodes on one machine, the full model's and the file's."""
    env_fn = registry.make_env_fn("urban_inspection_v2", {"max_steps": 60})
    model = PEMADDPG(env_fn(), policy_kwargs=dict(net_arch=[16]), buffer_size=100, seed=0, learning_starts=10)
    model.learn(30)
    spread(model.policy.actor, std=0.5)
    path = save_policy_file(model, tmp_path / "v2.policy.zip", {"algo": "pemaddpg", "env": "urban_inspection_v2"})
    block = seeds.evaluation_block("dev").seeds(2)
    spec = registry.get_algo("pemaddpg")
    flown = episodes.play_episodes(load_policy_file(path), env_fn, block, spec=spec)
    reference = episodes.play_episodes(model, env_fn, block, spec=spec)
    assert flown == reference and sum(r["length"] for r in flown) > 2


TINY_RUN = ["-n", "60", "--seed", "0", "--verbose", "0", "--eval-freq", "-1", "--eval-episodes", "1"]
TINY_PARAMS = ["buffer_size:200", "batch_size:8", "learning_starts:20", "policy_kwargs:dict(net_arch=[8])"]


def test_export_policy_writes_a_file_that_evaluate_flies(tmp_path, capsys):
    # A v1 run with task v2's settings: recorded as the v2 run it is.
    settings = ["speed_control:'speed'", "formation_cost:'closing'", "max_steps:30"]
    run = train.main(
        ["--algo", "maddpg", "--env", "urban_inspection_v1", "-f", str(tmp_path), *TINY_RUN, "--env-kwargs", *settings]
        + ["-params", *TINY_PARAMS, "twin_critics:True"]
    )
    config_path = run.run_dir / "config.yml"
    config = yaml.safe_load(config_path.read_text())
    config_path.write_text(yaml.safe_dump({**config, "git_commit": "c0ffee"}))  # the code that trained it
    out = tmp_path / "m.policy.zip"
    capsys.readouterr()
    path = export_policy.main(["--algo", "maddpg", "--run-dir", str(run.run_dir), "-o", str(out), "--label", "x"])
    assert f"wrote {out}\n" in capsys.readouterr().out
    record = model_files.read_model_file_info(path)
    assert path == out and record["env"] == "urban_inspection_v2" and record["env_kwargs"] == {"max_steps": 30}
    assert record["algo"] == "maddpg" and record["steps"] == 60 and record["seed"] == 0 and record["label"] == "x"
    assert record["source"]["trained_as"]["env"] == "urban_inspection_v1"
    assert record["commit"] == "c0ffee" and record["saved_with"]["commit"] != "c0ffee"
    assert isinstance(runs.load_model_file(path, None), policy_files.LoadedPolicy)
    # A bare file name goes under the run's export/ folder, never into the current folder; ".zip" is added.
    for how in ("wrote", "overwrote"):
        bare = export_policy.main(["--algo", "maddpg", "--run-dir", str(run.run_dir), "-o", "m.policy"])
        assert bare == run.run_dir / "export" / "m.policy.zip" and f"{how} {bare}\n" in capsys.readouterr().out
    with pytest.raises(ValueError, match="holds a MADDPG policy, not --algo pemaddpg's"):
        runs.load_model_file(path, "pemaddpg")
    flown = evaluate.main(["--model", str(path), "-n", "2", "--output-dir", str(tmp_path / "file")])
    trained = evaluate.main(["--algo", "maddpg", "--run-dir", str(run.run_dir), "-n", "2"])
    assert flown["env"] == "urban_inspection_v2" and trained["env"] == "urban_inspection_v1"
    assert flown["episodes"] == trained["episodes"]
    assert model_files.canonical_task("urban_inspection_v1", {"speed_control": "speed"}) == (
        "urban_inspection_v1",
        {"speed_control": "speed"},
    )


# ------------------------------------------------------------------------------------------ committed policies
def committed_policy_files() -> list[Path]:
    return sorted(POLICIES.glob("*.policy.zip"))


def stem(path: Path) -> str:
    return path.name[: -len(".policy.zip")]


@pytest.mark.slow
@pytest.mark.parametrize("path", committed_policy_files(), ids=stem)
def test_each_committed_policy_file_loads_with_its_record_and_model_card(path):
    # Converted from the full-model zips (results/learning_v1/scripts/convert_policies.py), which gave identical
    # actions on 256 observations each when converted; the zips left the tracked tree after 329b29d.
    record = model_files.read_model_file_info(path)
    assert record is not None and record["env"] in registry.ENVS and record["commit"]
    assert path.stat().st_size < 1.2e6
    assert (path.parent / f"{stem(path)}.md").is_file()  # its model card
    loaded = runs.load_model_file(path, record["algo"], device="cpu")
    assert loaded.num_timesteps == record["steps"] > 0
    obs = observations(loaded, n=8)
    assert loaded.predict(obs)[0].shape == (8, *loaded.action_space.shape)


#: Policies whose recorded first 2 episodes are not replayed on this machine; at conversion (83a23db) the full-model
#: zip flew the same, different, episodes as its converted file: the drift is not the conversion's.
DRIFTED = {
    "maddpg_v2_from_scratch_best_of_3_seeds": "seed 1000001: recorded 1000 steps (timeout), flies 727 (success)",
    "maddpg_v2_warm_start_best_of_3_seeds": "seed 1000001: recorded 682 steps, flies 687",
    "maddpg_warm_start_best_of_3_seeds": "seed 1000001: recorded 429 steps, flies 467",
    "pemaddpg_v2_warm_start_best_of_3_seeds": "seed 1000000: recorded 262 steps, flies 263; 1000001: 735, flies 604",
}


@pytest.mark.slow
@pytest.mark.parametrize("path", committed_policy_files(), ids=stem)
def test_each_converted_file_replays_its_reported_episodes(path):
    """The first 2 episodes of the policy's reported evaluation (where their CSV was committed): the recorded
    lengths and outcomes."""
    record = model_files.read_model_file_info(path)
    assert record is not None
    reported = record["source"].get("reported_episodes")
    if not reported:
        pytest.skip(f"{path.name}: no per-episode CSV of its reported evaluation was committed")
    with open(ROOT / reported, newline="") as file:
        rows = list(csv.DictReader(file))[:2]
    episode_seeds, spec = [int(row["seed"]) for row in rows], registry.get_algo(record["algo"])
    env_fn = registry.make_env_fn(record["env"], record["env_kwargs"])
    flown = episodes.play_episodes(runs.load_model_file(path, None), env_fn, episode_seeds, spec)
    # Lengths and outcomes: rewards recorded on other runs differ in the last digits.
    recorded = [(int(row["length"]), row["end_cause"], row["is_success"] == "True") for row in rows]
    replayed = [(episode["length"], episode["end_cause"], episode["is_success"]) for episode in flown]
    if replayed == recorded:
        assert stem(path) not in DRIFTED, f"{stem(path)} replays its episodes again: drop it from DRIFTED"
        return
    if stem(path) in DRIFTED:
        pytest.xfail(f"the policy no longer replays its recorded episodes here: {DRIFTED[stem(path)]}")
    assert replayed == recorded

"""``train.py -optimize``: search spaces, pruning, resumable studies, failing trials, several workers.

Trials are tiny: MADDPG/PE-MADDPG on a one-step probe env for a few hundred steps. The worker tests run
real processes against SQLite and, when ``SB3_PEMADDPG_TEST_POSTGRES_URL`` is set (``.ci/postgres.sh``
prints one), against PostgreSQL; with ``CI=true`` a missing server is an error, not a skip.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import optuna
import pytest
import yaml
from conftest import SAFETY_TIMEOUT_S
from optuna.trial import TrialState
from sqlalchemy.engine import make_url

from pemaddpg_zoo import commandline, hyperparams_opt, optuna_objective, optuna_storage, registry, train
from pemaddpg_zoo.hyperparams import check_hyperparams
from sb3_pemaddpg.common.probe_envs import TargetActionProbe

REPO = Path(__file__).resolve().parent.parent
PROBE = "sb3_pemaddpg.common.probe_envs:TargetActionProbe"
POSTGRES_ENV = "SB3_PEMADDPG_TEST_POSTGRES_URL"

optuna.logging.set_verbosity(optuna.logging.WARNING)


def search_argv(log_folder: Path, *extra: str, algo: str = "maddpg", env: str = PROBE, steps: int = 200) -> list[str]:
    return [
        "--algo",
        algo,
        "--env",
        env,
        "-n",
        str(steps),
        "-f",
        str(log_folder),
        "-optimize",
        "--eval-episodes",
        "2",
        "--verbose",
        "0",
        "--no-optim-plots",
        *extra,
    ]


def load(log_folder: Path, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=optuna_storage.default_storage_url(str(log_folder)))


# ----------------------------------------------------------------------------------------- samplers
@pytest.mark.parametrize("algo", sorted(hyperparams_opt.HYPERPARAMS_SAMPLER))
def test_every_algo_has_a_space_the_algo_accepts(algo):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(20):
        trial = study.ask()
        params = hyperparams_opt.get_sampler(algo)(trial)
        check_hyperparams(algo, {k: v for k, v in params.items() if k != "policy_kwargs"})
        # Stored params give back the same hyperparameters (what --trial-id relies on).
        assert hyperparams_opt.hyperparams_of_params(algo, trial.params) == params
        study.tell(trial, 0.0)


def test_pemaddpg_space_keeps_noise_order_and_heads_divide_embedding():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(200):
        trial = study.ask()
        p = hyperparams_opt.sample_pemaddpg_params(trial)
        assert p["noise_sigma_min"] < p["noise_sigma"] < p["noise_sigma_max"]
        assert p["policy_kwargs"]["embed_dim"] % p["policy_kwargs"]["n_heads"] == 0
        assert p["td_aggregation"] in hyperparams_opt.TD_AGGREGATIONS
        study.tell(trial, 0.0)
    # The corners of the space too, where a careless derivation would break the order.
    for fraction in (0.05, 0.95):
        corner = {"noise_sigma_min": 0.1, "noise_sigma_max": 0.2, "noise_sigma_fraction": fraction}
        fixed = {**study.trials[0].params, **corner}
        p = hyperparams_opt.hyperparams_of_params("pemaddpg", fixed)
        assert p["noise_sigma_min"] < p["noise_sigma"] < p["noise_sigma_max"]


def test_sampled_net_arch_keeps_the_yaml_policy_kwargs():
    merged = hyperparams_opt.merge_hyperparams(
        {"policy_kwargs": {"net_arch": [256], "n_heads": 4}, "tau": 0.1},
        {"policy_kwargs": {"net_arch": [64, 64]}, "tau": 0.01},
    )
    assert merged == {"policy_kwargs": {"net_arch": [64, 64], "n_heads": 4}, "tau": 0.01}


# ------------------------------------------------------------------------------------------- input
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--optimization-metric", "mcr"], "fewer than 20 episodes"),
        (["--storage", "study.log"], "not a database URL"),
        (["--grid", "learning_rate=1e-4,1e-3"], "pass --sampler grid"),
        (["--sampler", "grid", "--grid", "learning_rat=1e-4,1e-3"], "Unknown hyperparameter 'learning_rat'"),
        (["--heartbeat-interval", "5", "--heartbeat-grace-period", "5"], "must exceed"),
        (["--n-evaluations", "0"], "--n-evaluations"),
    ],
)
def test_bad_search_flags_fail_before_any_trial(tmp_path, extra, message):
    with pytest.raises(ValueError, match=message):
        train.main(search_argv(tmp_path, *extra))
    assert not (tmp_path / "study.db").exists()


def test_mcr_without_pruning_only_warns(tmp_path):
    with pytest.warns(UserWarning, match="too coarse"):
        optuna_objective.check_metric("mcr", "none", 5)
    optuna_objective.check_metric("mcr", "median", optuna_objective.MIN_MCR_EPISODES)  # enough episodes: no error


@pytest.mark.slow
def test_continuing_a_study_with_other_settings_is_refused(tmp_path):
    train.main(search_argv(tmp_path, "--study-name", "s", "--n-trials", "1", "--pruner", "none"))
    with pytest.raises(ValueError, match="n_timesteps: study has 200, this run 300"):
        train.main(search_argv(tmp_path, "--study-name", "s", "--n-trials", "1", steps=300))


# ------------------------------------------------------------------------------------------ search
@pytest.mark.slow
def test_tiny_search_with_pruning_finishes_in_sqlite_and_a_rerun_continues(tmp_path):
    # Few gradient steps (learning starts late): the sampled networks can be large.
    argv = search_argv(
        tmp_path,
        "--study-name",
        "tiny",
        "--n-trials",
        "8",
        "--n-evaluations",
        "4",
        "--n-startup-trials",
        "2",
        "--pruner",
        "median",
        "--sampler",
        "tpe",
        "--seed",
        "0",
        "-params",
        "learning_starts:250",
        steps=300,
    )
    argv.remove("--no-optim-plots")
    train.main(argv)
    assert (tmp_path / "study.db").is_file()
    study = load(tmp_path, "tiny")
    states = [t.state for t in study.trials]
    assert len(states) == 8 and set(states) <= {TrialState.COMPLETE, TrialState.PRUNED}
    assert TrialState.PRUNED in states, "the median pruner stopped no trial"
    pruned = [t for t in study.trials if t.state == TrialState.PRUNED]
    assert all(max(t.intermediate_values) < 4 for t in pruned)  # stopped before their last evaluation
    complete = [t for t in study.trials if t.state == TrialState.COMPLETE]
    assert all(sorted(t.intermediate_values) == [1, 2, 3, 4] for t in complete)
    report = tmp_path / "maddpg" / "optuna_tiny"
    assert {"report.md", "trials.csv", "best_hyperparams.yml", "optimization_history.png"} <= set(os.listdir(report))
    assert len((report / "trials.csv").read_text().splitlines()) == 9

    # Same --study-name: the study goes on from trial 8 (with the TPE model of the first 8).
    train.main(
        search_argv(
            tmp_path,
            "--study-name",
            "tiny",
            "--n-trials",
            "2",
            "--n-evaluations",
            "4",
            "--n-startup-trials",
            "2",
            "--seed",
            "0",
            "-params",
            "learning_starts:250",
            steps=300,
        )
    )
    study = load(tmp_path, "tiny")
    assert [t.number for t in study.trials] == list(range(10))
    assert len(optuna.get_all_study_names(optuna_storage.default_storage_url(str(tmp_path)))) == 1

    # --trial-id trains with a stored trial's hyperparameters.
    best = study.best_trial
    result = train.main(
        [
            "--algo",
            "maddpg",
            "--env",
            PROBE,
            "-n",
            "150",
            "-f",
            str(tmp_path / "runs"),
            "--verbose",
            "0",
            "--eval-freq",
            "-1",
            "--eval-episodes",
            "2",
            "--study-name",
            "tiny",
            "--storage",
            optuna_storage.default_storage_url(str(tmp_path)),
            "--trial-id",
            str(best.number),
        ]
    )
    assert result.model.lr_schedule(1.0) == pytest.approx(best.params["learning_rate"])
    assert result.model.tau == pytest.approx(best.params["tau"])


@pytest.mark.slow
def test_a_trial_that_raises_is_fail_and_the_next_one_runs(tmp_path, monkeypatch):
    sampler = hyperparams_opt.HYPERPARAMS_SAMPLER["maddpg"]

    def broken_first(trial):
        params = sampler(trial)
        # ValueError: what rl_zoo3 would call "pruned"; here it must be a failure.
        return {**params, "per_beta": 2.0} if trial.number == 0 else params

    monkeypatch.setitem(hyperparams_opt.HYPERPARAMS_SAMPLER, "maddpg", broken_first)
    train.main(search_argv(tmp_path, "--study-name", "f", "--n-trials", "2", "--pruner", "median"))
    first, second = load(tmp_path, "f").trials
    assert first.state == TrialState.FAIL and "per_beta" in str(first.user_attrs["hyperparams"])
    assert second.state == TrialState.COMPLETE


@pytest.mark.slow
def test_an_interrupted_search_writes_its_report_then_stops(tmp_path, monkeypatch):
    sampler = hyperparams_opt.HYPERPARAMS_SAMPLER["maddpg"]

    def interrupted_second(trial):
        if trial.number == 1:
            raise KeyboardInterrupt  # Ctrl-C, or SIGTERM through commandline.stop_on_sigterm
        return sampler(trial)

    monkeypatch.setitem(hyperparams_opt.HYPERPARAMS_SAMPLER, "maddpg", interrupted_second)
    with pytest.raises(KeyboardInterrupt):  # train.py's __main__ turns it into exit status 130
        train.main(search_argv(tmp_path, "--study-name", "i", "--n-trials", "3"))
    first, second = load(tmp_path, "i").trials
    assert first.state == TrialState.COMPLETE and second.state == TrialState.FAIL
    assert list((tmp_path / "maddpg" / "optuna_i").glob("*.md"))  # the report of the finished trial


class NanRewardProbe(TargetActionProbe):
    """Rewards of NaN: every evaluation's mean reward is NaN."""

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        rewards, success = super().rewards(actions)
        return np.full_like(rewards, np.nan), success


@pytest.mark.slow
def test_a_nan_metric_is_fail_not_pruned(tmp_path):
    train.main(search_argv(tmp_path, "--study-name", "nan", "--n-trials", "2", env=f"{__name__}:NanRewardProbe"))
    assert [t.state for t in load(tmp_path, "nan").trials] == [TrialState.FAIL, TrialState.FAIL]


@pytest.mark.slow
def test_grid_sampler_runs_its_grid_and_stops(tmp_path):
    train.main(
        search_argv(
            tmp_path,
            "--study-name",
            "g",
            "--sampler",
            "grid",
            "--grid",
            "tau=0.01,0.02",
            "batch_size=32,64",
            "--n-trials",
            "10",
            "--pruner",
            "none",
        )
    )
    trials = load(tmp_path, "g").trials
    assert sorted((t.params["tau"], t.params["batch_size"]) for t in trials) == [
        (0.01, 32),
        (0.01, 64),
        (0.02, 32),
        (0.02, 64),
    ]
    assert all(t.user_attrs["hyperparams"]["tau"] == t.params["tau"] for t in trials)


@pytest.mark.slow
def test_max_total_trials_counts_the_whole_study(tmp_path):
    argv = search_argv(tmp_path, "--study-name", "m", "--max-total-trials", "2", "--pruner", "none")
    train.main(argv)
    train.main(argv)  # already full: no trial more
    assert len(load(tmp_path, "m").trials) == 2


# ----------------------------------------------------------------------------------------- workers
@pytest.fixture(params=["sqlite", "postgresql"])
def storage_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'shared.db'}"
        return
    url = os.environ.get(POSTGRES_ENV)
    if not url:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true but {POSTGRES_ENV} is unset: .ci/run must start PostgreSQL with .ci/postgres.sh.")
        pytest.skip(f'No PostgreSQL server: set {POSTGRES_ENV} (e.g. {POSTGRES_ENV}="$(.ci/postgres.sh)").')
    yield url  # an unreachable server fails the test below, it is not skipped


def zoo_env(storage: str) -> dict[str, str]:
    """A subprocess's environment: the storage URL in ``SB3_PEMADDPG_STORAGE``, never in its argv."""
    return {**os.environ, optuna_storage.STORAGE_ENV: storage, "PYTHONPATH": str(REPO / "zoo"), "MPLBACKEND": "Agg"}


def worker(
    storage: str,
    study: str,
    log_folder: Path,
    total: int,
    steps: int = 300,
    own_trials: int | None = None,
    trials_folder: Path | None = None,
) -> subprocess.Popen:
    # A grid far larger than the budget: tiny networks for every trial, and never exhausted.
    taus = ",".join(f"{0.001 * (i + 1):.3f}" for i in range(50))
    budget = ["--max-total-trials", str(total)] if own_trials is None else ["--n-trials", str(own_trials)]
    keep = ["--optimization-log-path", str(trials_folder)] if trials_folder is not None else []
    argv = search_argv(
        log_folder,
        "--study-name",
        study,
        *budget,
        *keep,
        "--sampler",
        "grid",
        "--grid",
        f"tau={taus}",
        "--pruner",
        "none",
        "--n-evaluations",
        "1",
        "--num-threads",
        "1",
        "--heartbeat-interval",
        "1",
        "--heartbeat-grace-period",
        "4",
        "-params",
        "policy_kwargs:dict(net_arch=[16])",
        "batch_size:32",
        steps=steps,
    )
    return subprocess.Popen(
        [sys.executable, str(REPO / "zoo" / "train.py"), *argv],
        env=zoo_env(storage),
        cwd=log_folder,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def finish(process: subprocess.Popen) -> None:
    # No deadline of its own (a loaded machine is slow, not wrong): SAFETY_TIMEOUT_S only stops a hang.
    out, _ = process.communicate(timeout=SAFETY_TIMEOUT_S)
    assert process.returncode == 0, out[-3000:]


def unique_numbers(study: optuna.Study) -> list[int]:
    numbers = [t.number for t in study.get_trials(deepcopy=False)]
    assert sorted(numbers) == list(range(len(numbers))), numbers
    return numbers


@pytest.mark.slow
def test_two_worker_processes_share_one_study(storage_url, tmp_path):
    name = f"two_{uuid.uuid4().hex[:8]}"
    workers = [worker(storage_url, name, tmp_path, total=6) for _ in range(2)]
    try:
        for process in workers:
            finish(process)
        study = optuna.load_study(study_name=name, storage=storage_url)
        unique_numbers(study)
        done = [t for t in study.trials if t.state == TrialState.COMPLETE]
        # rl-zoo's --max-total-trials: workers that check the count at the same instant may each add one.
        assert 6 <= len(done) == len(study.trials) <= 7
        assert {t.user_attrs["worker"].split(":")[1] for t in done} == {str(p.pid) for p in workers}
    finally:
        for process in workers:
            process.kill()
        if storage_url.startswith("postgresql"):
            optuna.delete_study(study_name=name, storage=storage_url)


@pytest.mark.slow
def test_a_worker_killed_mid_trial_leaves_the_study_usable(storage_url, tmp_path, wait_until):
    name = f"kill_{uuid.uuid4().hex[:8]}"
    total = 5
    victim = worker(storage_url, name, tmp_path, total, steps=700, trials_folder=tmp_path / "victim")
    # The survivor runs two trials of its own, so the restarted worker surely finds work left.
    survivor = worker(storage_url, name, tmp_path, total, steps=700, own_trials=2)
    rejoined, running = None, []

    def victim_is_training() -> bool:
        # Its trial is RUNNING and the trial's evaluation callback has made its folder (training has begun).
        try:
            trials = optuna.load_study(study_name=name, storage=storage_url).get_trials(deepcopy=False)
        except KeyError:  # the study is not created yet
            return False
        running[:] = [
            t
            for t in trials
            if t.state == TrialState.RUNNING and t.user_attrs.get("worker", "").endswith(f":{victim.pid}")
        ]
        return bool(running) and (tmp_path / "victim" / f"trial_{running[0].number}").is_dir()

    try:
        wait_until(victim_is_training, victim, "a trial of the victim in training")
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=SAFETY_TIMEOUT_S)
        running = running[0]
        rejoined = worker(storage_url, name, tmp_path, total, steps=700)
        finish(survivor)
        finish(rejoined)

        study = optuna.load_study(study_name=name, storage=storage_url)
        trials = {t.number: t for t in study.get_trials(deepcopy=False)}
        unique_numbers(study)
        assert trials[running.number].state == TrialState.FAIL  # failed through the heartbeat
        retries = [t for t in trials.values() if t.system_attrs.get("failed_trial") == running.number]
        assert len(retries) == 1 and retries[0].state == TrialState.COMPLETE
        assert retries[0].params == trials[running.number].params  # the same trial, run again
        complete = [t for t in trials.values() if t.state == TrialState.COMPLETE]
        assert total <= len(complete) <= total + 1
        assert not [t for t in trials.values() if t.state == TrialState.RUNNING]
        assert len([t for t in complete if t.user_attrs["worker"].endswith(f":{survivor.pid}")]) == 2
        assert any(t.user_attrs["worker"].endswith(f":{rejoined.pid}") for t in complete), "the restart ran nothing"
    finally:
        for process in (victim, survivor, rejoined):
            if process is not None:
                process.kill()
        if storage_url.startswith("postgresql"):
            optuna.delete_study(study_name=name, storage=storage_url)


# ------------------------------------------------------------------------------------------- secrets
SECRET = "planted-Secret-7q"


def test_redaction_hides_every_url_password(monkeypatch):
    redact = commandline.redact_credentials
    assert redact("postgresql+psycopg2://optuna:pw@db:5432/o") == "postgresql+psycopg2://optuna:***@db:5432/o"
    command = f"train.py --storage postgresql://u:{SECRET}@h/db --x=mysql://a:b@{SECRET}@h/ -n 5"
    assert SECRET not in redact(command) and "--storage postgresql://u:***@h/db " in redact(command)
    for unchanged in ("sqlite:////tmp/x.db", "postgresql://u@h/db", "http://host:80/path"):
        assert redact(unchanged) == unchanged
    # --storage, else the environment variable, else the log folder's SQLite file.
    monkeypatch.delenv(optuna_storage.STORAGE_ENV, raising=False)
    assert optuna_storage.storage_url(None, "logs") == optuna_storage.default_storage_url("logs")
    monkeypatch.setenv(optuna_storage.STORAGE_ENV, "sqlite:///env.db")
    assert optuna_storage.storage_url(None, "logs") == "sqlite:///env.db"
    assert optuna_storage.storage_url("sqlite:///flag.db", "logs") == "sqlite:///flag.db"


@pytest.mark.slow
def test_the_storage_password_is_recorded_nowhere(storage_url, tmp_path, tmp_path_factory):
    """A search, a --trial-id run and a sensitivity study: no written file and no study attribute holds it."""
    if storage_url.startswith("postgresql"):
        # The test server trusts local connections, so any password works; given on the command line too.
        url = make_url(storage_url).set(password=SECRET).render_as_string(hide_password=False)
        on_command_line = ["--storage", url]
    else:
        # SQLite holds no password: the secret is in the path of a URL that only the environment gives.
        (tmp_path / SECRET).mkdir()
        url, on_command_line = f"sqlite:///{tmp_path / SECRET / 'study.db'}", []
    name = f"secret_{uuid.uuid4().hex[:8]}"
    logs = tmp_path / "logs"
    tiny = ["-params", "policy_kwargs:dict(net_arch=[16])", "batch_size:32", "learning_rate:0.0001"]
    train_py, sensitivity_py = str(REPO / "zoo" / "train.py"), str(REPO / "zoo" / "paper" / "sensitivity.py")
    commands = [
        [
            train_py,
            *search_argv(
                logs,
                *on_command_line,
                "--study-name",
                name,
                "--n-trials",
                "1",
                "--pruner",
                "none",
                "--optimization-log-path",
                str(logs / "trials"),
                *tiny,
            ),
        ],
        [
            train_py,
            "--algo",
            "maddpg",
            "--env",
            PROBE,
            "-n",
            "100",
            "-f",
            str(logs / "runs"),
            "--verbose",
            "0",
            "--eval-freq",
            "-1",
            "--eval-episodes",
            "1",
            *on_command_line,
            "--study-name",
            name,
            "--trial-id",
            "0",
        ],
        [
            sensitivity_py,
            "--algo",
            "maddpg",
            "--env",
            PROBE,
            "-n",
            "150",
            "--seeds",
            "0",
            "--params",
            "learning_rate",
            "--values",
            "learning_rate=0.0001",
            "--eval-episodes",
            "1",
            "--output",
            str(logs / "sensitivity"),
            "-f",
            str(logs),
            *on_command_line,
            "--study-name",
            f"{name}_sens",
            "--verbose",
            "1",
            *tiny,
        ],
    ]
    outputs = tmp_path_factory.mktemp("outputs")  # what the commands print, outside the folder grepped below
    try:
        for i, command in enumerate(commands):
            done = subprocess.run(
                [sys.executable, *command],
                env=zoo_env(url),
                cwd=tmp_path,
                capture_output=True,
                text=True,
                timeout=SAFETY_TIMEOUT_S,
            )
            (outputs / f"{i}.log").write_text(done.stdout + done.stderr)
            assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
            if on_command_line:  # printed logs: redacted (SQLite's path is no credential and may be printed)
                assert SECRET not in done.stdout + done.stderr
        assert (logs / "runs" / "maddpg" / f"{registry.env_name(PROBE)}_1" / "config.yml").is_file()
        assert (logs / "sensitivity" / "report.md").is_file() and (logs / "maddpg" / f"optuna_{name}").is_dir()
        written = [path for path in tmp_path.rglob("*") if path.is_file()]
        assert len(written) > 10
        leaks = [str(path) for path in written if SECRET.encode() in path.read_bytes()]
        assert leaks == []
        for study_name in (name, f"{name}_sens"):
            study = optuna.load_study(study_name=study_name, storage=url)
            attributes: list = [study.user_attrs]
            attributes += [a for t in study.get_trials(deepcopy=False) for a in (t.user_attrs, t.system_attrs)]
            assert SECRET not in json.dumps(attributes, default=str)
            assert "python" in study.user_attrs["command"]
    finally:
        if storage_url.startswith("postgresql"):
            for study_name in (name, f"{name}_sens"):
                try:
                    optuna.delete_study(study_name=study_name, storage=url)
                except KeyError:
                    pass


@pytest.mark.slow
def test_trial_id_keeps_the_studys_env_settings(tmp_path):
    """A study searched with --env-kwargs: --trial-id trains its trial on the same env (unless told otherwise)."""
    train.main(search_argv(tmp_path, "--study-name", "env", "--n-trials", "1", "--env-kwargs", "episode_length:3"))
    trial_argv = [
        *("--algo", "maddpg", "--env", PROBE, "-n", "60", "-f", str(tmp_path / "runs"), "--verbose", "0"),
        *("--eval-freq", "-1", "--eval-episodes", "2", "--study-name", "env", "--trial-id", "0"),
        *("--storage", optuna_storage.default_storage_url(str(tmp_path))),
    ]
    result = train.main(trial_argv)
    config = yaml.safe_load((result.run_dir / "config.yml").read_text())
    assert config["env_kwargs"] == {"episode_length": 3}
    assert result.completed
    again = train.main([*trial_argv, "--env-kwargs", "episode_length:2"])  # an explicit setting wins
    assert yaml.safe_load((again.run_dir / "config.yml").read_text())["env_kwargs"] == {"episode_length": 2}

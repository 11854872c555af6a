"""Write a run's trained actors as a policy file (``sb3_pemaddpg.common.policy_files``): the actors alone (about
1 MB for ``net_arch=[256, 256]``) and a JSON record of what they are, for committing a trained policy and
evaluating it without training.

Usage::

    python zoo/export_policy.py --algo pemaddpg -f logs --exp-id 1 -o pemaddpg.policy.zip   # <run>/export/
    python zoo/export_policy.py --algo pemaddpg -f logs -o logs/pemaddpg.policy.zip   # a path with a folder: as given
    python zoo/evaluate.py --model logs/pemaddpg.policy.zip -n 100    # algo, env and env settings from the file

``-o`` with a folder in it (``logs/p.policy.zip``, ``./p.policy.zip``, an absolute path) is written as given; a
bare file name goes under ``<run>/export/`` (the run it came from), never into the current folder, as for
``zoo/export.py``; ``.zip`` is added when missing. The file written is printed (``wrote <path>``, ``overwrote
<path>`` when it existed).

The record holds the algo, the task (a v1 run with task v2's settings is recorded as ``urban_inspection_v2``:
:func:`pemaddpg_zoo.model_files.canonical_task`), the env settings, seed, environment steps, the run's commit, the
run it came from and a run's ``vecnormalize.pkl`` statistics, if any. ``runs.load_model_file`` (used by
``evaluate.py``) loads it: the trained model's actions bit for bit, no training. A policy file holds tensors
and JSON only (no pickle).

:func:`export_policy` writes the older policy-only zip (SB3's zip less the optimizers' state and the target
networks, ~4.7 MB; the committed results before policy files), which ``zoo/export.py --model`` still reads.
"""

from __future__ import annotations

import argparse
import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch as th

from pemaddpg_zoo import commandline, registry, runs, snapshots
from pemaddpg_zoo.export import _vec_normalize_file
from pemaddpg_zoo.model_files import canonical_task, network_name, target_network_names
from pemaddpg_zoo.registry import get_algo
from pemaddpg_zoo.runs import POLICY_ONLY_ENTRY
from sb3_pemaddpg.common.policy_files import save_policy_file


def export_policy(model: Any, path: str | Path, info: dict[str, Any]) -> Path:
    """
    Write ``model`` as an older policy-only zip (``main`` writes policy files; ``zoo/export.py --model`` reads these).

    :param model: a trained SB3 model
    :param path: the zip to write (``.zip`` added when missing)
    :param info: recorded in the zip (``algo``, ``env``, ``env_kwargs``, where it came from)
    :return: the zip written
    """
    path = Path(path)
    path = path if path.suffix == ".zip" else path.with_name(path.name + ".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    full = path.with_name(path.name + ".full")
    model.save(full)  # SB3 writes ``full`` exactly (it has a suffix)
    state_dicts, _ = model._get_torch_save_params()
    dropped = {f"{name}.pth" for name in state_dicts if "optimizer" in name}
    policy_weights = model.policy.state_dict()
    targets = target_network_names(policy_weights)
    online_weights = {key: value for key, value in policy_weights.items() if network_name(key) not in targets}
    try:
        with zipfile.ZipFile(full) as source, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as target:
            for item in source.infolist():
                if item.filename == "policy.pth":
                    buffer = io.BytesIO()
                    th.save(online_weights, buffer)
                    target.writestr(item, buffer.getvalue())
                elif item.filename not in dropped:
                    target.writestr(item, source.read(item.filename))
            record = {**info, "dropped": sorted(dropped), "dropped_networks": sorted(targets)}
            target.writestr(POLICY_ONLY_ENTRY, json.dumps(record, indent=2))
    finally:
        full.unlink(missing_ok=True)
    return path


def export_policy_file(trained: runs.TrainedRun, algo: str, env_id: str, output: str | Path, label: str = "") -> Path:
    """
    Write a run's model as a policy file.

    :param trained: the run and its loaded model (:func:`runs.load_trained_run`)
    :param algo: the ``--algo`` that trained it
    :param env_id: the env id the run trained on
    :param output: the file to write (``.zip`` added when missing)
    :param label: recorded, e.g. ``"best of 3 seeds"``
    :return: the file written
    """
    model, config = trained.model, trained.config
    env, env_kwargs = canonical_task(env_id, config.get("env_kwargs"))
    steps = int(model.num_timesteps)
    if get_algo(algo).env_kind == "agents":  # SB3 counts agent transitions there; every run file counts env steps
        probe = registry.make_env_fn(env, env_kwargs)()
        steps //= len(probe.possible_agents)
        probe.close()
    vec_normalize = None
    statistics = _vec_normalize_file(trained.run_dir, env_id)
    if statistics is not None:
        with open(statistics, "rb") as file:  # SB3's VecNormalize.save (a pickle: the run's own file)
            vec_normalize = pickle.load(file)
    record: dict[str, Any] = {
        "algo": algo,
        "env": env,
        "env_kwargs": env_kwargs,
        "seed": config.get("seed"),
        "steps": steps,
        "label": label,
        "source": {
            "run_dir": str(trained.run_dir),
            "model": trained.model_name,
            "selected": snapshots.selection_record(trained.selected),
            "trained_as": {"env": env_id, "env_kwargs": config.get("env_kwargs") or {}},
        },
    }
    if config.get("git_commit"):  # the code that trained it (else save_policy_file records HEAD)
        record["commit"] = config["git_commit"]
    return save_policy_file(model, output, record, vec_normalize=vec_normalize)


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help=f"one of {sorted(registry.ALGOS)}")
    runs.add_run_arguments(parser, default_env=registry.DEFAULT_ENV)
    parser.add_argument(
        "-o",
        "--output",
        type=str,
        required=True,
        help="the policy file to write (.policy.zip): a path with a folder as given, a bare file name under "
        f"<run>/{commandline.EXPORT_DIR}/",
    )
    parser.add_argument("--label", type=str, default="", help="recorded in the file, e.g. 'best of 3 seeds'")
    args = parser.parse_args(argv)
    get_algo(args.algo)
    trained = runs.load_trained_run(args, "cpu")
    output = commandline.output_path(args.output, trained.run_dir, ".zip")
    how = commandline.written_how(output)
    path = export_policy_file(trained, args.algo, args.env, output, args.label)
    full_size = (trained.run_dir / trained.model_name).stat().st_size
    print(f"Exported the policy ({path.stat().st_size / 1e6:.2f} MB; the full model {full_size / 1e6:.2f} MB)")
    print(f"{how} {path}")
    return path

"""Write a run's model as a small policy-only zip: the networks, without the optimizers' state or any buffer, for
committing a trained model and evaluating it without training.

rl_zoo3 saves full models only.

Usage::

    python zoo/export_policy.py --algo pemaddpg --env urban_inspection_v1 -f logs --exp-id 1 -o results/pemaddpg.zip
    python zoo/evaluate.py --model results/pemaddpg.zip -n 100          # algo, env and env settings from the zip

The zip is SB3's format (``model.save``) less the optimizers' ``.pth`` entries and the target networks' weights
(``*_target``, read only by training; loading copies the online networks into them), plus ``zoo_policy_only.json``
(algo, env, env kwargs, the run it came from). SB3's ``load`` refuses it (it expects every network and the
optimizers' state); ``runs.load_model_file`` (used by ``evaluate.py``) loads it: same actions as the full model, no
training.
Like every model zip it is a pickle: load only files you trust.
"""

from __future__ import annotations

import argparse
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import torch as th

from pemaddpg_zoo import registry, runs, snapshots
from pemaddpg_zoo.model_files import network_name, target_network_names
from pemaddpg_zoo.registry import get_algo
from pemaddpg_zoo.runs import POLICY_ONLY_ENTRY


def export_policy(model: Any, path: str | Path, info: dict[str, Any]) -> Path:
    """
    Write ``model`` as a policy-only zip.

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


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help=f"one of {sorted(registry.ALGOS)}")
    runs.add_run_arguments(parser, default_env=registry.DEFAULT_ENV)
    parser.add_argument("-o", "--output", type=str, required=True, help="the policy-only zip to write")
    parser.add_argument("--label", type=str, default="", help="recorded in the zip, e.g. 'best of 3 seeds'")
    args = parser.parse_args(argv)
    get_algo(args.algo)
    trained = runs.load_trained_run(args, "cpu")
    run_dir, model, config = trained.run_dir, trained.model, trained.config
    info = {
        "algo": args.algo,
        "env": args.env,
        "env_kwargs": config.get("env_kwargs") or {},
        "run_dir": str(run_dir),
        "model": trained.model_name,
        "selected": snapshots.selection_record(trained.selected),
        "num_timesteps": int(model.num_timesteps),
        "seed": config.get("seed"),
        "git_commit": config.get("git_commit"),
        "label": args.label,
    }
    path = export_policy(model, args.output, info)
    full_size = (run_dir / info["model"]).stat().st_size
    print(f"Wrote {path} ({path.stat().st_size / 1e6:.2f} MB; the full model {full_size / 1e6:.2f} MB)")
    return path

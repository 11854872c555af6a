"""Convert the committed policy-only zips of results/learning_v1/policies/ to policy files
(``sb3_pemaddpg.common.policy_files``: the actors and a JSON record, ~1 MB instead of ~9.5-9.9 MB), each with a
short model card ``<name>.md``. The zips left the tracked tree after commit 329b29d; to rerun this, restore them
first: ``git checkout 329b29d -- results/learning_v1/policies/`` (then remove them again).

    python results/learning_v1/scripts/convert_policies.py          # writes <name>.policy.zip and <name>.md

A v1 run with task v2's settings is recorded as the v2 run it is (``model_files.canonical_task``). Each file is
checked to give its zip's actions on 256 observations before it is kept; ``tests/test_policy_files.py`` (slow)
checks it again and replays the first 2 episodes of its reported evaluation where their CSV was committed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from pemaddpg_zoo import model_files, runs
from sb3_pemaddpg.common.policy_files import load_policy_file, save_policy_file

ROOT = Path(__file__).resolve().parents[3]
RESULTS = ROOT / "results" / "learning_v1"
POLICIES = RESULTS / "policies"

#: Each zip's reported evaluation: the README section, the file its metrics were read from (an evaluation
#: summary, or the v1 study's summary.json with the run's row), its per-episode CSV when committed, and a note.
REPORTED: dict[str, dict[str, Any]] = {
    "pemaddpg_from_scratch_best_of_3_seeds": {
        "section": "The 3-seed study (twin critics): 3 seeds x 100 000 steps per algorithm",
        "summary": "study_v1/summary.json",
        "note": "Replayed at commit fd3e003 (README, 'Who fails'): MCR 59 %, OAR 63 % (the study's 61 % was read "
        "before later env changes).",
    },
    "maddpg_from_scratch_best_of_3_seeds": {
        "section": "The 3-seed study (twin critics): 3 seeds x 100 000 steps per algorithm",
        "summary": "study_v1/summary.json",
    },
    "pemaddpg_matd3_from_scratch_60k": {
        "section": "From scratch with twin critics (MATD3): PE-MADDPG pilot, seed 0, 100 000 steps",
        "summary": "from_scratch_matd3_pilot/pemaddpg/checkpoint_60000_eval/eval_metrics.json",
        "episodes": "from_scratch_matd3_pilot/pemaddpg/checkpoint_60000_eval/eval_episodes.csv",
    },
    "pemaddpg_speed_control_best_of_3_seeds": {
        "section": '`speed_control="speed"` pilot: PE-MADDPG seed 2 from scratch, 100 000 steps (84 %, selected 92 %)',
        "summary": "speed_pilot/pemaddpg_seed2/selected_MCR_80k.eval_summary.json",
        "episodes": "speed_pilot/pemaddpg_seed2/selected_MCR_80k.eval_episodes.csv",
    },
    "pemaddpg_warm_start_best_of_3_seeds": {
        "section": "Warm start, queried anchor at alpha 1.0, speed command: 3 seeds per algorithm, 15 000 steps "
        "(PE-MADDPG 97, 97, 96 %)",
        "summary": "warm_start_query_alpha1/pemaddpg_seed1/final.eval_summary.json",
        "episodes": "warm_start_query_alpha1/pemaddpg_seed1/final.eval_episodes.csv",
    },
    "maddpg_warm_start_best_of_3_seeds": {
        "section": "Warm start, queried anchor at alpha 1.0, speed command: 3 seeds per algorithm, 15 000 steps "
        "(PE-MADDPG 97, 97, 96 %)",
        "summary": "warm_start_query_alpha1/maddpg_seed2/final.eval_summary.json",
        "episodes": "warm_start_query_alpha1/maddpg_seed2/final.eval_episodes.csv",
        "note": "On today's code its first 2 recorded episodes replay differently, with the zip as with this file "
        "(tests/test_policy_files.py, DRIFTED): the drift is not the conversion's.",
    },
    "pemaddpg_v2_from_scratch_best_of_3_seeds": {
        "section": "Task v2 / From scratch: PE-MADDPG 3 seeds x 150 000 steps",
        "summary": "pilot_closing/pemaddpg_seed2/final_150k.eval_summary.json",
        "episodes": "pilot_closing/pemaddpg_seed2/final_150k.eval_episodes.csv",
    },
    "maddpg_v2_from_scratch_best_of_3_seeds": {
        "section": "MADDPG from scratch on v2: 65, 22, 85 % against PE-MADDPG's 75, 70, 96 %",
        "summary": "pilot_closing/maddpg_seed2_v2/final_150k.eval_summary.json",
        "episodes": "pilot_closing/maddpg_seed2_v2/final_150k.eval_episodes.csv",
        "note": "On today's code its first 2 recorded episodes replay differently, with the zip as with this file "
        "(tests/test_policy_files.py, DRIFTED): the drift is not the conversion's.",
    },
    "pemaddpg_v2_warm_start_best_of_3_seeds": {
        "section": "Task v2 / Warm start: PE-MADDPG and MADDPG 3 seeds x 15 000 steps",
        "summary": "warm_start_query_closing/pemaddpg_seed2/final.eval_summary.json",
        "episodes": "warm_start_query_closing/pemaddpg_seed2/final.eval_episodes.csv",
        "note": "On today's code its first 2 recorded episodes replay differently, with the zip as with this file "
        "(tests/test_policy_files.py, DRIFTED): the drift is not the conversion's.",
    },
    "maddpg_v2_warm_start_best_of_3_seeds": {
        "section": "Task v2 / Warm start: PE-MADDPG and MADDPG 3 seeds x 15 000 steps",
        "summary": "warm_start_query_closing/maddpg_seed2/final.eval_summary.json",
        "episodes": "warm_start_query_closing/maddpg_seed2/final.eval_episodes.csv",
        "note": "On today's code its first 2 recorded episodes replay differently, with the zip as with this file "
        "(tests/test_policy_files.py, DRIFTED): the drift is not the conversion's.",
    },
}
END_COUNTS = ("success", "building", "uav", "floor", "ceiling", "wall", "timeout")


def reported_metrics(name: str, info: dict[str, Any]) -> dict[str, Any]:
    """The reported row of a zip: its evaluation's aggregate, or the study's row of its run."""
    summary = json.loads((RESULTS / REPORTED[name]["summary"]).read_text())
    if "runs" in summary:  # the v1 study: one row per run, no per-episode file
        (row,) = [r for r in summary["runs"] if r["algo"] == info["algo"] and r["seed"] == info["seed"]]
        return row
    if summary.get("run_dir") and not summary["run_dir"].endswith(info["run_dir"]):
        raise ValueError(f"{name}: {REPORTED[name]['summary']} evaluated {summary['run_dir']}, not {info['run_dir']}")
    return summary["aggregate"]


def metrics_line(metrics: dict[str, Any]) -> str:
    cells = [f"{key} {metrics[key]:.1f} %" for key in ("MCR", "OAR", "BVR", "FKR") if key in metrics]
    if metrics.get("FT") is not None:
        cells.append(f"FT {metrics['FT']:.0f} steps")
    ends = [f"{end} {int(metrics[f'end_{end}'])}" for end in END_COUNTS if metrics.get(f"end_{end}")]
    return ", ".join(cells) + (f" (end causes: {', '.join(ends)})" if ends else "")


def model_card(name: str, record: dict[str, Any], metrics: dict[str, Any], zip_size: int, size: int) -> str:
    source, reported = record["source"], REPORTED[name]
    kwargs = record["policy_kwargs"]
    trained_as = source["trained_as"]
    as_v1 = trained_as["env"] != record["env"]
    selected = source.get("selected")
    if selected:
        which = f"the snapshot selected on validation MCR ({selected['steps']} steps)"
    elif source["model"] == "best_model.zip":
        which = "the best validation model (best_model.zip)"
    else:
        which = f"the final model ({source['model']})"
    lines = [
        f"# {name}",
        "",
        f"- File: `{name}.policy.zip` ({size / 1e6:.2f} MB; the actors and a JSON record, "
        f"`sb3_pemaddpg.common.policy_files`), converted from `{name}.zip` ({zip_size / 1e6:.2f} MB) by "
        "`scripts/convert_policies.py`.",
        f"- Algorithm: {record['algorithm']} (`--algo {record['algo']}`), {record['policy_class'].rsplit('.', 1)[1]}, "
        f"net_arch {kwargs['net_arch']}, {'twin critics' if kwargs['n_critics'] == 2 else 'one critic'}.",
        f"- Task: `{record['env']}`, env settings `{record['env_kwargs']}`"
        + (
            f" (trained as `{trained_as['env']}` with `{trained_as['env_kwargs']}`: the same episodes)."
            if as_v1
            else "."
        ),
        f"- Seed {record['seed']}, {record['steps']} environment steps, model: {which}; label: {record.get('label')}.",
        f"- Trained at commit `{record['commit']}`; run `{source['run_dir']}`.",
        f'- Reported (README, section "{reported["section"]}"; the 100 dev seeds 1000000-1000099): '
        f"{metrics_line(metrics)}.",
    ]
    if reported.get("note"):
        lines.append(f"- {reported['note']}")
    lines += [
        f"- Per-episode record: `{reported['episodes']}`." if reported.get("episodes") else "- No per-episode record.",
        f"- Play it: `python zoo/evaluate.py --model results/learning_v1/policies/{name}.policy.zip -n 100`.",
        "",
    ]
    return "\n".join(lines)


def convert(zip_path: Path) -> Path:
    name = zip_path.stem
    info = model_files.read_model_file_info(zip_path)
    if info is None or name not in REPORTED:
        raise ValueError(f"{zip_path}: not a policy-only zip this script knows")
    model = runs.load_model_file(zip_path, info["algo"], device="cpu")
    env, env_kwargs = model_files.canonical_task(info["env"], info["env_kwargs"])
    reported = REPORTED[name]
    record = {
        "algo": info["algo"],
        "env": env,
        "env_kwargs": env_kwargs,
        "seed": info["seed"],
        "steps": int(info["num_timesteps"]),
        "commit": info["git_commit"],
        "label": info.get("label", ""),
        "source": {
            "converted_from": f"results/learning_v1/policies/{zip_path.name}",
            "run_dir": info["run_dir"],
            "model": info["model"],
            "selected": info.get("selected"),
            "trained_as": {"env": info["env"], "env_kwargs": info["env_kwargs"]},
            "readme_section": reported["section"],
            "reported_evaluation": f"results/learning_v1/{reported['summary']}",
            "reported_episodes": f"results/learning_v1/{reported['episodes']}" if reported.get("episodes") else None,
        },
    }
    path = save_policy_file(model, POLICIES / f"{name}.policy.zip", record)
    loaded = load_policy_file(path)
    low, high = np.clip(model.observation_space.low, -3, 3), np.clip(model.observation_space.high, -3, 3)
    obs = np.random.default_rng(0).uniform(low, high, (256, *low.shape)).astype(np.float32)
    if not np.array_equal(loaded.predict(obs)[0], model.predict(obs, deterministic=True)[0]):
        path.unlink()
        raise AssertionError(f"{path} does not give {zip_path.name}'s actions")
    card = model_card(name, loaded.record, reported_metrics(name, info), zip_path.stat().st_size, path.stat().st_size)
    (POLICIES / f"{name}.md").write_text(card)
    return path


def main() -> None:
    th.set_num_threads(1)
    zips = sorted(p for p in POLICIES.glob("*.zip") if not p.name.endswith(".policy.zip"))
    for zip_path in zips:
        path = convert(zip_path)
        sizes = f"{zip_path.stat().st_size / 1e6:.2f} MB -> {path.stat().st_size / 1e6:.2f} MB"
        print(f"{zip_path.name} -> {path.name} ({sizes})")
    if not zips:
        sys.exit(f"no zips under {POLICIES}")


if __name__ == "__main__":
    main()

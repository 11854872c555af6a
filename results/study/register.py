"""The study's run register rows (``results/study/RUNS.md``), read from the study's run folders.

One row per run folder that ``compare.py`` has started under ``<study>/runs/base/<algo>/seed_<seed>/``, in the order
the runs started: its start (the folder's ``compare_budget.json``, written before the run trains), the steps of its
last checkpoint or of its end, its end (``training_complete.json``) and its status (a run with neither an end nor
a live ``train.py`` was stopped). The commit is the worktree's.

    python results/study/register.py /work/wt-study/logs/study  # prints the table's rows
"""

from __future__ import annotations

import argparse
import json
import subprocess
from datetime import datetime, timezone
from pathlib import Path

from pemaddpg_zoo.runs import find_run_dir
from sb3_pemaddpg.common.checkpoints import checkpoint_steps, list_checkpoints


def _utc(path: Path) -> str:
    return datetime.fromtimestamp(path.stat().st_mtime, tz=timezone.utc).strftime("%Y-%m-%d %H:%M")


def _steps(n: int) -> str:
    return f"{n:,}".replace(",", " ")


def _is_training(seed_dir: Path) -> bool:
    # a live train.py of this run has its -f folder (the seed folder) on its command line
    needle = str(seed_dir).encode()
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if needle in cmdline.read_bytes():
                return True
        except OSError:  # the process ended while we looked
            continue
    return False


def _latest_checkpoint_steps(run: Path) -> int:
    checkpoints = list_checkpoints(run / "checkpoints")
    return checkpoint_steps(checkpoints[-1]) if checkpoints else 0


def register_rows(study: Path) -> list[str]:
    """The register's rows, one per started run, oldest first.

    :param study: the study's ``--output-dir``
    :return: markdown table rows ``| # | arm | training seed | commit | started | ended | steps | status |``
    """
    commit = subprocess.run(
        ["git", "-C", str(study), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    started = sorted(study.glob("runs/base/*/seed_*/compare_budget.json"), key=lambda p: p.stat().st_mtime)
    rows = []
    for number, budget_file in enumerate(started, 1):
        seed_dir = budget_file.parent
        algo, seed = seed_dir.parent.name, seed_dir.name.removeprefix("seed_")
        try:  # the latest run folder by rl-zoo numbering (the one compare.py trains or resumes)
            run: Path | None = find_run_dir(str(seed_dir), algo, json.loads(budget_file.read_text())["env"])
        except FileNotFoundError:
            run = None
        complete = run / "training_complete.json" if run else None
        if complete is not None and complete.exists():
            steps, ended = json.loads(complete.read_text())["num_timesteps"], _utc(complete)
            status = "read on dev" if (seed_dir / "eval").is_dir() else "trained, not read"
        else:
            steps, ended = (_latest_checkpoint_steps(run) if run else 0), ""
            training = _is_training(seed_dir)
            if run is not None and (run / "checkpoints").is_dir():
                state = "training" if training else "stopped (resumes from its checkpoint)"
                status = f"{state}, last checkpoint {_steps(steps)}"
            else:  # on-policy runs (MAPPO) write no checkpoints: an interrupted one is retrained from zero
                status = "training, no checkpoints" if training else "stopped, no checkpoints (retrained from zero)"
        start = _utc(budget_file)
        rows.append(f"| {number} | {algo} | {seed} | {commit} | {start} | {ended} | {_steps(steps)} | {status} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=Path, help="the study's --output-dir")
    print("\n".join(register_rows(parser.parse_args().study)))


if __name__ == "__main__":
    main()

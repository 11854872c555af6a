"""A golden training run of the zoo's front-end: refactors of the zoo must not change a trained parameter.

``zoo/train.py`` trains PE-MADDPG and MADDPG for 2 000 steps on task v2 (seed 0, one torch thread, a small
network, no evaluation during training); the trained parameters must hash to the values recorded in
``tests/fixtures/golden_training.json`` when torch is the recorded version (bit for bit: the same seeds, the
same env steps, the same updates in the same order), and stay within float32 round-off of the recorded
parameter sums otherwise. Record them again only for a change that is meant to change training:
``python tests/test_golden_training.py --write``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

GOLDEN = Path(__file__).parent / "fixtures" / "golden_training.json"
ALGOS = ("pemaddpg", "maddpg")


def golden_argv(algo: str, log_folder: Path) -> list[str]:
    """The command line of the golden run of ``algo``."""
    return [
        "--algo",
        algo,
        "--env",
        "urban_inspection_v2",
        "-n",
        "2000",
        "--seed",
        "0",
        "--num-threads",
        "1",
        "--eval-freq",
        "0",
        "--eval-episodes",
        "2",
        "--checkpoint-freq",
        "1000",
        "-f",
        str(log_folder),
        "--verbose",
        "0",
        "-params",
        "learning_starts:1000",
        "policy_kwargs:dict(net_arch=[32, 32])",
        "--env-kwargs",
        "max_steps:300",
    ]


def trained_parameters(algo: str, log_folder: Path) -> dict[str, np.ndarray]:
    """Train the golden run of ``algo`` and return its policy's parameters (state-dict order)."""
    from pemaddpg_zoo.train import main

    result = main(golden_argv(algo, log_folder))
    assert result.completed
    return {name: value.detach().cpu().numpy().copy() for name, value in result.model.policy.state_dict().items()}


def fingerprint(parameters: dict[str, np.ndarray]) -> dict:
    """A sha256 over every parameter's name and float32 bytes, and the float64 sum of each parameter."""
    digest = hashlib.sha256()
    for name, value in parameters.items():
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(value, dtype=np.float32).tobytes())
    return {
        "sha256": digest.hexdigest(),
        "sums": {name: float(np.asarray(value, dtype=np.float64).sum()) for name, value in parameters.items()},
    }


@pytest.mark.parametrize("algo", ALGOS)
def test_golden_training_run_is_unchanged(algo, tmp_path):
    golden = json.loads(GOLDEN.read_text())
    recorded = golden["runs"][algo]
    measured = fingerprint(trained_parameters(algo, tmp_path))
    assert measured["sums"].keys() == recorded["sums"].keys()
    if torch.__version__ == golden["torch"]:
        assert measured["sha256"] == recorded["sha256"], "the golden training run's parameters changed"
    else:  # another torch may order float sums differently: the same training within round-off
        for name, value in recorded["sums"].items():
            assert measured["sums"][name] == pytest.approx(value, rel=1e-4, abs=1e-4), name


def write_golden(log_folder: Path) -> None:
    """Record the golden fingerprints with this machine's torch."""
    import platform

    runs = {algo: fingerprint(trained_parameters(algo, log_folder / algo)) for algo in ALGOS}
    record = {"torch": torch.__version__, "machine": platform.processor() or platform.machine(), "runs": runs}
    GOLDEN.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    import tempfile

    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_golden_training.py --write")
    with tempfile.TemporaryDirectory() as folder:
        write_golden(Path(folder))

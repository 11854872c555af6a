"""v0 stays bit-identical: a seeded rollout's observations, rewards and states, recorded before v1 existed.

Bit-identical is a statement about one set of floating-point kernels: numpy picks its float64 ``sin``/``cos``
kernels by CPU at import, and its AVX-512 ones round differently from the AVX2 ones the digest was recorded
with (measured: the hash differs on an AVX-512 machine and matches once ``NPY_DISABLE_CPU_FEATURES`` turns
the AVX-512 targets off). So the rollout runs in a subprocess with those targets off: the same kernels on
every x86-64 machine with AVX2.
"""

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from urban_uav import ScriptedPlanner, urban_inspection_v0

# Recorded on commit 3e74963 (before urban_inspection_v1 and the new metric definitions), with AVX2 kernels.
ROLLOUT_SHA256 = "0b195fa4bdc5803ecfda6094ea17731999a28e82c9e9326490d1088bbba555f0"
SEED3_RETURNS = {"leader": 186.9286344255651, "follower_0": 69.53363724128747, "follower_1": 67.49826686739958}


def mixed_rollout_digest() -> str:
    # Planner actions with every third step random: crosses turns, climbs, and (for some seeds) failures.
    digest = hashlib.sha256()
    env = urban_inspection_v0.parallel_env(n_followers=3)
    planner = ScriptedPlanner(env)
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        t = 0
        while env.agents and t < 150:
            acts = planner.act(obs)
            if t % 3 == 0:
                acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in acts}
            obs, rewards, _, _, _ = env.step(acts)
            for a in env.possible_agents:
                if a in obs:
                    digest.update(np.asarray(obs[a], np.float32).tobytes())
                    digest.update(np.float64(rewards[a]).tobytes())
            digest.update(np.asarray(env.state(), np.float32).tobytes())
            t += 1
    return digest.hexdigest()


def planner_episode() -> dict:
    env = urban_inspection_v0.parallel_env()
    planner = ScriptedPlanner(env)
    obs, _ = env.reset(seed=3)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        obs, rewards, _, _, infos = env.step(planner.act(obs))
        for a, r in rewards.items():
            returns[a] += r
    m = infos["leader"]["episode_metrics"]
    return {"returns": returns, "FT": m["FT"], "MCR": m["MCR"], "FD": m["FD"]}


def cpu_info() -> tuple[dict, list]:
    """numpy's CPU features and dispatch targets (``numpy._core`` from numpy 2, ``numpy.core`` before)."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    return umath.__cpu_features__, umath.__cpu_dispatch__


def avx512_targets() -> list[str]:
    """numpy's dispatch targets above AVX2 on this machine (names differ between numpy versions)."""
    return [name for name in cpu_info()[1] if name.startswith("AVX512") or name == "X86_V4"]


def without_avx512() -> dict:
    """The environment of a subprocess whose numpy runs without its AVX-512 kernels."""
    return {**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(avx512_targets())}


@pytest.fixture(scope="module")
def recorded_kernels_run() -> dict:
    if not cpu_info()[0].get("AVX2"):
        pytest.skip("the digest was recorded with numpy's AVX2 kernels; this CPU has no AVX2")
    done = subprocess.run([sys.executable, __file__], env=without_avx512(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_v0_mixed_rollout_hash_is_unchanged(recorded_kernels_run):
    assert recorded_kernels_run["digest"] == ROLLOUT_SHA256


def test_v0_planner_episode_returns_are_unchanged(recorded_kernels_run):
    episode = recorded_kernels_run["planner"]
    assert episode["returns"] == SEED3_RETURNS  # exact: same floats, same order of additions (JSON keeps them)
    assert episode["FT"] == 226.0 and episode["MCR"] == 1.0 and episode["FD"] == 972.9059154414584


def test_the_subprocess_runs_without_the_avx512_kernels():
    # The premise of the two tests above: the variable reaches numpy in the subprocess.
    code = f"import sys; sys.path.insert(0, {os.path.dirname(__file__)!r}); import test_env_v0_golden as t; "
    code += "features = t.cpu_info()[0]; print(any(features[name] for name in t.avx512_targets()))"
    command = [sys.executable, "-c", code]
    done = subprocess.run(command, env=without_avx512(), capture_output=True, text=True, timeout=120)
    assert done.stdout.strip() == "False", done.stderr


if __name__ == "__main__":
    print(json.dumps({"digest": mixed_rollout_digest(), "planner": planner_episode()}))

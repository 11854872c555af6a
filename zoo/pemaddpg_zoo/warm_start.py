"""``train.py --warm-start``: record a demonstrator's joint transitions in the training task, clone the actors,
warm the critics up, then train with an anchor to the demonstrator (``model.warm_start``); its flags, the
checks that refuse what cannot warm-start, and the demonstrator a resumed run gets back.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from pemaddpg_zoo import registry, runs


@dataclass(frozen=True)
class WarmStartSettings:
    """
    A warm start from a demonstrator (``model.warm_start``): record its joint transitions in the training
    task, clone the actors, warm the critics up, then train with an anchor to it.

    :param demonstrator: a name of :data:`~pemaddpg_zoo.registry.DEMONSTRATORS` (``planner``)
    :param n_transitions: joint transitions recorded
    :param demonstration_noise: std of the Gaussian noise on the demonstrator's normalized actions while
        recording (DART; 0: none)
    :param bc_steps: behaviour-cloning steps
    :param critic_warmup_steps: critic steps on the demonstrations before any actor update
    :param anchor_alpha: the anchor's alpha (TD3+BC)
    :param anchor_decay_steps: the anchor's weight falls from 1 to 0 over this many updates (``None``: stays 1)
    :param copy_to_replay: also copy the demonstrations into the replay buffer
    :param query_demonstrator: the anchor queries the demonstrator on the replay batch's observations instead
        of regressing onto recorded demonstrations
    """

    demonstrator: str
    n_transitions: int = 10_000
    demonstration_noise: float = 0.0
    bc_steps: int = 5_000
    critic_warmup_steps: int = 5_000
    anchor_alpha: float = 2.5
    anchor_decay_steps: int | None = None
    copy_to_replay: bool = True
    query_demonstrator: bool = False

    def check(self, algo: str, spec: registry.AlgoSpec, continues: bool = False) -> None:
        """
        Refuse what cannot warm-start.

        :param algo: the algorithm's name
        :param spec: its registry entry
        :param continues: the training continues a model (``-i`` or ``--resume``)
        """
        if self.demonstrator not in registry.DEMONSTRATORS:
            raise ValueError(
                f"--warm-start {self.demonstrator!r}: known demonstrators {sorted(registry.DEMONSTRATORS)}."
            )
        if not hasattr(spec.cls, "warm_start"):
            able = sorted(name for name, entry in registry.ALGOS.items() if hasattr(entry.cls, "warm_start"))
            raise ValueError(f"--warm-start: {algo} ({spec.cls.__name__}) cannot warm-start; use one of {able}.")
        if continues:
            raise ValueError("--warm-start starts a new training: it cannot go with -i or --resume.")
        if self.n_transitions < 1:
            raise ValueError(f"--demo-transitions must be >= 1, got {self.n_transitions}.")
        if not self.demonstration_noise >= 0:
            raise ValueError(f"--demo-noise must be >= 0, got {self.demonstration_noise}.")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> WarmStartSettings | None:
        """The settings of :func:`add_warm_start_arguments`' flags (``None`` without ``--warm-start``)."""
        if not args.warm_start:
            return None
        return cls(
            demonstrator=args.warm_start,
            n_transitions=args.demo_transitions,
            demonstration_noise=args.demo_noise,
            bc_steps=args.bc_steps,
            critic_warmup_steps=args.critic_warmup_steps,
            anchor_alpha=args.anchor_alpha,
            anchor_decay_steps=args.anchor_decay_steps,
            copy_to_replay=not args.no_demo_copy,
            query_demonstrator=args.query_demonstrator,
        )


def warm_start(
    model: BaseAlgorithm,
    demonstrator: Any,
    settings: WarmStartSettings,
    spec: registry.AlgoSpec,
    env_fn: Callable,
    n_envs: int,
    seed: int,
    verbose: int = 0,
) -> dict[str, Any]:
    """
    ``model.warm_start`` from ``demonstrator``, recorded in its own env copies (no Monitor: the training's
    files hold its own episodes only).

    :param model: the new model
    :param demonstrator: the demonstrator built for the task (``registry.DEMONSTRATORS[name](env_fn)``)
    :param settings: the warm start's settings
    :param spec: the algorithm's registry entry
    :param env_fn: builds the training task
    :param n_envs: env copies to record in
    :param seed: the recording's seed
    :param verbose: 1 says how long it took
    :return: what ``config.yml`` records
    """
    from sb3_pemaddpg.common.demonstrations import collect_demonstrations

    demo_env = registry.make_vec_env_for(spec, env_fn, n_envs, seed=seed)
    try:
        demonstrations = collect_demonstrations(
            demo_env, demonstrator, settings.n_transitions, seed=seed, noise_std=settings.demonstration_noise
        )
    finally:
        demo_env.close()
    recorded = {key: value for key, value in asdict(settings).items() if key != "demonstrator"}
    start = time.perf_counter()
    # The recording's settings (used above) and query_demonstrator (passed as the demonstrator) are not
    # model.warm_start's keywords.
    not_keywords = ("n_transitions", "demonstration_noise", "query_demonstrator")
    model.warm_start(
        demonstrations,
        anchor_demonstrator=demonstrator if settings.query_demonstrator else None,
        **{k: v for k, v in recorded.items() if k not in not_keywords},
    )
    if verbose > 0:
        print(
            f"Warm start from the {settings.demonstrator} ({settings.n_transitions} transitions) in "
            f"{time.perf_counter() - start:.1f} s"
        )
    # The demonstrations' env steps are not in the step counter (-n counts the learner's own steps).
    return {"demonstrator": settings.demonstrator, "seed": seed, **recorded}


def reattach_demonstrator(model: BaseAlgorithm, config: dict[str, Any] | None, env_fn: Callable) -> None:
    """A resumed model warm-started with ``--query-demonstrator`` gets its demonstrator back (it is not saved)."""
    if not getattr(model, "query_demonstrator", False) or model.anchor_demonstrator is not None:
        return
    name = ((config or {}).get("warm_start") or {}).get("demonstrator")
    if name not in registry.DEMONSTRATORS:
        raise ValueError(
            "The model queries a demonstrator in its anchor (--query-demonstrator), and its run's config.yml names "
            f"none this zoo knows ({name!r}; known: {sorted(registry.DEMONSTRATORS)})."
        )
    model.anchor_demonstrator = registry.DEMONSTRATORS[name](env_fn)


def restore_demonstrations(model: BaseAlgorithm, run_dir: Path, verbose: int = 0) -> None:
    """
    ``-i`` of a warm-started model whose anchor is on: load the demonstrations its run saved (beside the model,
    or beside its replay buffer, which ``load_replay_buffer`` read already).

    :param model: the loaded model
    :param run_dir: the folder of the trained agent's model file
    :param verbose: 1 says what was loaded
    :raises FileNotFoundError: the anchor needs demonstrations that the run folder does not hold
    """
    if not getattr(model, "anchor_active", False) or getattr(model, "query_demonstrator", False):
        return
    if model.demonstration_buffer is not None:  # type: ignore[attr-defined]
        return
    path = run_dir / runs.DEMONSTRATIONS_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"-i: the trained agent was warm-started and its anchor is still on, but {run_dir} holds no "
            f"{runs.DEMONSTRATIONS_FILE} (nor replay_buffer_demonstrations.pkl): copy it beside the model, or start "
            "a new --warm-start run."
        )
    if verbose > 0:
        print(f"Loading the demonstrations of the anchor {path}")
    model.load_demonstration_buffer(path)  # type: ignore[attr-defined]


def add_warm_start_arguments(parser: argparse.ArgumentParser) -> None:
    """``--warm-start`` and its settings (``train.py``)."""
    parser.add_argument(
        "--warm-start",
        type=str,
        default="",
        choices=["", *registry.DEMONSTRATORS],
        help="before learning, record this demonstrator (planner: urban_uav's ScriptedPlanner "
        "on the training task), clone the actors from it, warm the critics up, then train "
        "with an anchor to it (PE-MADDPG and the MADDPG variants)",
    )
    parser.add_argument("--demo-transitions", type=int, default=10_000, help="--warm-start: joint transitions recorded")
    parser.add_argument(
        "--demo-noise",
        type=float,
        default=0.0,
        help="--warm-start: std of the Gaussian noise on the demonstrator's normalized actions "
        "while recording, the noisy actions executed and stored (DART; default 0: none)",
    )
    parser.add_argument("--bc-steps", type=int, default=5_000, help="--warm-start: behaviour-cloning steps")
    parser.add_argument(
        "--critic-warmup-steps",
        type=int,
        default=5_000,
        help="--warm-start: critic steps on the demonstrations before any actor update",
    )
    parser.add_argument("--anchor-alpha", type=float, default=2.5, help="--warm-start: the anchor's alpha (TD3+BC)")
    parser.add_argument(
        "--anchor-decay-steps",
        type=int,
        default=None,
        help="--warm-start: the anchor's weight falls from 1 to 0 over this many updates (default: stays 1)",
    )
    parser.add_argument(
        "--query-demonstrator",
        action="store_true",
        help="--warm-start: the anchor regresses the actors onto the demonstrator's actions on the "
        "replay batch's observations (expert queries, DAgger-style) instead of recorded "
        "demonstrations, so it also holds where the learned actors fly",
    )
    parser.add_argument(
        "--no-demo-copy",
        action="store_true",
        help="--warm-start: keep the demonstrations in their own buffer only, not also in the replay buffer",
    )

"""The seed blocks, defined once: which seeds train, which draw the learning curves and select models, which
every result so far was read on, and which are kept for the final test.

::

    split       seeds                  what for
    train       0 - 99 999             training: env copy i of --seed s plays seed s + i
    validation  500 000 - 999 999      evaluations during training (learning curves, best_model.zip,
                                       --select-checkpoint), Optuna trials
    dev         1 000 000 - 1 000 099  evaluate.py's default: the 100 seeds of every result so far
    test        9 000 000 - 9 000 199  evaluate.py --split test only, each use logged; never flown before

An evaluation episode resets a fresh env with its seed (the first draw of that seed's stream), and two envs
reset with one seed play the same episode: the blocks are disjoint, so neither training nor model selection
ever plays an episode that a result is read on.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from itertools import combinations


@dataclass(frozen=True)
class SeedBlock:
    """
    A range of consecutive seeds kept for one purpose.

    :param name: the split's name (``evaluate.py --split``)
    :param start: the first seed
    :param size: how many seeds the block holds
    :param purpose: what the block is for, for messages
    """

    name: str
    start: int
    size: int
    purpose: str

    @property
    def stop(self) -> int:
        """One past the last seed."""
        return self.start + self.size

    def seeds(self, n_episodes: int) -> list[int]:
        """
        :param n_episodes: how many seeds, one episode each
        :return: the block's first ``n_episodes`` seeds
        """
        if not 1 <= n_episodes <= self.size:
            raise ValueError(
                f"Evaluation episodes on the {self.name} seeds must be in [1, {self.size}] (the block "
                f"{self.start}-{self.stop - 1}), got {n_episodes}."
            )
        return list(range(self.start, self.start + n_episodes))

    def describe(self) -> str:
        """``'dev seeds 1000000-1000099'``, for printed summaries."""
        return f"{self.name} seeds {self.start}-{self.stop - 1}"


@dataclass(frozen=True)
class SeedSplits:
    """
    The seed blocks by name, checked disjoint when built.

    :param blocks: the blocks
    """

    blocks: tuple[SeedBlock, ...]

    def __post_init__(self) -> None:
        # A shared seed would let training or model selection see the episodes a result is read on.
        for first, second in combinations(self.blocks, 2):
            if first.start < second.stop and second.start < first.stop:
                raise ValueError(f"The {first.describe()} and {second.describe()} overlap.")
        if len({block.name for block in self.blocks}) != len(self.blocks):
            raise ValueError(f"Seed blocks with the same name: {self.names}.")

    @property
    def names(self) -> list[str]:
        return [block.name for block in self.blocks]

    def __iter__(self) -> Iterator[SeedBlock]:
        return iter(self.blocks)

    def __getitem__(self, split: str) -> SeedBlock:
        """
        :param split: a block's name
        :return: that block
        """
        for block in self.blocks:
            if block.name == split:
                return block
        raise ValueError(f"Unknown seed split {split!r}: one of {', '.join(self.names)}.")

    def seeds(self, split: str, n_episodes: int) -> list[int]:
        """
        :param split: a block's name
        :param n_episodes: how many seeds, one episode each
        :return: the block's first ``n_episodes`` seeds
        """
        return self[split].seeds(n_episodes)


SEED_SPLITS = SeedSplits(
    (
        SeedBlock("train", 0, 100_000, "training env copies (seed + copy)"),
        # Up to the dev block: the bound validation_seeds has always had.
        SeedBlock("validation", 500_000, 500_000, "learning curves, model selection, Optuna trials"),
        SeedBlock("dev", 1_000_000, 100, "the evaluations every result so far was read on"),
        SeedBlock("test", 9_000_000, 200, "the final test, each use logged"),
    )
)
#: ``evaluate.py --split`` choices (training seeds are not evaluated on).
EVALUATION_SPLITS = ("validation", "dev", "test")
DEFAULT_EVALUATION_SPLIT = "dev"

#: Training seeds (``--seed`` plus the env copy) stay below this bound.
MAX_TRAIN_SEED = SEED_SPLITS["train"].stop
#: The evaluations during training reseed their env copy ``i`` with ``VALIDATION_SEED + i`` before each
#: evaluation, so that every evaluation plays the same episodes.
VALIDATION_SEED = SEED_SPLITS["validation"].start
#: The development seeds, ``evaluate.py``'s default: one episode each, the same for every algorithm.
EVAL_SEEDS: list[int] = SEED_SPLITS.seeds("dev", SEED_SPLITS["dev"].size)


def validation_seeds(n_episodes: int) -> list[int]:
    """
    The seeds of an evaluation during training with ``n_episodes`` episodes: ``VALIDATION_SEED + i``, one
    env copy and one episode each (the learning curve).

    :param n_episodes: episodes per evaluation
    :return: the seeds
    """
    return SEED_SPLITS.seeds("validation", n_episodes)


def evaluation_block(split: str) -> SeedBlock:
    """
    :param split: ``evaluate.py --split``: one of :data:`EVALUATION_SPLITS`
    :return: its block
    """
    if split not in EVALUATION_SPLITS:
        # The training seeds are a block too, but an evaluation on them reads nothing a result could use.
        raise ValueError(f"Unknown evaluation split {split!r}: one of {', '.join(EVALUATION_SPLITS)}.")
    return SEED_SPLITS[split]

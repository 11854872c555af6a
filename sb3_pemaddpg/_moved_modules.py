"""The module paths of the flat 0.1 layout, kept importable after the move to sb3-contrib's layout.

SB3's zips and replay-buffer pickles name classes by module path (``sb3_pemaddpg.policies.AttentionPolicy``,
``sb3_pemaddpg.buffers.PrioritizedMultiAgentReplayBuffer``, ``sb3_pemaddpg.noise.AdaptiveGaussianNoise``), so
files saved before the move name modules that no longer exist. Importing such a path gives a module with the
public and private names of its new home (the same objects), built on first import like any module.
``sb3_pemaddpg.pemaddpg`` and ``sb3_pemaddpg.mappo`` are packages now and export their old names themselves.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import ModuleType

#: Old module path -> the modules that hold its names now.
MOVED_MODULES: dict[str, tuple[str, ...]] = {
    "sb3_pemaddpg.agents_as_envs": ("sb3_pemaddpg.common.agents_as_envs", "sb3_pemaddpg.ddpg.ddpg"),
    "sb3_pemaddpg.buffers": ("sb3_pemaddpg.common.buffers",),
    "sb3_pemaddpg.checkpoints": ("sb3_pemaddpg.common.checkpoints",),
    "sb3_pemaddpg.demonstrations": ("sb3_pemaddpg.common.demonstrations",),
    "sb3_pemaddpg.env_adapter": ("sb3_pemaddpg.common.env_adapter",),
    "sb3_pemaddpg.export": ("sb3_pemaddpg.deploy.export",),
    "sb3_pemaddpg.noise": ("sb3_pemaddpg.common.noise",),
    "sb3_pemaddpg.onnx_policy": ("sb3_pemaddpg.deploy.onnx_policy",),
    "sb3_pemaddpg.policies": ("sb3_pemaddpg.pemaddpg.policies",),
    "sb3_pemaddpg.probe_envs": ("sb3_pemaddpg.common.probe_envs",),
    "sb3_pemaddpg.runtime": ("sb3_pemaddpg.common.runtime",),
}


class MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Import hook (last on ``sys.meta_path``) that builds the modules of :data:`MOVED_MODULES`."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> None:
        return None  # a plain module

    def exec_module(self, module: ModuleType) -> None:
        homes = MOVED_MODULES[module.__name__]
        for home in homes:
            names = vars(importlib.import_module(home))
            module.__dict__.update({k: v for k, v in names.items() if not k.startswith("__")})
        module.__doc__ = f"Moved to {', '.join(homes)}; this path is kept so that files saved by sb3-pemaddpg 0.1 load."


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (after the regular finders: only missing paths reach it)."""
    if not any(isinstance(finder, MovedModuleFinder) for finder in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())

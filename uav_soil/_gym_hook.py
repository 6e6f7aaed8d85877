"""Register the env when Gymnasium is imported, without importing it before it is needed."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import Any

__all__ = ["ENV_ID", "register_after_gymnasium_import", "register_in"]

ENV_ID = "uav_soil/SoilSearch-v0"


def register_in(gym: ModuleType) -> None:
    """Register ``uav_soil/SoilSearch-v0`` in this Gymnasium module (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="uav_soil.env:SoilSearchEnv",
                     max_episode_steps=None, disable_env_checker=False)


class _AfterImport:
    """A finder that lets the normal machinery find ``gymnasium`` and registers the env once
    its module has run. (A meta path finder needs only ``find_spec``: not subclassing
    importlib.abc.MetaPathFinder spares every command importing importlib.resources.)"""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot, and find the real spec without us
        spec = importlib.util.find_spec(fullname)
        loader: Any = spec.loader if spec is not None else None
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run(module)
            register_in(module)

        loader.exec_module = exec_module
        return spec


def register_after_gymnasium_import() -> None:
    """Register the env as soon as ``gymnasium`` is imported (idempotent)."""
    if "gymnasium" in sys.modules:
        register_in(sys.modules["gymnasium"])
    elif not any(isinstance(f, _AfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport())

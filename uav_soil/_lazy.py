"""A package's public names imported on first use (PEP 562), written once for every package
that keeps a ``_WHERE`` table: importing one module of a package then loads no more than it
needs (``uav-soil fly --help`` loads neither OpenCV nor aiohttp)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_getattr"]


def lazy_getattr(package: str, where: Mapping[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package``: a name of ``where`` comes from its module,
    given relative to the package (``"_vehicle"``) or in full (``"uav_soil.flight"``)."""

    def __getattr__(name: str) -> Any:
        if name in where:
            module = where[name]
            full = f"{package}.{module}" if module.startswith("_") else module
            return getattr(importlib.import_module(full), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__

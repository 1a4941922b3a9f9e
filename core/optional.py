"""Lazy imports of heavy dependencies, with an error that says what to install."""

from __future__ import annotations

import importlib
from types import ModuleType

from core.errors import MissingDependencyError


def require(module: str, feature: str, package: str | None = None) -> ModuleType:
    """Import ``module`` for ``feature``; raise :class:`MissingDependencyError` naming
    the pip ``package`` (default: the module's top-level name) when it is missing."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        pkg = package or module.split(".")[0]
        raise MissingDependencyError(pkg, feature, f"pip install {pkg} (or: make setup)") from exc

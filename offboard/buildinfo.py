"""Which build of the package is running: pure Python, or with the per-sample path compiled by mypyc (setup.py)."""

from __future__ import annotations

import importlib.machinery
import importlib.metadata
import importlib.util
import pkgutil

import offboard

__all__ = ["compiled_modules", "describe"]


def compiled_modules() -> list[str]:
    """The ``offboard`` modules that import as C extensions here (found without importing them)."""
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    out = []
    for info in pkgutil.walk_packages(offboard.__path__, "offboard."):
        spec = importlib.util.find_spec(info.name)
        if spec is not None and spec.origin is not None and spec.origin.endswith(suffixes):
            out.append(info.name)
    return sorted(out)


def describe() -> str:
    """One line for ``offboard --version`` and the service's start-up log."""
    try:
        version = importlib.metadata.version("ndo-offboard")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    compiled = compiled_modules()
    build = (f"per-sample path compiled with mypyc ({len(compiled)} modules)" if compiled
             else "pure Python (OFFBOARD_MYPYC=1 pip install . compiles the per-sample path)")
    return f"ndo-offboard {version}: {build}"

"""setuptools' build backend, with mypy (for mypyc) as a build requirement when ``OFFBOARD_MYPYC=1`` asks for
the compiled build (setup.py); the default, pure-Python build needs only setuptools."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403  (the rest of the PEP 517/660 hooks, unchanged)

_FLAG = "OFFBOARD_MYPYC"


# mypyc type-checks the compiled modules with mypy --strict (pyproject's [tool.mypy]), so whatever they import
# that carries types must be in the isolated build environment too: numpy and fastcrc (pymavlink and the rest
# are ignore_missing_imports). Without them a fresh venv's `OFFBOARD_MYPYC=1 pip install .` failed in
# metadata generation ("Cannot find implementation or library stub for module named numpy").
MYPYC_BUILD_REQUIRES = ["mypy>=1.10", "numpy>=1.26", "fastcrc>=0.3"]


def _mypyc() -> list[str]:
    return list(MYPYC_BUILD_REQUIRES) if os.environ.get(_FLAG, "0") == "1" else []


@contextlib.contextmanager
def _asking_pure() -> Iterator[None]:
    """setuptools runs setup.py to learn its requirements, before mypy (with mypyc) is installed: ask it pure."""
    saved = os.environ.pop(_FLAG, None)
    try:
        yield
    finally:
        if saved is not None:
            os.environ[_FLAG] = saved


def get_requires_for_build_wheel(config_settings: dict[str, Any] | None = None) -> list[str]:
    extra = _mypyc()
    with _asking_pure():
        return [*_setuptools.get_requires_for_build_wheel(config_settings), *extra]


def get_requires_for_build_editable(config_settings: dict[str, Any] | None = None) -> list[str]:
    extra = _mypyc()
    with _asking_pure():
        return [*_setuptools.get_requires_for_build_editable(config_settings), *extra]

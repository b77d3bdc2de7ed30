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


def _mypyc() -> list[str]:
    return ["mypy>=1.10"] if os.environ.get(_FLAG, "0") == "1" else []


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

"""What every subcommand's parser and runner shares: exit codes and the argument types that check a value
before anything runs."""

from __future__ import annotations

import argparse
import math
from typing import TypeAlias

from offboard.errors import DivergedError

__all__ = [
    "EXIT_DIVERGED",
    "EXIT_OK",
    "Subparsers",
    "finite_float",
    "nonnegative_float",
    "positive_float",
    "positive_int",
    "saturation",
]

# Exit codes: 0 done; 1 a bug (a traceback: please report it); otherwise the exit_code of the
# error's class in offboard.errors (2 usage, 3 diverged, 4 link, 5 refused, 6 unsafe configuration,
# 7 not engaged, 8 not armed, 9 take-off failed, 10 hand-back not confirmed, 11 identification
# refused); 130 interrupted.
EXIT_OK = 0
EXIT_DIVERGED = DivergedError.exit_code

# What `offboard`'s parser hands each subcommand module's add_parser (argparse's own type, not public).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return x


def finite_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def nonnegative_float(text: str) -> float:
    x = finite_float(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


def saturation(text: str) -> float:
    x = finite_float(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"saturation must be >= 0 N (0 = none), got {text!r}")
    return math.inf if x == 0 else x


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return n


"""`offboard` command line: argument parsing, exit codes, progress bars — nothing else.

This module only assembles the subcommands: each one's parser and runner live in a module of its own
(``offboard.cli.simulate``, ``.loopback``, ``.bench``, ``.run``, ``.params``, ``.sweep``, ``.plot``, ``.identify``,
``.design``), what two of them share in ``experiment`` (simulate, loopback) and ``vehicle`` (run, identify), the
argument types and exit codes in ``common``. Every one of them imports its heavy modules lazily, in its runner.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any, Protocol

from offboard.cli import bench, design, identify, loopback, params, plot, run, simulate, sweep
from offboard.cli.common import EXIT_OK, Subparsers
from offboard.errors import OffboardError, UsageError

__all__ = ["main"]


class _Subcommand(Protocol):
    """What each subcommand's module has: its parser and its runner (the exit code)."""

    def add_parser(self, sub: Subparsers) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


# In the order `offboard --help` lists them.
_COMMANDS: dict[str, _Subcommand] = {
    "simulate": simulate, "loopback": loopback, "bench": bench, "run": run, "params": params, "sweep": sweep,
    "plot": plot, "identify": identify, "design": design,
}


class _VersionAction(argparse.Action):
    """``--version``: like argparse's, but the line is found only when asked (it walks the package)."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from offboard.buildinfo import describe

        print(describe())
        parser.exit()


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="offboard",
        description="Discrete NDO + I/O-linearizing attitude controller: the paper's experiment offline and in "
        "loopback over MAVLink, designs, benchmarks.",
    )
    parser.add_argument("--version", action=_VersionAction, help="the version; whether the per-sample path is compiled")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in _COMMANDS.values():
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command].run(args)
    except OffboardError as exc:
        print(f"offboard {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `offboard ... | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:  # a port in use, a file we cannot write: the user's to fix, not a bug
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"offboard {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return UsageError.exit_code

"""The command-line options for :mod:`offboard.link.security`, the same on `offboard run` and `sim-bridge`
(kept apart so building a parser does not import the MAVLink dialect)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from offboard.link.security import LinkSecurity

__all__ = ["add_security_args", "security_from_args"]


def add_security_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("who may talk to it")
    g.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing: sign every frame sent; refuse unsigned or wrongly signed commanding "
                   "messages (PARAM_SET, commands, setpoints). FILE holds 64 hex digits or a passphrase "
                   "(hashed as MAVProxy's `signing setup` does)")
    g.add_argument("--signing-require-all", action="store_true",
                   help="with --signing-key: refuse every unsigned message, telemetry too")
    g.add_argument("--allow-sysid", metavar="IDS",
                   help="only these system ids may send commanding messages, e.g. 1,255 (default: any)")


def security_from_args(args: argparse.Namespace) -> LinkSecurity:
    from offboard.link.security import LinkSecurity, load_key, parse_sysids

    key = load_key(args.signing_key) if getattr(args, "signing_key", None) is not None else None
    allow = parse_sysids(args.allow_sysid) if getattr(args, "allow_sysid", None) else None
    return LinkSecurity(key=key, require_all=bool(getattr(args, "signing_require_all", False)), allow_sysids=allow)

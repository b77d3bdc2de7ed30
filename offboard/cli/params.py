"""`offboard params export|import`: the service's parameters (what `run` serves over MAVLink) to and from
QGroundControl .params / MAVProxy .parm files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from offboard.cli.common import EXIT_OK, Subparsers, positive_float, positive_int
from offboard.cli.vehicle import default_params
from offboard.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    params = sub.add_parser(
        "params",
        help="the service's parameters (what `run` serves over MAVLink) to and from QGroundControl .params / "
        "MAVProxy .parm files",
    )
    psub = params.add_subparsers(dest="params_command", required=True)
    for name, what in (("export", "write the parameters `run` would serve to FILE"),
                       ("import", "validate FILE as one change and keep it as tuned values (as live tuning does)")):
        pp = psub.add_parser(name, help=what, description=what + "; run --resume-params flies them.")
        pp.add_argument("file", type=Path, metavar="FILE")
        pp.add_argument("--params", help="parameter file or shipped set (default: the shipped design for --output)")
        pp.add_argument("--output", choices=["rates", "attitude", "actuator"], default="rates")
        pp.add_argument("--rate", type=positive_float, metavar="HZ", help="the rate flown (default: the design's)")
        pp.add_argument("--format", choices=["qgc", "mavproxy"], help="default: from the suffix (.params / .parm)")
        pp.add_argument("--flavour", choices=["px4", "ardupilot"], default="px4",
                        help="integer encoding of the vehicle flown (affects only what is served, not the file)")
        pp.add_argument("--tune-state", type=Path, metavar="FILE", help="state file of a shipped preset's tuned values")
        if name == "export":
            pp.add_argument("--sysid", type=positive_int, default=1, help="vehicle id written (QGC format)")
            pp.add_argument("--resume-params", action="store_true", help="with the tuned values stored")


def run(args: argparse.Namespace) -> int:
    from offboard.control.params import load_param_set
    from offboard.link.params import ParamError
    from offboard.service.param_files import format_for, read_param_file, write_param_file
    from offboard.service.param_store import NOT_PERSISTED, TuneStore
    from offboard.service.tuning import offline_tuner

    pset = load_param_set(args.params or default_params(args.output, args.rate))
    rate = args.rate or 1.0 / pset.ts_s
    tuner = offline_tuner(pset, args.output, rate, args.flavour)
    base = tuner.flown
    store = TuneStore(pset, args.tune_state)
    fmt = format_for(args.file, args.format)
    if args.params_command == "export":
        if args.resume_params and (stored := store.load()):
            for line in tuner.apply_all({k: v for k, v in stored.items() if k not in NOT_PERSISTED}):
                print(f"tuned {line}", file=sys.stderr)
        n = write_param_file(tuner.table, args.file, fmt, sysid=args.sysid, compid=191, title=pset.name)
        print(f"{n} parameters of {pset.name} at {rate:g} Hz -> {args.file}")
        return EXIT_OK
    values = read_param_file(args.file, fmt, compid=191)
    if not values:
        raise UsageError(f"{args.file}: no parameters of component 191 in it")
    try:
        lines = tuner.apply_all({k: v for k, v in values.items() if k not in NOT_PERSISTED})
    except ParamError as exc:
        raise UsageError(f"{args.file} refused as a whole, nothing kept: {exc}") from None
    tuned = {k: v for k, v in tuner.flown.items() if k not in NOT_PERSISTED and v != base[k]}
    store.save(tuned, rate)
    for line in lines:
        print(line)
    print(f"{len(tuned)} tuned value(s) kept in {store.path} (offboard run --resume-params flies them)")
    return EXIT_OK

"""`offboard identify`: fly doublets one axis at a time, fit the autopilot's inner loop, write a parameter file."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path
from typing import Any

from offboard.cli.common import Subparsers, nonnegative_float, positive_float
from offboard.cli.vehicle import add_vehicle_args, go_realtime, parse_axes, run_config
from offboard.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    ident = sub.add_parser(
        "identify",
        help="fly doublets one axis at a time, fit the autopilot's inner loop, write a parameter file for run",
        description="With the vehicle airborne (--engage --arm --takeoff ALT, or attached when the pilot switches "
        "to OFFBOARD / GUIDED_NOGPS), excite each axis with bounded doublets, hand back, fit first order + delay "
        "(rates) or second order + delay (attitude), check the fit on data not used to fit, write the design.",
    )
    add_vehicle_args(ident)
    ident.add_argument("--tlog", type=Path, metavar="FILE",
                       help="record every MAVLink frame sent and received (QGroundControl/MAVProxy .tlog format)")
    ident.add_argument("--axes", default="roll,pitch,yaw", help="axes to identify, one after the other")
    ident.add_argument("--amplitude", type=positive_float,
                       help="doublet amplitude: deg/s (rates, default 10) or deg (attitude, default 3); small "
                       "enough that the loop stays linear (the bundled vehicle saturates its 24 N near 14 deg/s)")
    ident.add_argument("--out", type=Path, help="the parameter file to write (default identified-OUTPUT.toml)")
    ident.add_argument("--json", action="store_true",
                       help="print the fits and the design chosen as JSON, alone on stdout (the rest goes to stderr)")
    ident.add_argument("--min-vaf", type=positive_float, default=0.9,
                       help="refuse a fit whose variance accounted for on the check doublets is below this")
    ident.add_argument("--still-check", type=nonnegative_float, default=5.0, metavar="SECONDS",
                       help="fly the chosen design in still air this long with its NDO and as long without, and "
                       "slow an observer that holds worse than none (default 5; 0 skips the check)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from offboard.service.identify import IdentifyConfig, run_identification
    from offboard.service.run import serve

    pset, run_cfg = run_config(args)
    if run_cfg.output not in ("rates", "attitude"):
        raise UsageError("offboard identify flies --output rates or attitude (the loops under them)")
    axes = tuple(("roll", "pitch", "yaw").index(a) for a in parse_axes(args.axes))
    amp = args.amplitude if args.amplitude is not None else (10.0 if run_cfg.output == "rates" else 3.0)
    if run_cfg.output == "attitude" and amp > math.degrees(pset.inner_loop.tilt_limit_rad):
        raise UsageError(f"--amplitude {amp:g} deg exceeds the tilt limit")
    if not 0.0 < args.min_vaf < 1.0:
        raise UsageError("--min-vaf must be in (0, 1)")
    if 0.0 < args.still_check < 1.0:
        raise UsageError("--still-check needs at least 1 s per window (0 skips the check)")
    cfg = IdentifyConfig(
        run=replace(run_cfg, axes=(True, True, True), persist=False),
        axes=axes,
        amplitude=math.radians(amp),
        out=args.out or Path(f"identified-{run_cfg.output}.toml"),
        min_vaf=args.min_vaf,
        still_s=args.still_check,
    )
    go_realtime(args)
    if not args.json:
        return run_identification(pset, cfg, serve)
    out = sys.stdout

    def report(data: dict[str, Any]) -> None:
        out.write(json.dumps(data, indent=2) + "\n")
        out.flush()

    with contextlib.redirect_stdout(sys.stderr):
        return run_identification(pset, cfg, serve, report)

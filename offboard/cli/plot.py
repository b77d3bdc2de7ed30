"""`offboard plot`: draw a recorded flight (offboard run --tlog FILE)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from offboard.cli.common import EXIT_OK, Subparsers

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    plot = sub.add_parser(
        "plot",
        help="draw a recorded flight (offboard run --tlog FILE): attitude, reference and the NDO's estimate",
    )
    plot.add_argument("tlog", type=Path, metavar="FILE.tlog")
    plot.add_argument("--out", type=Path, help="PNG to write (default: FILE.png beside the record)")
    plot.add_argument("--json", action="store_true", help="print a summary of the record as JSON on stdout")


def run(args: argparse.Namespace) -> int:
    from offboard.experiments.flight_record import plot_flight, read_flight

    rec = read_flight(args.tlog)
    out = plot_flight(rec, args.out or args.tlog.with_suffix(".png"), title=args.tlog.name)
    summary: dict[str, Any] = rec.summary() | {"figure": str(out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        pk, pe = summary["peak_abs_deg"], summary["peak_abs_error_deg"]
        errs = ", ".join(f"{a} {pe[a]:.2f}" for a in ("roll", "pitch", "yaw") if pe[a] is not None)
        print(f"{summary['attitude_samples']} ATTITUDE and {summary['controller_samples']} OFB_CTL samples; "
              f"peak |roll| {pk['roll']:.2f} deg, |pitch| {pk['pitch']:.2f} deg; peak |error| (deg) "
              f"{errs or 'none recorded'} -> {out}")
    return EXIT_OK

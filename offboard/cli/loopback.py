"""`offboard loopback`: the Sec. VI experiment over MAVLink against the bundled plant (sim-bridge, lockstep)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from offboard.cli.common import Subparsers, positive_float
from offboard.cli.experiment import (
    add_experiment_args,
    check_plot_dir,
    emit,
    parse_variants,
    progress_bar,
    scenario_from_args,
)

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    loop = sub.add_parser(
        "loopback",
        help="run the Sec. VI experiment over MAVLink against the bundled plant (sim-bridge, lockstep)",
    )
    add_experiment_args(loop, plot_dir="loopback-out")
    loop.add_argument("--flavour", choices=["px4", "ardupilot"], default="px4", help="autopilot sim-bridge imitates")
    loop.add_argument(
        "--connect",
        metavar="URL",
        help="use a sim-bridge already running with --lockstep (e.g. udpin:127.0.0.1:14540) instead of starting one",
    )
    loop.add_argument(
        "--output",
        choices=["actuator", "rates", "attitude"],
        default="actuator",
        help="actuator: torque channels (the paper, bundled plant only); rates: body-rate setpoints; "
        "attitude: attitude setpoints (PX4/ArduPilot)",
    )
    loop.add_argument("--att-gain", type=positive_float, default=6.0, help="attitude: the autopilot's attitude P")
    loop.add_argument("--tau", type=positive_float, default=0.05, help="rates: the rate loop time constant, s")
    loop.add_argument(
        "--compare-offline", action="store_true", help="also run offline and report the largest angle differences"
    )


def run(args: argparse.Namespace) -> int:
    from offboard.experiments.loopback import OutputMode, compare_with_offline, run_loopback

    pset, sc = scenario_from_args(args)
    variants = parse_variants(args)
    check_plot_dir(args)
    bar = progress_bar(sc.n_samples * len(variants), "loopback")
    try:
        result, stats = run_loopback(
            pset,
            sc,
            variants,
            flavour=args.flavour,
            connect=args.connect,
            output=OutputMode(args.output, args.tau, args.att_gain),
            progress=bar.update if bar else None,
        )
    finally:
        if bar is not None:
            bar.close()
    report = result.report()
    report["loopback"] = {
        "transport": "MAVLink 2 over UDP on 127.0.0.1: ATTITUDE in, "
        + {
            "actuator": "SET_ACTUATOR_CONTROL_TARGET",
            "rates": "SET_ATTITUDE_TARGET (body rates)",
            "attitude": "SET_ATTITUDE_TARGET (quaternion)",
        }[args.output]
        + " out",
        "output": {
            "mode": args.output,
            "tau_s": args.tau if args.output != "actuator" else None,
            "att_gain": args.att_gain if args.output == "attitude" else None,
        },
        "plant": args.connect or f"sim-bridge --lockstep --flavour {args.flavour} (started for this run)",
        "variants": {
            v: {"samples": s.samples, "resent": s.resent, "invalid_samples": s.invalid_samples,
                "wall_s": s.wall_s, "samples_per_wall_s": s.samples / s.wall_s if s.wall_s > 0 else None}
            for v, s in stats.items()
        },
    }
    if args.compare_offline:
        report["loopback"]["max_abs_angle_diff_vs_offline_deg"] = compare_with_offline(
            result, workers=min(3, os.cpu_count() or 1)
        )
    figures = None
    if not args.no_plots:
        from offboard.experiments.plots import write_figures

        where = f"loopback over MAVLink, {args.flavour}-like sim-bridge"

        def figures() -> list[Path]:
            return write_figures(result, args.plot_dir, where=where)

    code = emit(report, args, "loopback", figures)
    if not args.json:
        for v, s in report["loopback"]["variants"].items():
            line = f"loopback {v}: {s['samples']} samples over MAVLink in {s['wall_s']:.2f} s"
            if s["resent"]:
                line += f", {s['resent']} setpoints re-sent"
            if args.compare_offline:
                d = report["loopback"]["max_abs_angle_diff_vs_offline_deg"][v]
                line += "; max |Δangle| vs offline " + ", ".join(f"{a} {x:.2g}°" for a, x in d.items())
            print(line)
    return code

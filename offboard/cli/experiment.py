"""What `simulate` and `loopback` share: the options of the experiment (design, scenario, report), the
scenario they make, and how the report is printed."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from offboard.cli.common import (
    EXIT_DIVERGED,
    EXIT_OK,
    finite_float,
    nonnegative_float,
    positive_float,
    positive_int,
    saturation,
)
from offboard.control.errors import ControlError
from offboard.errors import UsageError

__all__ = ["add_experiment_args", "check_plot_dir", "emit", "parse_variants", "progress_bar", "scenario_from_args"]


def add_experiment_args(p: argparse.ArgumentParser, plot_dir: str) -> None:
    """Options shared by `simulate` and `loopback`: the design, the scenario, the report."""
    p.add_argument("--params", default="paper", help="parameter file or shipped set name (default: paper)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object on stdout")
    p.add_argument("--ts", type=positive_float, help="sampling time in s (the design is re-discretized)")
    p.add_argument("--knowledge", type=positive_float, help="controller's fraction of the true parameters")
    p.add_argument("--saturation", type=saturation, help="per-channel limit in N (N·m for yaw); 0 = none")
    p.add_argument("--disturbance", choices=["paper", "zero", "constant", "file"])
    p.add_argument("--disturbance-value", type=finite_float, help="value of a constant disturbance (from 5 s)")
    p.add_argument("--disturbance-file", type=Path, help="CSV t_s,roll,pitch,yaw (implies --disturbance file)")
    p.add_argument("--disturbance-unit", choices=["torque", "acceleration", "channel"])
    p.add_argument("--disturbance-scale", type=finite_float, help="multiply the disturbance profile")
    p.add_argument("--initial-deg", type=finite_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"))
    p.add_argument("--initial-rate-deg-s", type=finite_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"))
    p.add_argument("--duration", type=positive_float, help="simulated seconds (default 20)")
    p.add_argument("--noise-att-deg", type=nonnegative_float, help="measured Euler-angle noise, deg (1 sigma)")
    p.add_argument("--noise-rate-deg-s", type=nonnegative_float, help="measured body-rate noise, deg/s (1 sigma)")
    lat = p.add_mutually_exclusive_group()
    lat.add_argument("--delay-ms", type=nonnegative_float, help="measurement latency, ms (rounded to whole samples)")
    lat.add_argument("--sensor-delay-s", type=nonnegative_float, help="the same latency in s")
    p.add_argument("--attitude-filter-s", type=nonnegative_float,
                   help="complementary filter on the measured attitude, time constant s (0 = off; default: the set's)")
    p.add_argument("--noise-seed", type=positive_int, help="seed of the measurement noise (runs are reproducible)")
    p.add_argument("--variants", default="ndo,no_ndo,full_info", help="comma-separated subset")
    p.add_argument("--plot-dir", type=Path, default=Path(plot_dir), help="where the PNGs go")
    p.add_argument("--no-plots", action="store_true", help="do not write figures")
    p.add_argument("--fail-on-divergence", action="store_true", help=f"exit {EXIT_DIVERGED} if a run diverged")


def scenario_from_args(args: argparse.Namespace) -> tuple[Any, Any]:
    from offboard.control.params import load_param_set
    from offboard.experiments.scenario import Scenario

    pset = load_param_set(args.params)
    if args.attitude_filter_s is not None:
        pset = dataclasses.replace(pset, attitude_filter_s=args.attitude_filter_s)
    sc = Scenario.from_param_set(pset)
    disturbance = args.disturbance
    if args.disturbance_file is not None and disturbance is None:
        disturbance = "file"
    changes: dict[str, Any] = {
        "ts_s": args.ts,
        "knowledge_factor": args.knowledge,
        "disturbance": disturbance,
        "disturbance_value": args.disturbance_value,
        "disturbance_file": args.disturbance_file,
        "disturbance_unit": args.disturbance_unit,
        "disturbance_scale": args.disturbance_scale,
        "duration_s": args.duration,
        "substeps": getattr(args, "substeps", None),
        "noise_att_deg": args.noise_att_deg,
        "noise_rate_deg_s": args.noise_rate_deg_s,
        "sensor_delay_s": args.sensor_delay_s if args.delay_ms is None else args.delay_ms / 1000.0,
        "noise_seed": args.noise_seed,
    }
    if getattr(args, "no_omega_r_feedback", False):
        changes["omega_r_feedback"] = False
    if args.saturation is not None:
        changes["saturation"] = (args.saturation,) * 3
    if args.initial_deg is not None:
        changes["initial_euler_rad"] = tuple(math.radians(x) for x in args.initial_deg)
    if args.initial_rate_deg_s is not None:
        changes["initial_rate_rad_s"] = tuple(math.radians(x) for x in args.initial_rate_deg_s)
    if args.disturbance_file is not None and not args.disturbance_file.exists():
        raise ControlError(f"disturbance file {args.disturbance_file} does not exist")
    return pset, sc.with_overrides(**changes)


def _fmt(x: Any, width: int = 9) -> str:
    if x is None:
        return "—".rjust(width)
    if isinstance(x, bool):
        return ("yes" if x else "no").rjust(width)
    if isinstance(x, float):
        if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e5):
            return f"{x:.2e}".rjust(width)
        return f"{x:.4g}".rjust(width)
    return str(x).rjust(width)


def _print_table(report: dict[str, Any], out: Any) -> None:
    cols = [
        ("peak_8_20_deg", "pk8-20°"),
        ("peak_8p5_20_deg", "pk8.5-20°"),
        ("p2p_8_20_deg", "p2p°"),
        ("rms_8_20_deg", "rms°"),
        ("settle_0p5deg_after_5s_s", "st0.5°s"),
        ("settle_0p1deg_after_5s_s", "st0.1°s"),
        ("reject_10pct_after_5s_s", "rej10%s"),
        ("err_at_4p99_deg", "e4.99°"),
        ("err_at_7p99_deg", "e7.99°"),
        ("u_max_abs", "|u|max"),
        ("u_demand_max_abs", "|u|dem"),
        ("saturated_fraction", "sat.frac"),
        ("diverged", "diverged"),
    ]
    head = f"{'variant':<10}{'axis':<6}" + "".join(c[1].rjust(10) for c in cols)
    print(head, file=out)
    print("-" * len(head), file=out)
    for vname, axes in report["variants"].items():
        for ax, m in axes.items():
            print(f"{vname:<10}{ax:<6}" + "".join(_fmt(m.get(k), 10) for k, _ in cols), file=out)
    r = report["peak_ratio_no_ndo_over_ndo"]
    print("\npeak ratio (no NDO / NDO) on [8, 20] s: " + ", ".join(f"{k} {_fmt(v, 0)}" for k, v in r.items()), file=out)
    for ax, ex in report.get("ratios", {}).items():
        print(
            f"  {ax}: p2p NDO/no-NDO {_fmt(ex['p2p_ratio_ndo_over_no_ndo'], 0)}, "
            f"peak NDO/full-info {_fmt(ex['peak_ratio_ndo_over_full_info'], 0)}",
            file=out,
        )
    if "capacity" in report:
        print("\ndisturbance capacity (NDO variant):", file=out)
        for ax, c in report["capacity"]["axes"].items():
            print(f"  {ax}: static authority {_fmt(c['static_authority'], 0)} {report['capacity']['unit']}", file=out)
        print(
            f"  largest rejected profile scale: {_fmt(report['capacity']['max_rejected_scale'], 0)}"
            f" (first failing scale {_fmt(report['capacity']['min_failed_scale'], 0)})",
            file=out,
        )
    for name, why in report.get("diverged", {}).items():
        print(f"\nDIVERGED: {name}: {why}", file=out)


def parse_variants(args: argparse.Namespace) -> list[str]:
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in ("ndo", "no_ndo", "full_info")]
    if bad or not variants:
        raise ControlError(f"--variants: unknown variant(s) {', '.join(bad) or '(none)'}; use ndo,no_ndo,full_info")
    return variants


def progress_bar(total: int, desc: str) -> Any:
    """A tqdm bar on an interactive stderr for long runs, else None."""
    if not (sys.stderr.isatty() and total > 20000):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="sample", desc=desc, file=sys.stderr, leave=False)


def check_plot_dir(args: argparse.Namespace) -> None:
    """Refuse an unusable --plot-dir before the run, not after it."""
    if args.no_plots:
        return
    d: Path = args.plot_dir
    if d.exists() and not d.is_dir():
        raise UsageError(f"--plot-dir {d}: exists and is not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--plot-dir {d}: cannot create it: {exc.strerror}") from None
    if not os.access(d, os.W_OK):
        raise UsageError(f"--plot-dir {d}: not writable")


def emit(report: dict[str, Any], args: argparse.Namespace, command: str, figures: Any = None) -> int:
    """Print the report (the table first, then the figures are written); ``figures()`` → their paths."""
    if args.json:
        if figures is not None:
            report["figures"] = [str(p) for p in figures()]
        json.dump(report, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        _print_table(report, sys.stdout)
        sys.stdout.flush()
        if figures is not None:
            report["figures"] = [str(p) for p in figures()]
            print(f"\nfigures: {', '.join(report['figures'])}")
    for name, why in report["diverged"].items():
        print(f"offboard {command}: {name} diverged: {why}", file=sys.stderr)
    if args.fail_on_divergence and report["diverged"]:
        return EXIT_DIVERGED
    return EXIT_OK

"""`offboard` command line: argument parsing, exit codes, progress bars — nothing else."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from offboard.control.errors import ControlError
from offboard.errors import DivergedError, OffboardError, UsageError
from offboard.link.security_args import add_security_args, security_from_args

__all__ = ["main"]

# Exit codes: 0 done; 1 a bug (a traceback: please report it); otherwise the exit_code of the
# error's class in offboard.errors (2 usage, 3 diverged, 4 link, 5 refused, 6 unsafe configuration,
# 7 not engaged, 8 not armed, 9 take-off failed, 10 hand-back not confirmed, 11 identification
# refused); 130 interrupted.
EXIT_OK = 0
EXIT_DIVERGED = DivergedError.exit_code


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return x


def _finite_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def _nonnegative_float(text: str) -> float:
    x = _finite_float(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


def _saturation(text: str) -> float:
    x = _finite_float(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"saturation must be >= 0 N (0 = none), got {text!r}")
    return math.inf if x == 0 else x


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return n


def _add_experiment_args(p: argparse.ArgumentParser, plot_dir: str) -> None:
    """Options shared by `simulate` and `loopback`: the design, the scenario, the report."""
    p.add_argument("--params", default="paper", help="parameter file or shipped set name (default: paper)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object on stdout")
    p.add_argument("--ts", type=_positive_float, help="sampling time in s (the design is re-discretized)")
    p.add_argument("--knowledge", type=_positive_float, help="controller's fraction of the true parameters")
    p.add_argument("--saturation", type=_saturation, help="per-channel limit in N (N·m for yaw); 0 = none")
    p.add_argument("--disturbance", choices=["paper", "zero", "constant", "file"])
    p.add_argument("--disturbance-value", type=_finite_float, help="value of a constant disturbance (from 5 s)")
    p.add_argument("--disturbance-file", type=Path, help="CSV t_s,roll,pitch,yaw (implies --disturbance file)")
    p.add_argument("--disturbance-unit", choices=["torque", "acceleration", "channel"])
    p.add_argument("--disturbance-scale", type=_finite_float, help="multiply the disturbance profile")
    p.add_argument("--initial-deg", type=_finite_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"))
    p.add_argument("--initial-rate-deg-s", type=_finite_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"))
    p.add_argument("--duration", type=_positive_float, help="simulated seconds (default 20)")
    p.add_argument("--noise-att-deg", type=_nonnegative_float, help="measured Euler-angle noise, deg (1 sigma)")
    p.add_argument("--noise-rate-deg-s", type=_nonnegative_float, help="measured body-rate noise, deg/s (1 sigma)")
    lat = p.add_mutually_exclusive_group()
    lat.add_argument("--delay-ms", type=_nonnegative_float, help="measurement latency, ms (rounded to whole samples)")
    lat.add_argument("--sensor-delay-s", type=_nonnegative_float, help="the same latency in s")
    p.add_argument("--attitude-filter-s", type=_nonnegative_float,
                   help="complementary filter on the measured attitude, time constant s (0 = off; default: the set's)")
    p.add_argument("--noise-seed", type=_positive_int, help="seed of the measurement noise (runs are reproducible)")
    p.add_argument("--variants", default="ndo,no_ndo,full_info", help="comma-separated subset")
    p.add_argument("--plot-dir", type=Path, default=Path(plot_dir), help="where the PNGs go")
    p.add_argument("--no-plots", action="store_true", help="do not write figures")
    p.add_argument("--fail-on-divergence", action="store_true", help=f"exit {EXIT_DIVERGED} if a run diverged")


def _add_vehicle_args(p: argparse.ArgumentParser) -> None:
    """How to reach, check, engage and hand back a vehicle: shared by `run` and `identify`."""
    p.add_argument("--connect", metavar="URL", default="udpin:127.0.0.1:14540",
                     help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or DEVICE,BAUD "
                     "(default udpin:127.0.0.1:14540, PX4 SITL's offboard link)")
    p.add_argument("--output", choices=["rates", "attitude", "actuator"],
                     help="rates: body-rate setpoints (default); attitude: attitude setpoints; "
                     "actuator: torque channels (sim-bridge only)")
    p.add_argument("--params", help="parameter file or shipped set (default: the shipped design for --output)")
    p.add_argument("--rate", type=_positive_float, metavar="HZ",
                     help="the ATTITUDE rate to ask for (default: the design's sample rate)")
    p.add_argument("--attitude-filter-s", type=_nonnegative_float,
                   help="complementary filter on the measured attitude, time constant s (0 = off; default: the set's)")
    p.add_argument("--engage", action="store_true", help="switch the vehicle to OFFBOARD / GUIDED_NOGPS ourselves")
    p.add_argument("--arm", action="store_true", help="with --engage: arm (retried until the vehicle is ready)")
    p.add_argument("--takeoff", type=_positive_float, metavar="ALT", help="with --engage --arm: climb ALT m")
    p.add_argument("--configure", action="store_true",
                     help="set the vehicle's failsafe parameters this service needs (prints old and new values)")
    p.add_argument("--hold-mode", help="hand-back mode (default: PX4 LOITER = Hold; ArduPilot BRAKE, else GUIDED); "
                   "stick modes (POSCTL, ALTCTL, LOITER, ALT_HOLD) only if you name them")
    p.add_argument("--max-tilt-deg", type=_positive_float, default=45.0, help="envelope: hand back beyond this tilt")
    p.add_argument("--max-rate-deg-s", type=_positive_float, default=250.0, help="envelope: largest body rate")
    p.add_argument("--stale-s", type=_positive_float, default=0.5, help="hand back after this long without ATTITUDE")
    p.add_argument("--wait", type=_positive_float, default=30.0, help="seconds to wait for the vehicle's HEARTBEAT")
    p.add_argument("--arm-timeout", type=_positive_float, default=120.0, help="seconds to keep retrying to arm")
    p.add_argument("--status-interval", type=_positive_float, default=5.0, help="seconds between status lines")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_security_args(p)
    rt = p.add_argument_group("real time (Linux; needs root, CAP_SYS_NICE or an rtprio limit)")
    rt.add_argument("--rt-priority", type=_positive_int, metavar="N",
                    help="run under SCHED_FIFO at priority N (1-99): a sample preempts every time-shared task")
    rt.add_argument("--cpu", metavar="LIST", help="pin the service to these cores, e.g. 3 or 2-3")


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

    sim = sub.add_parser("simulate", help="run the paper's Sec. VI experiment offline (three variants)")
    _add_experiment_args(sim, plot_dir="simulate-out")
    sim.add_argument("--substeps", type=_positive_int, help="RK4 steps per control sample")
    sim.add_argument(
        "--no-omega-r-feedback",
        action="store_true",
        help="the controller's gyroscopic term uses Omega_r = 0 (as over MAVLink, which has no rotor speeds)",
    )
    sim.add_argument("--workers", type=_positive_int, help="processes for the variants (default: up to 3)")
    sim.add_argument(
        "--capacity",
        action="store_true",
        help="also find the largest scale of the disturbance profile the NDO variant rejects",
    )

    loop = sub.add_parser(
        "loopback",
        help="run the Sec. VI experiment over MAVLink against the bundled plant (sim-bridge, lockstep)",
    )
    _add_experiment_args(loop, plot_dir="loopback-out")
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
    loop.add_argument("--att-gain", type=_positive_float, default=6.0, help="attitude: the autopilot's attitude P")
    loop.add_argument("--tau", type=_positive_float, default=0.05, help="rates: the rate loop time constant, s")
    loop.add_argument(
        "--compare-offline", action="store_true", help="also run offline and report the largest angle differences"
    )

    bench = sub.add_parser("bench", help="benchmarks: controller step time, simulation speed, the loop over MAVLink")
    bench.add_argument("what", choices=["step", "sim", "loop"])
    bench.add_argument("--params", default="paper")
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--samples", type=_positive_int, default=20000, help="steps timed (bench step)")
    bench.add_argument("--repeats", type=_positive_int, default=1, help="experiment repeats (bench sim)")
    bench.add_argument("--workers", type=_positive_int)
    bench.add_argument("--rate", type=_positive_float, default=250.0, help="bench loop: ATTITUDE rate, Hz")
    bench.add_argument("--seconds", type=_positive_float, default=30.0, help="bench loop: seconds measured")
    bench.add_argument("--peer", default="ours", choices=["ours", "pymavlink", "floor", "mavsdk"],
                       help="bench loop: our service, a minimal pymavlink loop, a no-decode floor, or MAVSDK 4.x")
    bench.add_argument("--rt-priority", type=_positive_int, metavar="N",
                       help="bench loop: the peer under SCHED_FIFO N (ours by its own --rt-priority, the others set "
                       "from outside, as chrt does); the bridge and the relay stay time-shared")

    run = sub.add_parser(
        "run",
        help="the flight service: fly a PX4 / ArduPilot vehicle (or sim-bridge) over MAVLink until Ctrl-C",
        description="Attach (default: take over when the vehicle is put in OFFBOARD / GUIDED_NOGPS) or --engage. "
        "Ctrl-C or SIGTERM hands the vehicle back to a hold mode (PX4 Hold; ArduPilot BRAKE, else GUIDED).",
    )
    _add_vehicle_args(run)
    run.add_argument("--axes", default="roll,pitch,yaw",
                     help="axes the paper's law flies (the others hold zero rate / level / heading)")
    run.add_argument("--ref-deg", type=_finite_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                     help="fixed reference; yaw is an offset from the heading held at engage")
    run.add_argument("--ref-file", type=Path, help="reference steps: CSV t_s,roll_deg,pitch_deg,yaw_deg")
    run.add_argument("--ref-sine", action="append", default=[], metavar="AXIS:AMP_DEG:FREQ_HZ",
                     help="add a sine to the reference (repeatable)")
    live = run.add_argument_group("live tuning and telemetry")
    live.add_argument("--telemetry-hz", type=_nonnegative_float, default=10.0,
                      help="controller internals as NAMED_VALUE_FLOAT / DEBUG_FLOAT_ARRAY, Hz (0 = off; default 10)")
    live.add_argument("--telemetry-names", default="DHAT,ERR", metavar="GROUPS",
                      help="which internals also go out as NAMED_VALUE_FLOAT: comma-separated of REF, ERR, V, DHAT, "
                      "U, SAT, LAT, or 'none' (default DHAT,ERR; all of them are in DEBUG_FLOAT_ARRAY OFB_CTL)")
    live.add_argument("--resume-params", action="store_true",
                      help="apply the values tuned live at the last run (stored in the parameter or state file)")
    live.add_argument("--tune-state", type=Path, metavar="FILE",
                      help="where live-tuned values of a shipped preset are kept "
                      "(default $XDG_STATE_HOME/offboard/NAME.tuned.toml)")
    live.add_argument("--no-persist", action="store_true", help="do not write live-tuned values anywhere")
    live.add_argument("--mqtt", metavar="URL", help="JSON telemetry to an MQTT broker, mqtt://HOST:PORT "
                      "(topics offboard/SYSID/telemetry and /status)")
    live.add_argument("--mqtt-reference", action="store_true",
                      help="with --mqtt: take reference offsets from offboard/SYSID/reference (inside the envelope)")
    live.add_argument("--tlog", type=Path, metavar="FILE",
                      help="record every MAVLink frame sent and received (QGroundControl/MAVProxy .tlog format)")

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
        pp.add_argument("--rate", type=_positive_float, metavar="HZ", help="the rate flown (default: the design's)")
        pp.add_argument("--format", choices=["qgc", "mavproxy"], help="default: from the suffix (.params / .parm)")
        pp.add_argument("--flavour", choices=["px4", "ardupilot"], default="px4",
                        help="integer encoding of the vehicle flown (affects only what is served, not the file)")
        pp.add_argument("--tune-state", type=Path, metavar="FILE", help="state file of a shipped preset's tuned values")
        if name == "export":
            pp.add_argument("--sysid", type=_positive_int, default=1, help="vehicle id written (QGC format)")
            pp.add_argument("--resume-params", action="store_true", help="with the tuned values stored")

    sweep = sub.add_parser(
        "sweep",
        help="a robustness campaign: many offline runs over a grid / sample (TOML), results in Parquet; "
        "`offboard sweep report DIR` draws the maps",
        description="offboard sweep CONFIG --out DIR [--workers N | --scheduler URL|local] [--json]; "
        "offboard sweep report DIR [--out DIR]",
    )
    sweep.add_argument("target", nargs="+", metavar="CONFIG | report DIR")
    sweep.add_argument("--out", type=Path, help="results directory (campaign) / figures directory (report)")
    where = sweep.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, help="processes of the in-process pool (default: all cores)")
    where.add_argument("--scheduler", metavar="URL|local",
                       help="Dask: tcp://HOST:PORT of a scheduler, or 'local' for a LocalCluster on 127.0.0.1")
    sweep.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    plot = sub.add_parser(
        "plot",
        help="draw a recorded flight (offboard run --tlog FILE): attitude, reference and the NDO's estimate",
    )
    plot.add_argument("tlog", type=Path, metavar="FILE.tlog")
    plot.add_argument("--out", type=Path, help="PNG to write (default: FILE.png beside the record)")
    plot.add_argument("--json", action="store_true", help="print a summary of the record as JSON on stdout")

    ident = sub.add_parser(
        "identify",
        help="fly doublets one axis at a time, fit the autopilot's inner loop, write a parameter file for run",
        description="With the vehicle airborne (--engage --arm --takeoff ALT, or attached when the pilot switches "
        "to OFFBOARD / GUIDED_NOGPS), excite each axis with bounded doublets, hand back, fit first order + delay "
        "(rates) or second order + delay (attitude), check the fit on data not used to fit, write the design.",
    )
    _add_vehicle_args(ident)
    ident.add_argument("--axes", default="roll,pitch,yaw", help="axes to identify, one after the other")
    ident.add_argument("--amplitude", type=_positive_float,
                       help="doublet amplitude: deg/s (rates, default 10) or deg (attitude, default 3); small "
                       "enough that the loop stays linear (the bundled vehicle saturates its 24 N near 14 deg/s)")
    ident.add_argument("--out", type=Path, help="the parameter file to write (default identified-OUTPUT.toml)")
    ident.add_argument("--min-vaf", type=_positive_float, default=0.9,
                       help="refuse a fit whose variance accounted for on the check doublets is below this")

    des = sub.add_parser("design", help="print a parameter set's design (poles, pre-controller, checks)")
    des.add_argument("--params", default="paper")
    des.add_argument("--ts", type=_positive_float)
    des.add_argument("--output", choices=["actuator", "rates", "attitude"],
                     help="the loop below (default: the file's [inner_loop] output, else actuator): sets the model "
                     "the delay margin is computed on")
    return parser


def _scenario_from_args(args: argparse.Namespace) -> tuple[Any, Any]:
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


def _variants(args: argparse.Namespace) -> list[str]:
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in ("ndo", "no_ndo", "full_info")]
    if bad or not variants:
        raise ControlError(f"--variants: unknown variant(s) {', '.join(bad) or '(none)'}; use ndo,no_ndo,full_info")
    return variants


def _progress_bar(total: int, desc: str) -> Any:
    """A tqdm bar on an interactive stderr for long runs, else None."""
    if not (sys.stderr.isatty() and total > 20000):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="sample", desc=desc, file=sys.stderr, leave=False)


def _check_plot_dir(args: argparse.Namespace) -> None:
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


def _emit(report: dict[str, Any], args: argparse.Namespace, command: str, figures: Any = None) -> int:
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


def _cmd_simulate(args: argparse.Namespace) -> int:
    from offboard.experiments.capacity import disturbance_capacity
    from offboard.experiments.experiment import run_experiment

    pset, sc = _scenario_from_args(args)
    variants = _variants(args)
    _check_plot_dir(args)
    workers = args.workers or min(3, os.cpu_count() or 1)
    bar = _progress_bar(sc.n_samples * len(variants), "simulate")
    try:
        result = run_experiment(pset, sc, variants, progress=bar.update if bar else None, workers=workers)
    finally:
        if bar is not None:
            bar.close()
    report = result.report()
    if args.capacity:
        report["capacity"] = disturbance_capacity(pset, sc)
    figures = None
    if not args.no_plots:
        from offboard.experiments.plots import write_figures

        def figures() -> list[Path]:
            return write_figures(result, args.plot_dir)

    return _emit(report, args, "simulate", figures)


def _cmd_loopback(args: argparse.Namespace) -> int:
    from offboard.experiments.loopback import OutputMode, compare_with_offline, run_loopback

    pset, sc = _scenario_from_args(args)
    variants = _variants(args)
    _check_plot_dir(args)
    bar = _progress_bar(sc.n_samples * len(variants), "loopback")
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

    code = _emit(report, args, "loopback", figures)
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


def _cmd_bench(args: argparse.Namespace) -> int:
    from offboard.bench import bench_sim, bench_step

    if args.what == "loop":
        from offboard.experiments.loop_bench import bench_loop

        if not 1.0 <= args.rate <= 2000.0:
            raise UsageError("--rate must be in 1..2000 Hz")
        from offboard.service.realtime import check_priority

        if args.rt_priority is not None:
            check_priority(args.rt_priority)
        res = bench_loop(args.rate, args.seconds, args.peer, rt_priority=args.rt_priority)
    elif args.what == "step":
        res = bench_step(args.params, samples=args.samples)
    else:
        res = bench_sim(args.params, workers=args.workers, repeats=args.repeats)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>24}: {v}")
    return EXIT_OK


_DEFAULT_RUN_PARAMS = {"rates": "rates", "attitude": "attitude", "actuator": "flyable"}
_PRESET_RATES_HZ = {50: "_50hz", 100: "", 250: "_250hz"}  # rates / attitude presets, NDO chosen per rate


def _default_params(output: str, rate_hz: float | None) -> str:
    """The shipped design for ``output``: for rates/attitude the preset nearest the asked rate (100 Hz if none)."""
    base = _DEFAULT_RUN_PARAMS[output]
    if output == "actuator":
        return base
    nearest = min(_PRESET_RATES_HZ, key=lambda hz: abs(hz - (rate_hz or 100.0)))
    return base + _PRESET_RATES_HZ[nearest]


def _run_config(args: argparse.Namespace) -> tuple[Any, Any]:
    from offboard.control.params import load_param_set
    from offboard.link.transport import parse_url
    from offboard.service.flight import Envelope
    from offboard.service.reference import build_reference
    from offboard.service.supervisor import RunConfig

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(message)s", stream=sys.stderr)
    from offboard.buildinfo import describe

    logging.getLogger("offboard").info("%s", describe())
    parse_url(args.connect)
    if getattr(args, "mqtt", None) is not None:
        from offboard.service.mqtt import parse_mqtt_url

        parse_mqtt_url(args.mqtt)
    if getattr(args, "mqtt_reference", False) and getattr(args, "mqtt", None) is None:
        raise UsageError("--mqtt-reference needs --mqtt URL")
    if args.arm and not args.engage:
        raise UsageError("--arm needs --engage (in attach mode the pilot arms)")
    if args.takeoff is not None and not args.arm:
        raise UsageError("--takeoff needs --engage --arm")
    names = _axes(args.axes)
    pset = load_param_set(args.params or _default_params(args.output or "rates", args.rate))
    if args.attitude_filter_s is not None:
        pset = dataclasses.replace(pset, attitude_filter_s=args.attitude_filter_s)
    output = args.output or pset.inner_loop.output or "rates"
    tilt = math.radians(args.max_tilt_deg)
    if not tilt < math.radians(80.0):
        raise UsageError("--max-tilt-deg must be < 80")
    ref_limit = min(tilt * 0.8, pset.inner_loop.tilt_limit_rad)
    reference = build_reference(
        getattr(args, "ref_deg", None), getattr(args, "ref_file", None), getattr(args, "ref_sine", []), ref_limit
    )
    hold = args.hold_mode.upper() if args.hold_mode else None
    if args.rate is not None and not 1.0 <= args.rate <= 1000.0:
        raise UsageError("--rate must be in 1..1000 Hz")
    config = RunConfig(
        connect=args.connect,
        output=output,
        rate_hz=args.rate,
        engage=args.engage,
        arm=args.arm,
        takeoff_m=args.takeoff,
        configure=args.configure,
        axes=("roll" in names, "pitch" in names, "yaw" in names),
        reference=reference,
        hold_mode=hold,
        envelope=Envelope(max_tilt_rad=tilt, max_rate_rad_s=math.radians(args.max_rate_deg_s)),
        stale_s=args.stale_s,
        wait_s=args.wait,
        arm_timeout_s=args.arm_timeout,
        status_interval_s=args.status_interval,
        telemetry_hz=getattr(args, "telemetry_hz", 10.0),
        telemetry_names=_telemetry_names(getattr(args, "telemetry_names", "DHAT,ERR")),
        tune_state=getattr(args, "tune_state", None),
        resume_params=getattr(args, "resume_params", False),
        persist=not getattr(args, "no_persist", False),
        tlog=getattr(args, "tlog", None),
        mqtt=getattr(args, "mqtt", None),
        mqtt_reference=getattr(args, "mqtt_reference", False),
        security=security_from_args(args),
    )
    return pset, config


def _telemetry_names(text: str) -> tuple[str, ...]:
    from offboard.service.telemetry import NAMED_GROUPS

    names = tuple(n.strip().upper() for n in text.split(",") if n.strip() and n.strip().lower() != "none")
    bad = [n for n in names if n not in NAMED_GROUPS]
    if bad:
        raise UsageError(f"--telemetry-names: unknown {', '.join(bad)}; use a subset of {', '.join(NAMED_GROUPS)}")
    return names


def _axes(text: str) -> list[str]:
    names = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in names if a not in ("roll", "pitch", "yaw")]
    if bad or not names:
        raise UsageError(f"--axes: unknown axis {', '.join(bad) or '(none)'}; use a subset of roll,pitch,yaw")
    return names


def _cmd_identify(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from offboard.service.identify import IdentifyConfig, run_identification
    from offboard.service.run import serve

    pset, run_cfg = _run_config(args)
    if run_cfg.output not in ("rates", "attitude"):
        raise UsageError("offboard identify flies --output rates or attitude (the loops under them)")
    axes = tuple(("roll", "pitch", "yaw").index(a) for a in _axes(args.axes))
    amp = args.amplitude if args.amplitude is not None else (10.0 if run_cfg.output == "rates" else 3.0)
    if run_cfg.output == "attitude" and amp > math.degrees(pset.inner_loop.tilt_limit_rad):
        raise UsageError(f"--amplitude {amp:g} deg exceeds the tilt limit")
    if not 0.0 < args.min_vaf < 1.0:
        raise UsageError("--min-vaf must be in (0, 1)")
    cfg = IdentifyConfig(
        run=replace(run_cfg, axes=(True, True, True), persist=False),
        axes=axes,
        amplitude=math.radians(amp),
        out=args.out or Path(f"identified-{run_cfg.output}.toml"),
        min_vaf=args.min_vaf,
    )
    _go_realtime(args)
    return run_identification(pset, cfg, serve)


def _go_realtime(args: argparse.Namespace) -> None:
    """--rt-priority / --cpu, before the event loop starts (its threads inherit them)."""
    from offboard.service.realtime import Realtime, apply_realtime, parse_cpus

    cpu = getattr(args, "cpu", None)
    rt = Realtime(priority=getattr(args, "rt_priority", None), cpus=parse_cpus(cpu) if cpu is not None else None)
    for line in apply_realtime(rt):
        logging.getLogger("offboard").info("real time: %s", line)


def _cmd_run(args: argparse.Namespace) -> int:
    from offboard.service.run import run_service

    pset, config = _run_config(args)
    _go_realtime(args)
    return run_service(pset, config)


def _cmd_design(args: argparse.Namespace) -> int:
    from offboard.control.margins import delay_margin
    from offboard.control.params import load_param_set
    from offboard.service.modes import output_setup

    pset = load_param_set(args.params)
    design = pset.design_at(args.ts)
    output = args.output or pset.inner_loop.output or "actuator"
    model = output_setup(output, pset.inner_loop, design.ts_s, vehicle=pset.controller_vehicle).model
    summary = design.summary()
    n_max = 30
    predicted = pset.inner_loop.delay_samples(design.ts_s) if output != "actuator" else 0
    margins = {
        src: delay_margin(design, model, source=src, n_max=n_max, predicted_samples=predicted)
        for src in ("ndo", "none")
    }
    summary["delay_margin"] = {
        "output": output,
        "note": f"largest command delay (samples) from which the loop on its own model still returns to rest; "
        f"{n_max} means at least {n_max}; the predictor assumes predicted_samples ([inner_loop] delay_s)",
        "predicted_samples": predicted,
        "samples": {"ndo": margins["ndo"], "no_ndo": margins["none"]},
        "seconds": {k: (None if v is None else round(v * design.ts_s, 6)) for k, v in
                    (("ndo", margins["ndo"]), ("no_ndo", margins["none"]))},
    }
    print(json.dumps(summary, indent=2))
    return EXIT_OK


def _cmd_params(args: argparse.Namespace) -> int:
    from offboard.control.params import load_param_set
    from offboard.link.params import ParamError
    from offboard.service.param_files import format_for, read_param_file, write_param_file
    from offboard.service.param_store import NOT_PERSISTED, TuneStore
    from offboard.service.tuning import offline_tuner

    pset = load_param_set(args.params or _default_params(args.output, args.rate))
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


def _cmd_sweep(args: argparse.Namespace) -> int:
    target = args.target
    if target[0] == "report":
        if len(target) != 2:
            raise UsageError("offboard sweep report DIR [--out DIR]")
        from offboard.campaign.execute import read_results
        from offboard.campaign.report import draw_maps, summarize

        results = Path(target[1])
        table = read_results(results)
        rep = summarize(table)
        figures = draw_maps(table, args.out or (results if results.is_dir() else results.parent))
        rep["figures"] = [str(f) for f in figures]
        if args.json:
            print(json.dumps(rep, indent=2))
        else:
            _print_sweep_report(rep)
        return EXIT_OK
    if len(target) != 1:
        raise UsageError("offboard sweep CONFIG --out DIR (or: offboard sweep report DIR)")
    if args.out is None:
        raise UsageError("offboard sweep CONFIG needs --out DIR")
    from offboard.campaign.config import load_campaign
    from offboard.campaign.execute import run_campaign
    from offboard.control.params import load_param_set

    campaign = load_campaign(Path(target[0]))
    for p in campaign.params:
        load_param_set(p)  # a bad design is a usage error now, not a thousand failed runs
    summary = run_campaign(campaign, args.out, workers=args.workers, scheduler=args.scheduler,
                           progress=not (args.no_progress or args.json))
    if args.json:
        print(json.dumps(summary.as_json()))
    else:
        fr = ", ".join(f"{v} {x:.3f}" for v, x in summary.stable_fraction.items())
        print(f"{summary.runs} runs ({summary.computed_now} computed now, {summary.failed} failed) in "
              f"{summary.wall_s:.1f} s, {summary.runs_per_s:.2f} runs/s; stable fraction: {fr} -> "
              f"{args.out / 'runs.parquet'}")
    return EXIT_OK


def _print_sweep_report(summary: dict[str, Any]) -> None:
    print(f"{summary['runs']} runs, {summary['failed']} failed; axes: {', '.join(summary['axes'])}")
    for params, d in summary["designs"].items():
        for v, s in d.items():
            print(f"{params} / {v}: stable in {100 * (s['stable_fraction'] or 0):.1f} % of runs")
            for a, m in s["along"].items():
                print(f"  {a}: every run stable for {m['all_stable_from']} .. {m['all_stable_to']}; first unstable "
                      f"below {m['first_unstable_below']}, above {m['first_unstable_above']}")
            w = s["worst_stable"]
            if w:
                print(f"  worst stable run: #{w['run_id']} peak {w['peak_deg']:.3g} deg")
            if s["diverged_runs"]:
                print(f"  diverged: runs {s['diverged_runs'][:10]}{' …' if len(s['diverged_runs']) > 10 else ''}")
    for f in summary.get("figures", []):
        print(f"figure: {f}")


def _cmd_plot(args: argparse.Namespace) -> int:
    from offboard.experiments.flight_record import plot_flight, read_flight

    rec = read_flight(args.tlog)
    out = plot_flight(rec, args.out or args.tlog.with_suffix(".png"), title=args.tlog.name)
    summary = rec.summary() | {"figure": str(out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        pk = summary["peak_abs_deg"]
        print(f"{summary['attitude_samples']} ATTITUDE and {summary['controller_samples']} OFB_CTL samples; "
              f"peak |roll| {pk['roll']:.2f} deg, |pitch| {pk['pitch']:.2f} deg -> {out}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            return _cmd_simulate(args)
        if args.command == "loopback":
            return _cmd_loopback(args)
        if args.command == "bench":
            return _cmd_bench(args)
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "identify":
            return _cmd_identify(args)
        if args.command == "plot":
            return _cmd_plot(args)
        if args.command == "params":
            return _cmd_params(args)
        if args.command == "sweep":
            return _cmd_sweep(args)
        return _cmd_design(args)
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


if __name__ == "__main__":
    sys.exit(main())

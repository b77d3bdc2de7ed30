"""What `run` and `identify` share: how to reach, check, engage and hand back a vehicle (the options and the
service's RunConfig made of them), the shipped design to fly by default, and going real time."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
from typing import TYPE_CHECKING, Any

from offboard.cli.common import nonnegative_float, positive_float, positive_int
from offboard.errors import UsageError
from offboard.link.security_args import add_security_args, security_from_args

if TYPE_CHECKING:
    from offboard.control.controller import Law

__all__ = ["add_vehicle_args", "default_params", "go_realtime", "parse_axes", "run_config"]


def add_vehicle_args(p: argparse.ArgumentParser) -> None:
    """How to reach, check, engage and hand back a vehicle: shared by `run` and `identify`."""
    p.add_argument("--connect", metavar="URL", default="udpin:127.0.0.1:14540",
                     help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or DEVICE,BAUD "
                     "(default udpin:127.0.0.1:14540, PX4 SITL's offboard link)")
    p.add_argument("--output", choices=["rates", "attitude", "actuator"],
                     help="rates: body-rate setpoints (default); attitude: attitude setpoints; "
                     "actuator: torque channels (sim-bridge only)")
    p.add_argument("--params", help="parameter file or shipped set (default: the shipped design for --output)")
    p.add_argument("--law", choices=["paper", "p", "autopilot"], default="paper",
                   help="paper: the NDO + I/O-linearizing controller (default); the baselines, flown the same way: "
                   "p: a proportional attitude loop on body rates (rates output; gains by the 60° phase-margin "
                   "rule on the file's inner loop, or --p-gain), autopilot: the reference as the attitude "
                   "setpoint, the autopilot's own controller (attitude output)")
    p.add_argument("--p-gain", type=positive_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                   help="--law p: the gains, 1/s (default: the phase-margin rule, offboard.control.baseline)")
    p.add_argument("--rate", type=positive_float, metavar="HZ",
                     help="the ATTITUDE rate to ask for (default: the design's sample rate)")
    p.add_argument("--attitude-filter-s", type=nonnegative_float,
                   help="complementary filter on the measured attitude, time constant s (0 = off; default: the set's)")
    p.add_argument("--engage", action="store_true", help="switch the vehicle to OFFBOARD / GUIDED_NOGPS ourselves")
    p.add_argument("--arm", action="store_true", help="with --engage: arm (retried until the vehicle is ready)")
    p.add_argument("--takeoff", type=positive_float, metavar="ALT", help="with --engage --arm: climb ALT m")
    p.add_argument("--configure", action="store_true",
                     help="set the vehicle's failsafe parameters this service needs (prints old and new values)")
    p.add_argument("--hold-mode", help="hand-back mode (default: PX4 LOITER = Hold; ArduPilot BRAKE, else GUIDED); "
                   "stick modes (POSCTL, ALTCTL, LOITER, ALT_HOLD) only if you name them")
    p.add_argument("--max-tilt-deg", type=positive_float, default=45.0, help="envelope: hand back beyond this tilt")
    p.add_argument("--max-rate-deg-s", type=positive_float, default=250.0, help="envelope: largest body rate")
    p.add_argument("--stale-s", type=positive_float, default=0.5, help="hand back after this long without ATTITUDE")
    p.add_argument("--wait", type=positive_float, default=30.0, help="seconds to wait for the vehicle's HEARTBEAT")
    p.add_argument("--arm-timeout", type=positive_float, default=120.0, help="seconds to keep retrying to arm")
    p.add_argument("--status-interval", type=positive_float, default=5.0, help="seconds between status lines")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_security_args(p)
    rt = p.add_argument_group("real time (Linux; needs root, CAP_SYS_NICE or an rtprio limit)")
    rt.add_argument("--rt-priority", type=positive_int, metavar="N",
                    help="run under SCHED_FIFO at priority N (1-99): a sample preempts every time-shared task")
    rt.add_argument("--cpu", metavar="LIST", help="pin the service to these cores, e.g. 3 or 2-3")


def default_params(output: str, rate_hz: float | None) -> str:
    """The shipped design for ``output`` before the autopilot is known (the service picks the autopilot's own
    preset at the handshake when there is one: offboard.service.presets)."""
    from offboard.service.presets import preset_name

    return preset_name(output, rate_hz)


def run_config(args: argparse.Namespace) -> tuple[Any, Any]:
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
    names = parse_axes(args.axes)
    pset = load_param_set(args.params or default_params(args.output or "rates", args.rate))
    if args.attitude_filter_s is not None:
        pset = dataclasses.replace(pset, attitude_filter_s=args.attitude_filter_s)
    law: Law = getattr(args, "law", "paper")
    from offboard.service.modes import LAW_OUTPUT, check_law

    output = args.output or LAW_OUTPUT.get(law) or pset.inner_loop.output or "rates"
    check_law(law, output)
    if getattr(args, "no_ndo", False) and law != "paper":
        raise UsageError(f"--no-ndo is an option of the paper's law; --law {law} has no observer")
    p_gain = None
    if getattr(args, "p_gain", None) is not None:
        if law != "p":
            raise UsageError("--p-gain is the gain of --law p")
        p_gain = (args.p_gain[0], args.p_gain[1], args.p_gain[2])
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
        law=law,
        p_gain=p_gain,
        flavour_preset=args.params is None,
        ndo=not getattr(args, "no_ndo", False),
        attitude_filter_s=args.attitude_filter_s,
    )
    return pset, config


def _telemetry_names(text: str) -> tuple[str, ...]:
    from offboard.service.telemetry import NAMED_GROUPS

    names = tuple(n.strip().upper() for n in text.split(",") if n.strip() and n.strip().lower() != "none")
    bad = [n for n in names if n not in NAMED_GROUPS]
    if bad:
        raise UsageError(f"--telemetry-names: unknown {', '.join(bad)}; use a subset of {', '.join(NAMED_GROUPS)}")
    return names


def parse_axes(text: str) -> list[str]:
    names = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in names if a not in ("roll", "pitch", "yaw")]
    if bad or not names:
        raise UsageError(f"--axes: unknown axis {', '.join(bad) or '(none)'}; use a subset of roll,pitch,yaw")
    return names


def go_realtime(args: argparse.Namespace) -> None:
    """--rt-priority / --cpu, before the event loop starts (its threads inherit them)."""
    from offboard.service.realtime import Realtime, apply_realtime, parse_cpus

    cpu = getattr(args, "cpu", None)
    rt = Realtime(priority=getattr(args, "rt_priority", None), cpus=parse_cpus(cpu) if cpu is not None else None)
    for line in apply_realtime(rt):
        logging.getLogger("offboard").info("real time: %s", line)

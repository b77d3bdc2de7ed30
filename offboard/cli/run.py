"""`offboard run`: the flight service — fly a PX4 / ArduPilot vehicle (or sim-bridge) over MAVLink until Ctrl-C."""

from __future__ import annotations

import argparse
from pathlib import Path

from offboard.cli.common import Subparsers, finite_float, nonnegative_float
from offboard.cli.vehicle import add_vehicle_args, go_realtime, run_config

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    parser = sub.add_parser(
        "run",
        help="the flight service: fly a PX4 / ArduPilot vehicle (or sim-bridge) over MAVLink until Ctrl-C",
        description="Attach (default: take over when the vehicle is put in OFFBOARD / GUIDED_NOGPS) or --engage. "
        "Ctrl-C or SIGTERM hands the vehicle back to a hold mode (PX4 Hold; ArduPilot BRAKE, else GUIDED).",
    )
    add_vehicle_args(parser)
    parser.add_argument("--axes", default="roll,pitch,yaw",
                        help="axes the paper's law flies (the others hold zero rate / level / heading)")
    parser.add_argument("--ref-deg", type=finite_float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                        help="fixed reference; yaw is an offset from the heading held at engage")
    parser.add_argument("--ref-file", type=Path, help="reference steps: CSV t_s,roll_deg,pitch_deg,yaw_deg")
    parser.add_argument("--ref-sine", action="append", default=[], metavar="AXIS:AMP_DEG:FREQ_HZ",
                        help="add a sine to the reference (repeatable)")
    parser.add_argument("--no-ndo", action="store_true",
                        help="fly the law without the disturbance observer (d̂ = 0; NDO_ON = 0, which turns it back "
                        "on live): the paper's comparison, one flag apart")
    live = parser.add_argument_group("live tuning and telemetry")
    live.add_argument("--telemetry-hz", type=nonnegative_float, default=10.0,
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


def run(args: argparse.Namespace) -> int:
    from offboard.service.run import run_service

    pset, config = run_config(args)
    go_realtime(args)
    return run_service(pset, config)

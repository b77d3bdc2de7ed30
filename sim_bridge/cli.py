"""`sim-bridge`: the bundled quadrotor as a MAVLink autopilot (PX4- or ArduPilot-like)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from collections.abc import Sequence

from offboard.control.errors import ControlError
from offboard.control.params import ParamSet, load_param_set, parse_param_set
from offboard.errors import OffboardError
from offboard.link.security_args import add_security_args, security_from_args

__all__ = ["main"]

DEFAULT_URL = "udpout:127.0.0.1:14540"


def default_param_set() -> ParamSet:
    """Table I vehicle, level start, no disturbance, 24 N per channel."""
    return parse_param_set(
        {
            "name": "table1",
            "design": {"ts_s": 0.001, "rho": [1.0, -0.99, 0.0098], "closed_loop_den": [-0.9, -0.02], "ndo_gain": 0.35},
            "limits": {"saturation": 24.0},
        }
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim-bridge", description=__doc__)
    p.add_argument("--flavour", choices=["px4", "ardupilot"], default="px4", help="autopilot to imitate")
    p.add_argument(
        "--connect",
        action="append",
        metavar="URL",
        help=f"udpout:H:P, udpin:H:P, tcpin:H:P or tcp:H:P; repeatable (default {DEFAULT_URL})",
    )
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--compid", type=int, default=1, help="autopilot component id (MAVSDK needs 1)")
    p.add_argument("--lockstep", action="store_true", help="advance one control sample per received setpoint")
    p.add_argument("--calibrated", action="store_true",
                   help="inner loops per axis, delays and ATTITUDE timing as the flavour's real SITL showed "
                        "(PX4 SIH, ArduCopter SITL; sim_bridge.calibration): SIM_* defaults, still settable")
    p.add_argument("--params", help="parameter file or shipped set (vehicle, limits, [scenario] start/disturbance)")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_security_args(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    from sim_bridge.bridge import BridgeConfig, SimBridge

    try:
        pset = load_param_set(args.params) if args.params else default_param_set()
        config = BridgeConfig(
            pset=pset,
            flavour=args.flavour,
            urls=tuple(args.connect or [DEFAULT_URL]),
            sysid=args.sysid,
            compid=args.compid,
            lockstep=args.lockstep,
            calibrated=args.calibrated,
            security=security_from_args(args),
        )
    except (ControlError, OffboardError, ValueError) as exc:
        print(f"sim-bridge: error: {exc}", file=sys.stderr)
        return 2

    async def run() -> None:
        bridge = SimBridge(config)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, bridge.stop)
        await bridge.run()

    try:
        asyncio.run(run())
    except OSError as exc:
        print(f"sim-bridge: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`offboard bench`: controller step time, simulation speed, the loop over MAVLink."""

from __future__ import annotations

import argparse
import json

from offboard.cli.common import EXIT_OK, Subparsers, positive_float, positive_int
from offboard.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    bench = sub.add_parser("bench", help="benchmarks: controller step time, simulation speed, the loop over MAVLink")
    bench.add_argument("what", choices=["step", "sim", "loop"])
    bench.add_argument("--params", default="paper")
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--samples", type=positive_int, default=20000, help="steps timed (bench step)")
    bench.add_argument("--repeats", type=positive_int, default=1, help="experiment repeats (bench sim)")
    bench.add_argument("--workers", type=positive_int)
    bench.add_argument("--rate", type=positive_float, default=250.0, help="bench loop: ATTITUDE rate, Hz")
    bench.add_argument("--seconds", type=positive_float, default=30.0, help="bench loop: seconds measured")
    bench.add_argument("--peer", default="ours", choices=["ours", "pymavlink", "floor", "mavsdk"],
                       help="bench loop: our service, a minimal pymavlink loop, a no-decode floor, or MAVSDK 4.x")
    bench.add_argument("--rt-priority", type=positive_int, metavar="N",
                       help="bench loop: the peer under SCHED_FIFO N (ours by its own --rt-priority, the others set "
                       "from outside, as chrt does); the bridge and the relay stay time-shared")


def run(args: argparse.Namespace) -> int:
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

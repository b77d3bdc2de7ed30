#!/usr/bin/env python3
"""Print the core's speed figures: controller step (µs) and the three-variant experiment (wall s).

Not a test: run it on a quiet machine and quote the medians. Usage:
    python3 benchmarks/bench_core.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import statistics

from offboard.bench import bench_sim, bench_step


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    steps = [bench_step("paper") for _ in range(args.repeats)]
    sims = [bench_sim("paper") for _ in range(args.repeats)]
    out = {
        "step_us_median": statistics.median(s["step_us_median"] for s in steps),
        "step_us_p99": statistics.median(s["step_us_p99"] for s in steps),
        "sim_wall_s": statistics.median(s["wall_s"] for s in sims),
        "sim_realtime_factor": statistics.median(s["realtime_factor"] for s in sims),
        "repeats": args.repeats,
        "machine": {k: steps[0][k] for k in ("python", "implementation", "machine", "cpus")},
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

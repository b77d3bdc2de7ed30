"""Memory per PARAM_SET: `offboard run` in control at 1 kHz against sim-bridge while a ground station sends
thousands of accepted PARAM_SETs (NDO_L, two values alternately: each one a new design swapped in bumplessly);
the service's resident memory every ``--every`` sets, the echoes counted, the loop's latency and missed samples
through the timing relay during the storm.

    python benchmarks/bench_param_storm.py [--sets 10000] [--per-s 100] [--every 1000] [--rate 1000] [--json]

A leak grows linearly with the sets; the allocator's settling does not: the figure that says which is the growth
over the second half of the storm (``late_bytes_per_set``), beside the first half's.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from typing import Any

from bench_soak import latency_us, read_param, vehicle_with_gcs  # this directory: the same vehicle and ground station
from pymavlink import mavutil

from offboard.cli.common import positive_float, positive_int
from offboard.experiments.loop_bench import TimingRelay, process_usage

PY = sys.executable
M = mavutil.mavlink


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", type=positive_int, default=10_000)
    ap.add_argument("--per-s", type=positive_float, default=100.0, help="PARAM_SETs a second")
    ap.add_argument("--every", type=positive_int, default=1000, help="resident memory every N sets")
    ap.add_argument("--rate", type=positive_float, default=1000.0, help="ATTITUDE rate flown, Hz")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    relay = TimingRelay(measuring=False)
    relay.start()
    bridge, gcs = vehicle_with_gcs(relay)
    svc = None
    try:
        svc = subprocess.Popen([PY, "-m", "offboard.cli", "run", "--connect", f"udpin:127.0.0.1:{relay.peer_port}",
                                "--engage", "--arm", "--configure", "--rate", f"{args.rate:g}", "--no-persist",
                                "--log-level", "WARNING"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        time.sleep(5.0)  # handshake, arming, in control
        base = read_param(gcs, "NDO_L")
        gains = (base, 1.25 * base)
        points: list[dict[str, Any]] = [{"sets": 0, "rss_mb": process_usage(svc.pid)[1]}]
        echoes = 0
        relay.measuring = True
        att0, ans0 = relay.attitudes, relay.answered
        t0 = time.monotonic()
        for i in range(args.sets):
            gcs.mav.param_set_send(1, 191, b"NDO_L", gains[i % 2], M.MAV_PARAM_TYPE_REAL32)
            due = t0 + (i + 1) / args.per_s
            while (left := due - time.monotonic()) > 0:
                m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=left)
                if m is not None and m.get_srcComponent() == 191 and m.param_id == "NDO_L":
                    echoes += 1
            if (i + 1) % args.every == 0:
                points.append({"sets": i + 1, "rss_mb": process_usage(svc.pid)[1],
                               "seconds": round(time.monotonic() - t0, 1)})
                print(json.dumps(points[-1]), flush=True)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # the last echoes
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
            if m is not None and m.get_srcComponent() == 191 and m.param_id == "NDO_L":
                echoes += 1
        relay.measuring = False
        att, ans = relay.attitudes - att0, relay.answered - ans0
        lat = relay.latency_s
        svc.send_signal(signal.SIGINT)
        out, _ = svc.communicate(timeout=30)
    finally:
        if svc is not None and svc.poll() is None:
            svc.kill()
        bridge.terminate()
        bridge.wait(10)
        gcs.close()
        relay.close()
    half = len(points) // 2

    def per_set(a: dict[str, Any], b: dict[str, Any]) -> float:
        return (b["rss_mb"] - a["rss_mb"]) * 2**20 / (b["sets"] - a["sets"]) if b["sets"] > a["sets"] else 0.0

    summary = {
        "rate_hz": args.rate, "sets": args.sets, "per_s": args.per_s, "echoes": echoes,
        "rss_mb_start": points[0]["rss_mb"], "rss_mb_end": points[-1]["rss_mb"],
        "early_bytes_per_set": per_set(points[0], points[half]),
        "late_bytes_per_set": per_set(points[half], points[-1]),
        "latency_us": latency_us(lat),
        "missed_fraction": max(0.0, 1.0 - ans / att) if att else 1.0,
        "handed_back_early": any("handing back" in ln and "stop requested" not in ln for ln in out.splitlines()),
    }
    print(json.dumps(summary), flush=True)
    if args.json:
        print(json.dumps({"points": points, "summary": summary}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

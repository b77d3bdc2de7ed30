"""Soak: `offboard run` at 1 kHz for minutes against sim-bridge, with the paper's disturbance on and a PARAM_SET
every few seconds from a ground station; per window: latency (p50/p99/max), samples missed, the service's
resident memory, the vehicle's roll RMS/peak; at the end, the .tlog's frame counts against the datagrams the
timing relay passed each way.

    python benchmarks/bench_soak.py [--minutes 10] [--rate 1000] [--param-every-s 5] [--json]

No drift means: the last window's latency, memory and error match the first's.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from offboard.experiments.loop_bench import TimingRelay, free_port, process_usage
from offboard.link.params import encode_param_value

PY = sys.executable
M = mavutil.mavlink


def quantile(values: list[float], p: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(p * (len(v) - 1)))] if v else math.nan


def count_tlog(path: Path, service_compid: int = 191) -> dict[str, int]:
    """Frames in the .tlog: sent by the service (component 191) and received (everyone else)."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    sent = received = 0
    try:
        while (m := log.recv_match(blocking=False)) is not None:
            if m.get_type() == "BAD_DATA":
                continue
            if m.get_srcComponent() == service_compid:
                sent += 1
            else:
                received += 1
    finally:
        log.close()
    return {"sent": sent, "received": received}


def latency_us(lat_s: list[float]) -> dict[str, float]:
    """p50, p99 and max of latencies in seconds, in µs."""
    return {"p50": quantile(lat_s, 0.5) * 1e6, "p99": quantile(lat_s, 0.99) * 1e6, "max": max(lat_s, default=0.0) * 1e6}


def vehicle_with_gcs(relay: TimingRelay) -> tuple[subprocess.Popen[bytes], Any]:
    """A PX4-flavoured sim-bridge sending to ``relay`` (the service's side) and to a ground station (pymavlink,
    sysid 255) on a link of its own, as QGroundControl beside a companion computer; the GCS has its HEARTBEAT."""
    gcs_port = free_port()
    bridge = subprocess.Popen([PY, "-m", "sim_bridge.cli", "--flavour", "px4", "--log-level", "WARNING",
                               "--connect", f"udpout:127.0.0.1:{relay.bridge_port}",
                               "--connect", f"udpout:127.0.0.1:{gcs_port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, dialect="ardupilotmega")
    if gcs.wait_heartbeat(timeout=15) is None:
        bridge.kill()
        raise SystemExit("no HEARTBEAT from sim-bridge")
    return bridge, gcs


def read_param(gcs: Any, name: str) -> float:
    for _ in range(5):
        gcs.mav.param_request_read_send(1, 191, name.encode(), -1)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == 191 and m.param_id == name:
                return float(m.param_value)
    raise SystemExit(f"no {name} from the service")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--param-every-s", type=float, default=5.0)
    ap.add_argument("--window-s", type=float, default=60.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    relay = TimingRelay(measuring=False)
    relay.start()
    bridge, gcs = vehicle_with_gcs(relay)
    int32 = M.MAV_PARAM_TYPE_INT32
    # the paper's schedule as N on the channels, at half scale: eq. (30) goes on after 20 s and reaches 28.8 N at
    # 22.5 s and 37 N later, beyond the 24 N a channel has (nothing can reject that); at 0.5 its peak is 18.7 N
    for name, value in ((b"SIM_DIST_TYPE", 2), (b"SIM_DIST_UNIT", 2)):
        gcs.mav.param_set_send(1, 1, name, encode_param_value("px4", value, int32), int32)
        time.sleep(0.2)
    gcs.mav.param_set_send(1, 1, b"SIM_DIST_SCALE", 0.5, M.MAV_PARAM_TYPE_REAL32)
    time.sleep(0.2)
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 20_000,
                              0, 0, 0, 0, 0)  # the GCS's own 50 Hz view of the vehicle
    tlog = Path(tempfile.mkdtemp(prefix="soak-")) / "soak.tlog"
    svc = subprocess.Popen([PY, "-m", "offboard.cli", "run", "--connect", f"udpin:127.0.0.1:{relay.peer_port}",
                            "--engage", "--arm", "--configure", "--rate", f"{args.rate:g}", "--no-persist",
                            "--tlog", str(tlog), "--log-level", "WARNING"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    windows: list[dict[str, Any]] = []
    try:
        time.sleep(5.0)  # handshake, arming, in control
        gains = (read_param(gcs, "NDO_L"),) * 2
        gains = (gains[0], 1.25 * gains[0])  # the rate's own observer gain and a quarter faster, alternately
        relay.measuring = True
        t_end = time.monotonic() + args.minutes * 60.0
        next_param = time.monotonic() + args.param_every_s
        n_sets = 0
        while time.monotonic() < t_end:
            w0 = time.monotonic()
            lat0, att0, ans0 = len(relay.latency_s), relay.attitudes, relay.answered
            rolls: list[float] = []
            while time.monotonic() - w0 < args.window_s and time.monotonic() < t_end:
                if time.monotonic() >= next_param:  # live tuning, routed by the vehicle to component 191
                    gcs.mav.param_set_send(1, 191, b"NDO_L", gains[n_sets % 2], M.MAV_PARAM_TYPE_REAL32)
                    n_sets += 1
                    next_param += args.param_every_s
                m = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
                if m is not None:
                    rolls.append(math.degrees(m.roll))
            lat = relay.latency_s[lat0:]
            _, rss = process_usage(svc.pid)
            att, ans = relay.attitudes - att0, relay.answered - ans0
            windows.append({
                "t_min": round((time.monotonic() - t_end) / 60.0 + args.minutes, 2),
                "latency_us": latency_us(lat),
                "missed_fraction": max(0.0, 1.0 - ans / att) if att else 1.0,  # answers cross window edges
                "rss_mb": rss,
                "roll_rms_deg": math.sqrt(statistics.fmean(r * r for r in rolls)) if rolls else math.nan,
                "roll_peak_deg": max(abs(r) for r in rolls) if rolls else math.nan,
                "param_sets": n_sets,
                "ndo_l": gains,
            })
            print(json.dumps(windows[-1]), flush=True)
        relay.measuring = False
        svc.send_signal(signal.SIGINT)
        out, _ = svc.communicate(timeout=30)
    finally:
        if svc.poll() is None:
            svc.kill()
        bridge.terminate()
        bridge.wait(10)
        gcs.close()
        relay.close()
    counts = count_tlog(tlog)
    summary = {
        "rate_hz": args.rate, "minutes": args.minutes, "param_sets": n_sets,
        "attitudes": relay.attitudes, "answered": relay.answered,
        "missed_fraction": 1.0 - relay.answered / relay.attitudes if relay.attitudes else 1.0,
        # to the service: between its first and its last datagram (before, it was not listening yet; after,
        # it had closed): every one of those is in the .tlog, or a few in flight at either end
        "relay_datagrams": {"from_service": relay.from_peer,
                            "to_service_while_up": (relay.to_peer_span[1] - relay.to_peer_span[0])
                            if relay.to_peer_span else 0},
        "tlog_frames": counts, "service_said": [ln for ln in out.splitlines() if "flight record" in ln],
        "handed_back_early": any("handing back" in ln and "stop requested" not in ln for ln in out.splitlines()),
    }
    print(json.dumps(summary), flush=True)
    if args.json:
        print(json.dumps({"windows": windows, "summary": summary}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

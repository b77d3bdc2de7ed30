"""`offboard run` in real time against sim-bridge: step responses beside the autopilot's own attitude
controller, the loop's rate and its in→out latency. Prints figures (and writes a PNG); not a test.

    python3 benchmarks/bench_run.py [--rate 100] [--flavour px4] [--out bench-out]

1. Our controller, ``--output rates``: `offboard run --engage --arm --configure --ref-file STEPS`. A
   timestamping UDP relay sits between the bridge and the service: for each ATTITUDE going in and the
   setpoint coming out with the same time_boot_ms, it records the time between the two datagrams
   at the relay's socket (decode + NDO + law + encode + two loopback hops).
2. The autopilot's own attitude controller: the same steps sent as attitude setpoints (mask 7) at the
   same rate by a minimal pymavlink client, on a fresh bridge.

Step metrics from ATTITUDE as a GCS sees it (50 Hz of simulated time, time_boot_ms): overshoot,
10–90 % rise, 2 % settling, steady error over the last second of each step.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from offboard.experiments.loop_bench import TimingRelay, free_port

STEPS = [(0.0, 0.0, 0.0), (2.0, 10.0, 0.0), (6.0, 0.0, 0.0), (10.0, 0.0, 10.0), (14.0, 0.0, 0.0)]
DURATION_S = 18.0


def bridge(flavour: str, *urls: str) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "sim_bridge.cli", "--flavour", flavour, "--log-level", "WARNING"]
    for u in urls:
        args += ["--connect", u]
    return subprocess.Popen(args)


SIM_PARAMS: list[tuple[str, float]] = []  # --sim-param NAME=VALUE: set on every bridge before flying


def gcs(port: int) -> Any:
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    m.wait_heartbeat(timeout=15)
    m.target_system, m.target_component = 1, 1
    for name, value in SIM_PARAMS:
        m.param_set_send(name, value)
        ack = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        assert ack is not None and ack.param_id == name, f"the bridge did not take {name}"
    m.mav.command_long_send(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20000, 0, 0, 0, 0, 0)
    return m


def record(m: Any, seconds: float) -> list[tuple[float, float, float]]:
    rows = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        a = m.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
        if a is not None:
            rows.append((a.time_boot_ms / 1000.0, math.degrees(a.roll), math.degrees(a.pitch)))
    return rows


def drain(m: Any) -> None:
    while m.recv_match(blocking=False) is not None:
        pass


def fly_ours(flavour: str, rate: float, steps_file: Path) -> tuple[list[tuple[float, float, float]], TimingRelay]:
    relay = TimingRelay(measuring=True)
    relay.start()
    gp = free_port()
    br = bridge(flavour, f"udpout:127.0.0.1:{relay.bridge_port}", f"udpout:127.0.0.1:{gp}")
    try:
        g = gcs(gp)
        svc = subprocess.Popen(
            [sys.executable, "-m", "offboard.cli", "run", "--connect", f"udpin:127.0.0.1:{relay.peer_port}",
             "--engage", "--arm", "--configure", "--rate", str(rate), "--ref-file", str(steps_file),
             "--log-level", "WARNING"],
            stdout=subprocess.PIPE, text=True,
        )
        assert svc.stdout is not None
        for line in svc.stdout:
            if line.startswith("in control"):
                break
        drain(g)
        threading.Thread(target=lambda: [None for _ in svc.stdout], daemon=True).start()  # type: ignore[union-attr]
        rows = record(g, DURATION_S)
        svc.send_signal(signal.SIGINT)
        svc.wait(timeout=10)
        return rows, relay
    finally:
        relay.close()
        br.terminate()
        br.wait()


def fly_autopilot(flavour: str, rate: float) -> list[tuple[float, float, float]]:
    """The same steps as attitude setpoints: the autopilot's own attitude + rate loops fly them."""
    sp, gp = free_port(), free_port()
    br = bridge(flavour, f"udpout:127.0.0.1:{sp}", f"udpout:127.0.0.1:{gp}")
    try:
        g = gcs(gp)
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sp}", source_system=1, source_component=191,
                                       dialect="ardupilotmega")
        c.wait_heartbeat(timeout=15)

        def send(roll: float, pitch: float) -> None:
            cr, sr = math.cos(math.radians(roll) / 2), math.sin(math.radians(roll) / 2)
            cp, sp_ = math.cos(math.radians(pitch) / 2), math.sin(math.radians(pitch) / 2)
            q = [cr * cp, sr * cp, cr * sp_, -sr * sp_]
            c.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, 0.5)

        for _ in range(int(rate)):
            send(0, 0)
            time.sleep(1.0 / rate)
        mode = 6 if flavour == "px4" else 20
        c.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, mode, 0, 0, 0, 0, 0)
        c.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        drain(g)
        rows: list[tuple[float, float, float]] = []
        done = threading.Event()
        threading.Thread(target=lambda: (rows.extend(record(g, DURATION_S)), done.set()), daemon=True).start()
        t0 = time.monotonic()
        while not done.is_set():
            t = time.monotonic() - t0
            ref = [s for s in STEPS if s[0] <= t][-1]
            send(ref[1], ref[2])
            time.sleep(1.0 / rate)
        return rows
    finally:
        br.terminate()
        br.wait()


def step_metrics(rows: list[tuple[float, float, float]]) -> list[dict[str, float]]:
    t0 = rows[0][0]
    out = []
    for i in range(1, len(STEPS)):
        start, r_new, p_new = STEPS[i]
        end = STEPS[i + 1][0] if i + 1 < len(STEPS) else DURATION_S
        prev = STEPS[i - 1]
        axis = 1 if r_new != prev[1] else 2
        before, after = (prev[1], r_new) if axis == 1 else (prev[2], p_new)
        seg = [(t - t0 - start, r[axis]) for r in rows if start <= (t := r[0]) - t0 < end]
        if not seg:
            continue
        size = after - before
        y = [(t, (v - before) / size) for t, v in seg]
        peak = max(v for _, v in y)
        t10 = next((t for t, v in y if v >= 0.1), math.nan)
        t90 = next((t for t, v in y if v >= 0.9), math.nan)
        outside = [t for t, v in y if abs(v - 1.0) > 0.02]
        tail = [v for t, v in seg if t >= (end - start) - 1.0]
        out.append({
            "axis": float(axis),
            "step_deg": size,
            "overshoot_pct": max(0.0, (peak - 1.0) * 100.0),
            "rise_10_90_s": t90 - t10,
            "settle_2pct_s": max(outside) if outside else 0.0,
            "steady_error_deg": (statistics.fmean(tail) - after) if tail else math.nan,
        })
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--flavour", default="px4", choices=["px4", "ardupilot"])
    ap.add_argument("--out", type=Path, default=Path("bench-out"))
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME=VALUE",
                    help="a sim-bridge parameter for both flights, e.g. SIM_NOISE_ATT=0.1 SIM_NOISE_RATE=2 "
                    "SIM_DELAY_S=0.02 (repeatable)")
    args = ap.parse_args()
    for item in args.sim_param:
        name, _, value = item.partition("=")
        SIM_PARAMS.append((name.strip().upper(), float(value)))
    args.out.mkdir(parents=True, exist_ok=True)
    steps_file = args.out / "steps.csv"
    steps_file.write_text("t_s,roll_deg,pitch_deg,yaw_deg\n" + "".join(f"{t},{r},{p},0\n" for t, r, p in STEPS))
    ours, relay = fly_ours(args.flavour, args.rate, steps_file)
    theirs = fly_autopilot(args.flavour, args.rate)
    lat = sorted(relay.latency_s)
    print(f"sim-bridge ({args.flavour}-like, real time), ATTITUDE asked at {args.rate:g} Hz")
    if lat:
        q = statistics.quantiles(lat, n=100)
        print(f"in->out latency at the relay over {len(lat)} samples: p50 {q[49] * 1e6:.0f} us, "
              f"p99 {q[98] * 1e6:.0f} us, max {lat[-1] * 1e6:.0f} us; "
              f"answered {len(lat)} of {relay.attitudes} ATTITUDE")
    print(f"{'controller':<28}{'step':>10}{'overshoot %':>13}{'rise s':>9}{'settle 2% s':>13}{'steady err deg':>16}")
    for name, rows in (("ours (rates, NDO)", ours), ("autopilot attitude loop", theirs)):
        for m in step_metrics(rows):
            label = f"{'roll' if m['axis'] == 1 else 'pitch'} {m['step_deg']:+.0f}°"
            print(f"{name:<28}{label:>10}{m['overshoot_pct']:>13.1f}{m['rise_10_90_s']:>9.2f}"
                  f"{m['settle_2pct_s']:>13.2f}{m['steady_error_deg']:>16.3f}")
    with contextlib.suppress(ImportError):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
        for name, rows, style in (("ours (rates, NDO)", ours, "-"), ("autopilot attitude loop", theirs, "--")):
            t0 = rows[0][0]
            for k, ax in enumerate(axes):
                ax.plot([r[0] - t0 for r in rows], [r[k + 1] for r in rows], style, label=name)
        for k, ax in enumerate(axes):
            ax.step([s[0] for s in STEPS] + [DURATION_S], [s[k + 1] for s in STEPS] + [STEPS[-1][k + 1]],
                    where="post", color="grey", lw=0.8, label="reference")
            ax.set_ylabel(("roll", "pitch")[k] + " (deg)")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[1].set_xlabel("t since engage (s)")
        fig.suptitle(f"10° steps on the {args.flavour}-like sim-bridge, {args.rate:g} Hz")
        fig.tight_layout()
        path = args.out / "step_response.png"
        fig.savefig(path, dpi=110)
        print(f"figure: {path}")


if __name__ == "__main__":
    main()

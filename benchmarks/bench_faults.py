"""The paper's run through a bad link: loss 0/1/5/20 % and extra delay 0/5/20 ms each way, in lockstep and real time.

    python benchmarks/bench_faults.py [--modes lockstep,realtime] [--loss 0,1,5,20] [--delay-ms 0,5,20] [--json]

* **lockstep**: `offboard loopback --params flyable --ts 0.01 --output rates --variants ndo` (the paper's
  schedule as 10 N, 20 s) against `sim-bridge --lockstep`, through :class:`FaultProxy`. Figures from its
  report: peak and RMS roll error on [8, 20] s, samples re-sent.
* **realtime**: `offboard run --engage --arm --configure --rate 100 --tlog` (the shipped rates design at
  100 Hz) flies a real-time sim-bridge with the paper's disturbance (SIM_DIST_TYPE 2, from arming) for 20 s
  through the same proxy; peak and RMS roll (reference 0) on [8, 20] s after control began, from the
  vehicle's ATTITUDE in the flight record, on the vehicle's clock (what arrived; a delayed sample counts at
  the time it was measured); whether the service handed back (deadman) or the vehicle left OFFBOARD on
  its own (the plant's failsafe).

Same faults both ways. Prints one row per run and, with --json, the rows as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from offboard.experiments.fault_proxy import FaultProxy, Faults
from offboard.experiments.flight_record import read_flight
from offboard.experiments.loop_bench import free_port
from offboard.link.params import encode_param_value

PY = sys.executable


def _bridge(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PY, "-m", "sim_bridge.cli", "--flavour", "px4", "--log-level", "WARNING", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(p: subprocess.Popen[Any], sig: int = signal.SIGTERM) -> None:
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def lockstep(faults: Faults, seed: int) -> dict[str, Any]:
    proxy = FaultProxy(faults, seed=seed)
    proxy.start()
    br = _bridge("--lockstep", "--connect", f"udpout:127.0.0.1:{proxy.vehicle_port}")
    t0 = time.monotonic()
    try:
        out = subprocess.run([PY, "-m", "offboard.cli", "loopback", "--json", "--no-plots", "--connect",
                              f"udpin:127.0.0.1:{proxy.service_port}", "--params", "flyable", "--ts", "0.01",
                              "--duration", "20", "--variants", "ndo", "--output", "rates"],
                             capture_output=True, text=True, timeout=900, check=False)
    finally:
        _stop(br)
        proxy.close()
    row: dict[str, Any] = {"wall_s": round(time.monotonic() - t0, 1)}
    if out.returncode != 0:
        return {**row, "error": out.stderr.strip().splitlines()[-1:] or [f"exit {out.returncode}"]}
    rep = json.loads(out.stdout)
    roll = rep["variants"]["ndo"]["roll"]
    row.update(peak_deg=roll.get("peak_8_20_deg"), rms_deg=roll.get("rms_8_20_deg"),
               resent=rep["loopback"]["variants"]["ndo"]["resent"], failsafe=False)
    return row


def realtime(faults: Faults, seed: int, seconds: float = 20.2) -> dict[str, Any]:
    """Fly ``seconds`` after control began: the paper's window and no more — the plant's schedule goes on
    with eq. (30) after 20 s, which passes the 24 N a channel has at 22.5 s (nothing can reject that)."""
    proxy = FaultProxy(faults, seed=seed)
    proxy.start()
    gcs_port = free_port()
    br = _bridge("--connect", f"udpout:127.0.0.1:{proxy.vehicle_port}", "--connect", f"udpout:127.0.0.1:{gcs_port}")
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, dialect="ardupilotmega")
    tlog = Path(tempfile.mkdtemp(prefix="bench-faults-")) / "flight.tlog"
    svc = None
    try:
        gcs.wait_heartbeat(timeout=15)
        int32 = mavutil.mavlink.MAV_PARAM_TYPE_INT32
        # the paper's schedule from arming, as 10 N on the torque channels (flyable's reading); integers go
        # in PX4's byte-wise encoding
        for name, value in ((b"SIM_DIST_TYPE", 2), (b"SIM_DIST_UNIT", 2)):
            for _ in range(3):
                gcs.mav.param_set_send(1, 1, name, encode_param_value("px4", value, int32), int32)
                if gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1) is not None:
                    break
        svc = subprocess.Popen([PY, "-m", "offboard.cli", "run", "--connect", f"udpin:127.0.0.1:{proxy.service_port}",
                                "--engage", "--arm", "--configure", "--rate", "100", "--no-persist",
                                "--tlog", str(tlog), "--telemetry-hz", "100", "--log-level", "WARNING"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(iter(svc.stdout.readline, "")),  # type: ignore[union-attr]
                                  daemon=True)
        reader.start()
        deadline = time.monotonic() + 60.0  # the handshake is slower through a lossy link: wait for control
        while not any("in control" in ln for ln in lines) and svc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(seconds)  # then fly the whole window
        svc.send_signal(signal.SIGINT)
        svc.wait(timeout=20)
        reader.join(timeout=5)
        text = "".join(lines)
    finally:
        if svc is not None:
            _stop(svc)
        _stop(br)
        gcs.close()
        proxy.close()
    row: dict[str, Any] = {"why": [ln for ln in text.splitlines() if "handing back" in ln][:1],
                           "handed_back": bool(re.search(r"handing back: (?!stop requested)", text)),
                           "failsafe": "released: the vehicle is in" in text}
    if "in control" not in text:
        return {**row, "error": text.strip().splitlines()[-1:]}
    rec = read_flight(tlog)
    # the vehicle's own roll (reference 0) on its own clock, so a delayed sample counts at the time it was
    # measured; t = 0 when control began (the first OFB_CTL), within a sample of arming
    t = rec.t_att_s - rec.t_ctl_s[0]
    e = rec.attitude_deg[(t >= 8.0) & (t <= 20.0), 0]
    row.update(peak_deg=float(np.max(np.abs(e))) if e.size else None,
               rms_deg=float(math.sqrt(float(np.mean(e * e)))) if e.size else None,
               samples=int(e.size))
    return row


MODES = ("lockstep", "realtime")


def _floats(text: str) -> list[float]:
    """``0,1,5,20`` → [0.0, 1.0, 5.0, 20.0]."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers >= 0, got {text!r}")
    return values


def _modes(text: str) -> list[str]:
    modes = text.split(",")
    if not set(modes) <= set(MODES):
        raise argparse.ArgumentTypeError(f"modes are {', '.join(MODES)}, got {text!r}")
    return modes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modes", type=_modes, default="lockstep,realtime")
    ap.add_argument("--loss", type=_floats, default="0,1,5,20", help="percent, comma-separated")
    ap.add_argument("--delay-ms", type=_floats, default="0,5,20", help="comma-separated")
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    if any(loss > 100 for loss in args.loss):
        ap.error("--loss is a percentage, 0..100")
    for mode in args.modes:
        for loss in args.loss:
            for delay in args.delay_ms:
                f = Faults(loss=loss / 100.0, delay_s=delay / 1000.0, jitter_s=args.jitter_ms / 1000.0)
                row = {"mode": mode, "loss_pct": loss, "delay_ms": delay,
                       **(lockstep(f, args.seed) if mode == "lockstep" else realtime(f, args.seed))}
                rows.append(row)
                print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()),
                      flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

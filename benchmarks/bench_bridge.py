#!/usr/bin/env python3
"""Print sim-bridge speed figures over real loopback UDP (not a test; quote medians from a quiet machine).

* lockstep round trip: SET_ACTUATOR_CONTROL_TARGET → ATTITUDE (one 1 ms sample each), median and p99 µs,
  and the simulated-seconds-per-wall-second it allows a client that waits for every answer;
* lockstep bulk: MAV_CMD_USER_1 with 5000 samples, plant steps per wall second;
* real time: ATTITUDE requested at 1 kHz; received rate and the bridge's CPU share.

Usage: python3 benchmarks/bench_bridge.py [--flavour px4|ardupilot]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

M = mavutil.mavlink


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(flavour: str, *extra: str) -> tuple[subprocess.Popen[bytes], Any]:
    port = _port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge.cli", "--flavour", flavour, "--connect", f"udpin:127.0.0.1:{port}",
         "--log-level", "WARNING", *extra],
    )
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    hb = None
    while hb is None:
        m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.wait_heartbeat(timeout=0.5)
    return proc, m


def _cmd(m: Any, cmd: int, *p: float, timeout: float = 30.0) -> int:
    m.mav.command_long_send(1, 1, cmd, 0, *p, *[0.0] * (7 - len(p)))
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout)
    return -1 if ack is None else int(ack.result)


def bench_lockstep(flavour: str, n: int = 3000) -> dict[str, float]:
    proc, m = _start(flavour, "--lockstep")
    try:
        _cmd(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        rtt = []
        last = -1
        t_start = time.perf_counter()
        for _ in range(n):
            t0 = time.perf_counter()
            m.mav.set_actuator_control_target_send(0, 0, 1, 1, (0.01, 0, 0, 0.5, 0, 0, 0, 0))
            while True:
                a = m.recv_match(type="ATTITUDE", blocking=True, timeout=2.0)
                if a is None or a.time_boot_ms > last:
                    break
            last = a.time_boot_ms if a is not None else last
            rtt.append((time.perf_counter() - t0) * 1e6)
        wall = time.perf_counter() - t_start
        rtt.sort()
        t0 = time.perf_counter()
        _cmd(m, M.MAV_CMD_USER_1, 5000)  # acked first, then stepped, then answered with ATTITUDE
        while (a := m.recv_match(type="ATTITUDE", blocking=True, timeout=30)) is not None:
            if a.time_boot_ms >= last + 5000:
                break
        bulk = time.perf_counter() - t0
        return {
            "lockstep_rtt_us_median": statistics.median(rtt),
            "lockstep_rtt_us_p99": rtt[int(0.99 * len(rtt))],
            "lockstep_sim_s_per_wall_s": n * 0.001 / wall,
            "lockstep_bulk_steps_per_s": 5000 / bulk,
        }
    finally:
        proc.terminate()
        proc.wait()


def bench_realtime(flavour: str, seconds: float = 3.0) -> dict[str, float]:
    proc, m = _start(flavour)
    try:
        _cmd(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 1000)
        time.sleep(0.5)
        while m.recv_match(blocking=False) is not None:
            pass
        cpu0 = _cpu_s(proc.pid)
        t0 = time.perf_counter()
        count = 0
        first = last = None
        while time.perf_counter() - t0 < seconds:
            a = m.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
            if a is not None:
                count += 1
                first = a.time_boot_ms if first is None else first
                last = a.time_boot_ms
        wall = time.perf_counter() - t0
        cpu = _cpu_s(proc.pid) - cpu0
        sim = ((last or 0) - (first or 0)) / 1000
        return {"realtime_attitude_hz": count / wall, "realtime_sim_over_wall": sim / wall,
                "realtime_bridge_cpu_fraction": cpu / wall}
    finally:
        proc.terminate()
        proc.wait()


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--flavour", default="px4", choices=["px4", "ardupilot"])
    args = ap.parse_args()
    out: dict[str, Any] = {**bench_lockstep(args.flavour), **bench_realtime(args.flavour)}
    out["machine"] = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""The flights the `sitl` group flies on either autopilot, and how they are judged (all three axes)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tests.service.conftest import Service, write
from tests.sitl.conftest import Gcs

# Reference steps, s from engagement: roll 10°, pitch 10°, yaw 20° (from the heading held at engage).
STEPS = ("t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n8,10,0,0\n14,0,0,0\n18,0,10,0\n24,0,0,0\n26,0,0,20\n36,0,0,0\n")
WINDOWS = (  # (axis, from, to, reference deg): the hold being judged, 3-6 s after a roll/pitch step and 6-10 s
    # after a yaw step (yaw's loop is 5-20x slower than roll's on both autopilots — PX4 SIH τ 0.3 s + 0.13-0.16 s
    # delay — and its design is too, D17; PX4 in attitude output was still 3.1° off 5 s after the step back)
    ("roll", 11.0, 14.0, 10.0), ("pitch", 21.0, 24.0, 10.0), ("yaw", 32.0, 36.0, 20.0),
    ("roll", 39.0, 42.0, 0.0), ("pitch", 39.0, 42.0, 0.0), ("yaw", 42.0, 45.0, 0.0),
)
FLIGHT_S = 45.0
# Tolerances, from the flights of 2026-12-19 and -21 (tests/data/sitl/README.md): roll and pitch held their 10° steps
# with a spread of 0.03-0.08° (PX4 SIH, identified design) — every sample within 1° is ten times that, far inside
# what a pilot calls holding attitude, and outside what a limit cycle or a slow drift leaves; yaw's loop is 5-20×
# slower and noisier, so its mean must be within 1° and every sample within 3°.
TOL_DEG = {"roll": 1.0, "pitch": 1.0, "yaw": 3.0}
MEAN_TOL_DEG = {"roll": 0.5, "pitch": 0.5, "yaw": 1.0}


def fly_steps(gcs: Gcs, services: Callable[..., Service], tmp_path: Path, *args: str) -> tuple[Service, list[Any]]:
    """`offboard run --engage --arm --takeoff 5 --configure ARGS --ref-file steps`: the service and the
    ATTITUDE/position/HEARTBEAT messages the ground station saw over the flight (``_engaged_at`` on the first)."""
    steps = write(tmp_path / "steps.csv", STEPS)
    s = services("--connect", gcs.sitl.url, "--engage", "--arm", "--takeoff", "5", "--configure",
                 "--ref-file", str(steps), "--tlog", str(tmp_path / "flight.tlog"), *args)
    s.wait_for(r"in control", 150)  # the autopilot takes tens of seconds after boot before it arms
    engaged = time.time()
    gcs.drain()
    msgs: list[Any] = []
    anchor: tuple[float, int] | None = None  # (s since engaging, time_boot_ms) of the first ATTITUDE
    # on the autopilot's clock, as the service's reference runs: a SITL slower than real time (PX4 SIH on a
    # loaded machine ran at 0.7-0.9x on 2026-12-21) flies the same schedule in more wall seconds
    while time.time() - engaged < 3 * FLIGHT_S:
        msgs += gcs.collect(1.0)
        if anchor is None:
            first = next((m for m in msgs if m.get_type() == "ATTITUDE"), None)
            if first is not None:
                anchor = (first._timestamp - engaged, int(first.time_boot_ms))
        last = next((m for m in reversed(msgs) if m.get_type() == "ATTITUDE"), None)
        if anchor is not None and last is not None and since_engage(last, anchor, engaged) >= FLIGHT_S:
            break
    for m in msgs:
        m._since_engage = since_engage(m, anchor, engaged) if anchor is not None else m._timestamp - engaged
    return s, msgs


def since_engage(m: Any, anchor: tuple[float, int], engaged: float) -> float:
    """Seconds since engaging: on the autopilot's clock (time_boot_ms) where the message carries it, else on
    the wall clock (HEARTBEAT, STATUSTEXT)."""
    boot = getattr(m, "time_boot_ms", None)
    return anchor[0] + (int(boot) - anchor[1]) / 1000.0 if boot is not None else float(m._timestamp) - engaged


def unwrap_deg(values: list[float]) -> np.ndarray:
    return np.degrees(np.unwrap(np.radians(values)))


def judge(msgs: list[Any], output: str) -> dict[str, Any]:
    """Per axis and window: mean, worst deviation; raises with all of them when any is out of tolerance."""
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert att, "no ATTITUDE on the ground station's link"
    t = np.array([m._since_engage for m in att])
    yaw = unwrap_deg([math.degrees(m.yaw) for m in att])  # degrees in, degrees out
    heading = float(np.mean(yaw[(t >= 0.0) & (t < 1.0)])) if np.any((t >= 0.0) & (t < 1.0)) else float(yaw[0])
    series = {"roll": np.degrees([m.roll for m in att]), "pitch": np.degrees([m.pitch for m in att]),
              "yaw": yaw - heading}
    report: dict[str, Any] = {}
    bad = []
    for axis, a, b, want in WINDOWS:
        sel = (t >= a) & (t < b)
        assert np.any(sel), f"no ATTITUDE {a}-{b} s after engaging"
        v = series[axis][sel]
        mean, worst = float(np.mean(v) - want), float(np.max(np.abs(v - want)))
        report[f"{axis} {want:g}° @{a:g}-{b:g} s"] = (round(mean, 2), round(worst, 2))
        if worst > TOL_DEG[axis] or abs(mean) > MEAN_TOL_DEG[axis]:
            bad.append(f"{axis} {want:g}° ({a:g}-{b:g} s): mean off {mean:+.2f}°, worst {worst:.2f}°")
    assert not bad, f"{output}: " + "; ".join(bad) + f" — all windows: {report}"
    return report


def airborne(msgs: list[Any], above_m: float = 3.0) -> bool:
    pos = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    return bool(pos) and -pos[-1].z > above_m


def never_diverged(s: Service) -> None:
    assert "diverged" not in s.output and "left the envelope" not in s.output, s.output[-3000:]


def deg(x: float) -> float:
    return math.degrees(x)


def mavproxy(gcs_url: str, workdir: Path, commands: list[tuple[str, float]]) -> str:
    """MAVProxy headless on the autopilot's GCS link, typing ``commands`` (each then waiting its seconds)."""
    from tests.sim_bridge.conftest import run_mavproxy

    return run_mavproxy(0, workdir, commands, master=gcs_url)

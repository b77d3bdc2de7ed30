"""Disturbance rejection on a real SITL: ours with the NDO, ours without it, the P loop and the autopilot's own
attitude controller, each flown by `offboard run` (`--law`, `--no-ndo`), in still air and under torque
disturbances the SITL injects. Needs a running SITL (PX4 SIH or ArduCopter; see ../shared/sitl/ for scripts);
prints a table, writes it as JSON and a PNG. Not a test.

    python3 benchmarks/bench_disturbance.py --autopilot px4 [--connect udpin:127.0.0.1:14540]
        [--gcs udpin:127.0.0.1:14550] [--params FILE] [--hold-s 20] [--repeat N] [--out bench-out/disturbance-px4]

Disturbances (found in each SITL's source; shared/design/notes.md §2 and docs/disturbance.md say why each is a
torque):
* PX4 SIH — ``motor``: ``CA_ROTOR0_CT`` ×1.25 (the allocation believes rotor 0 is stronger than it is, so it
  gets 80 % of the thrust it needs: a steady roll/pitch torque), ``com``: every ``CA_ROTORn_PX`` shifted by
  +0.05 m (the allocation's geometry off by a 5 cm centre of mass: a steady pitch torque in hover), ``yaw``:
  ``CA_ROTOR0_KM`` ×2 (rotor 0's drag torque misjudged: a steady yaw torque).
* ArduCopter SITL — ``motor``: ``SIM_ENGINE_MUL`` 0.85 on ``SIM_ENGINE_FAIL`` motor 1 (a weak motor),
  ``twist``: ``SIM_TWIST_X``/``_Y``/``_Z`` body angular accelerations for ``SIM_TWIST_TIME`` (a torque
  disturbance straight onto the rigid body, like the paper's).
* Both — ``gust``: the paper's own time-varying disturbance, eq. (30) as Sec. VI applies it from its 8th second
  on, less its value there (so it starts from zero, without a step), streamed by the ground station at 25 Hz of
  the autopilot's clock: on ArduCopter as ``SIM_TWIST_X``/``_Y`` at 0.1 rad/s² per N·m (``_Z`` a third of that;
  −3.3 to +1.1 rad/s² over 20 s), on PX4 as ``CA_ROTOR0_CT`` × (1 + 0.006 per N·m) (rotor 0 given 80–125 % of
  the thrust it needs). The values sent are written beside the ``.tlog`` (``gust-LAW.disturbance.csv``).

Each run: `offboard run --engage` (with ``--arm --takeoff 5`` the first time), 8 s to settle (45 s after the
take-off), the disturbance sent by a ground station on the SITL's GCS link at the first sample of ``--hold-s`` of
ATTITUDE as that ground station sees it (so the onset is in the hold; the values read back after it, a lost set is
an error), the disturbance cleared, SIGINT (hand-back to the hold mode), 4 s for the autopilot to recover. Metrics
per axis over the hold: RMS and peak of the attitude error (roll, pitch against level; yaw against the heading held
at engage) and the tilt (√(φ² + θ²)). The same again for the simulator's ground truth (``true_*``, and its rows in
``LAW.truth.csv``): PX4 streams SIH's vehicle_attitude_groundtruth as HIL_STATE_QUATERNION when asked, ArduPilot
SITL its physics' attitude as SIMSTATE. ATTITUDE is the EKF's estimate, and in still air the laws differ by
hundredths of a degree, the estimator's own size. ``tilt_dev_rms`` (and ``true_tilt_dev_rms``) is the tilt about the
hold's mean roll and pitch: on the truth, what the law moves without the estimator's steady bias (ArduCopter's
SIMSTATE sits ~0.1° off the level its EKF reports).

``--repeat N`` flies every condition N rounds, the laws in a rotated order each round (so none is always flown
first after the last one's hand-back), and adds a summary: per condition and law the median, lowest and highest
tilt and yaw RMS over the rounds, and each law's tilt against ours *within a round* (the median and range of
those ratios; with the truth also of the true tilt and of the true tilt about its mean). Run-to-run spread is
the point: PX4 SIH's still-air tilt of one design differs by 10–40 % between 20–60 s holds (2026-12-25), as much
as the NDO's still-air cost itself, so one flight of each says little there.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.link.ground_station import GroundStation, GroundStationError
from offboard.link.mavlink import mavlink
from sim_bridge.disturbance import eq30

LAWS = {
    "ours": [],
    "ours-no-ndo": ["--no-ndo"],
    "p": ["--law", "p"],
    "autopilot": ["--law", "autopilot"],
}


@dataclass(frozen=True)
class Disturbance:
    name: str
    params: dict[str, float]  # set in this order (ArduPilot's engine failure needs its multiplier first); also
    # every parameter a schedule streams, so its type is known before the hold
    clear: dict[str, float]  # set after the hold, in this order
    schedule: Callable[[float], dict[str, float]] | None = None  # seconds into the hold -> values, streamed


GUST_EVERY_S = 0.04  # 25 Hz of PARAM_SET: each autopilot echoes every one as a PARAM_VALUE


def gust(t: float) -> float:
    """Eq. (30) from Sec. VI's 8th second on, less its value there: N·m, 0 at t = 0."""
    return eq30(8.0 + t) - eq30(8.0)


def disturbances(g: GroundStation) -> list[Disturbance]:
    """Still air and the SITL's torque disturbances, from its current (default) values."""
    still = Disturbance("still", {}, {})
    if g.flavour == "px4":
        ct = g.param("CA_ROTOR0_CT")
        km = g.param("CA_ROTOR0_KM")
        px = {f"CA_ROTOR{i}_PX": g.param(f"CA_ROTOR{i}_PX") for i in range(4)}
        return [
            still,
            Disturbance("motor", {"CA_ROTOR0_CT": 1.25 * ct}, {"CA_ROTOR0_CT": ct}),
            Disturbance("com", {k: v + 0.05 for k, v in px.items()}, px),
            Disturbance("yaw", {"CA_ROTOR0_KM": 2.0 * km}, {"CA_ROTOR0_KM": km}),
            Disturbance("gust", {"CA_ROTOR0_CT": ct}, {"CA_ROTOR0_CT": ct},
                        lambda t: {"CA_ROTOR0_CT": ct * (1.0 + 0.006 * gust(t))}),
        ]
    return [
        still,
        Disturbance("motor", {"SIM_ENGINE_MUL": 0.85, "SIM_ENGINE_FAIL": 1}, {"SIM_ENGINE_FAIL": 0,
                                                                              "SIM_ENGINE_MUL": 1.0}),
        Disturbance("twist", {"SIM_TWIST_X": 3.0, "SIM_TWIST_Y": 3.0, "SIM_TWIST_Z": 1.0,
                              "SIM_TWIST_TIME": 600000},
                    {"SIM_TWIST_X": 0.0, "SIM_TWIST_Y": 0.0, "SIM_TWIST_Z": 0.0}),
        Disturbance("gust", {"SIM_TWIST_X": 0.0, "SIM_TWIST_Y": 0.0, "SIM_TWIST_Z": 0.0, "SIM_TWIST_TIME": 600000},
                    {"SIM_TWIST_X": 0.0, "SIM_TWIST_Y": 0.0, "SIM_TWIST_Z": 0.0},
                    lambda t: {"SIM_TWIST_X": 0.1 * gust(t), "SIM_TWIST_Y": 0.1 * gust(t),
                               "SIM_TWIST_Z": 0.1 / 3.0 * gust(t)}),
    ]


class Service:
    def __init__(self, args: list[str], log: Path) -> None:
        self.log = log
        self.f = log.open("w")
        self.proc = subprocess.Popen([sys.executable, "-m", "offboard.cli", "run", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            self.f.write(line)
            self.f.flush()

    def wait_for(self, pattern: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(re.search(pattern, ln) for ln in self.lines):
                return True
            if self.proc.poll() is not None:
                return False
            time.sleep(0.1)
        return False

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        time.sleep(0.3)
        self.f.close()
        return self.proc.returncode

    @property
    def tripped(self) -> str | None:
        for ln in self.lines:
            if "handing back:" in ln and "stop requested" not in ln:
                return ln.split("handing back:", 1)[1].strip()
        return None


def metrics(att: np.ndarray, heading: float, prefix: str = "") -> dict[str, float]:
    roll, pitch = np.degrees(att[:, 1]), np.degrees(att[:, 2])
    yaw = np.degrees(np.unwrap(att[:, 3]) - heading)
    yaw = (yaw + 180.0) % 360.0 - 180.0
    tilt = np.hypot(roll, pitch)
    out: dict[str, float] = {}
    for name, v in (("roll", roll), ("pitch", pitch), ("yaw", yaw), ("tilt", tilt)):
        out[f"{prefix}{name}_rms"] = float(np.sqrt(np.mean(v**2)))
        out[f"{prefix}{name}_peak"] = float(np.max(np.abs(v)))
    # About the hold's own mean level: what the law moves, without the offset between the estimate it holds level
    # and the truth (on the truth that offset is the estimator's bias, which no attitude law can see)
    out[f"{prefix}tilt_dev_rms"] = float(np.sqrt(np.var(roll) + np.var(pitch)))
    return out


def heading_of(rows: np.ndarray) -> float:
    return float(np.unwrap(rows[:, 3]).mean()) if len(rows) else 0.0


# After the take-off, longer: the first hold is a still-air one, and on ArduCopter the first hold after take-off
# drifted in yaw both times on 2026-12-25 (true yaw 0.27-0.28 deg RMS; the offset of its reported rates settles
# over the first 20-40 s of a hover: docs/disturbance.md).
FIRST_SETTLE_S = 45.0
SETTLE_S = 8.0


def fly(g: GroundStation, args: argparse.Namespace, law: str, dist: Disturbance, first: bool,
        out: Path) -> dict[str, Any]:
    tag = f"{dist.name}-{law}"
    out.mkdir(parents=True, exist_ok=True)
    cmd = ["--connect", args.connect, "--engage", "--configure", "--tlog", str(out / f"{tag}.tlog"),
           "--status-interval", "2", *LAWS[law]]
    if first:
        cmd += ["--arm", "--takeoff", "5"]
    if args.rate:
        cmd += ["--rate", f"{args.rate:g}"]
    if args.params and law in ("ours", "ours-no-ndo", "p"):
        cmd += ["--params", args.params]
    s = Service(cmd, out / f"{tag}.log")
    row: dict[str, Any] = {"condition": dist.name, "law": law}
    try:
        if not s.wait_for(r"in control", 150):
            row["error"] = "never in control: " + "".join(s.lines[-5:])
            return row
        time.sleep(FIRST_SETTLE_S if first else SETTLE_S)
        g.drain()
        truth: list[tuple[float, float, float, float]] = []
        heading_rows = g.attitude(0.5, truth=truth)
        heading = heading_of(heading_rows)
        true_heading = heading_of(np.array(truth).reshape(-1, 4))
        for k in dist.params:  # each one's type, read now: the sets below do not wait for the autopilot
            g.param(k)
        g.drain()
        wall0 = time.monotonic()
        sent: list[tuple[float, dict[str, float]]] = []
        truth.clear()
        att = g.attitude(args.hold_s, each=onset(g, dist, sent), truth=truth)
        wall = time.monotonic() - wall0
        if sent:
            write_sent(sent, out / f"{tag}.disturbance.csv")
        took = {k: g.param(k) for k in dist.params} if dist.schedule is None else {}
        for k, v in dist.clear.items():
            g.param(k, v)
        missed = [k for k, v in took.items() if abs(v - dist.params[k]) > 1e-6 * max(1.0, abs(dist.params[k]))]
        row |= metrics(att, heading) if len(att) else {"error": "no ATTITUDE"}
        if truth:
            true = np.array(truth)
            row |= metrics(true, true_heading, "true_")
            row["truth_samples"] = len(true)
            np.savetxt(out / f"{tag}.truth.csv", true, fmt="%.6f", delimiter=",",
                       header="time_s,roll_rad,pitch_rad,yaw_rad (ground truth)", comments="")
        if missed:
            row["error"] = f"the autopilot did not take {', '.join(missed)}"  # a lost set: not this disturbance
        row["samples"] = len(att)
        row["sitl_speed"] = round(float(att[-1, 0] - att[0, 0]) / wall, 3) if len(att) > 1 and wall > 0 else None
        row["tripped"] = s.tripped
    finally:
        s.stop()
        time.sleep(4.0)
    return row


def onset(g: GroundStation, dist: Disturbance,
          sent: list[tuple[float, dict[str, float]]]) -> Callable[[float], None]:
    """``each`` for :meth:`GroundStation.attitude`: the disturbance's values sent at the hold's first ATTITUDE, in
    order and without waiting for the autopilot's echo, so the hold has the onset whole; then its schedule. (Until
    2026-12-25 they were set, each confirmed, before the hold, and what arrived meanwhile was dropped: the first
    0.12–0.21 s of ArduCopter's twist were not in its figures, by an amount that varied run to run.)"""
    stream = None if dist.schedule is None else streamer(g, dist.schedule, sent)
    started: list[float] = []

    def each(t_boot: float) -> None:
        if not started:
            started.append(t_boot)
            for k, v in dist.params.items():
                g.send_param(k, v)
        if stream is not None:
            stream(t_boot)

    return each


def streamer(g: GroundStation, schedule: Callable[[float], dict[str, float]],
             sent: list[tuple[float, dict[str, float]]]) -> Callable[[float], None]:
    """``each`` for :meth:`GroundStation.attitude`: the schedule's values, every GUST_EVERY_S of the autopilot's
    clock from the first ATTITUDE of the hold; appends (autopilot time s, values) to ``sent``."""
    start: list[float] = []

    def each(t_boot: float) -> None:
        if not start:
            start.append(t_boot)
        t = t_boot - start[0]
        if sent and t < sent[-1][0] - start[0] + GUST_EVERY_S - 0.005:  # ATTITUDE's own jitter
            return
        values = schedule(t)
        for k, v in values.items():
            g.send_param(k, v)
        sent.append((t_boot, values))

    return each


def write_sent(sent: list[tuple[float, dict[str, float]]], path: Path) -> None:
    names = list(sent[0][1])
    lines = [",".join(["time_boot_s", *names])]
    lines += [",".join([f"{t:.3f}", *(f"{v[n]:.6g}" for n in names)]) for t, v in sent]
    path.write_text("\n".join(lines) + "\n")


def rounds_order(laws: list[str], round_no: int) -> list[str]:
    """The laws in round ``round_no`` (0-based): rotated by one each round."""
    k = round_no % len(laws) if laws else 0
    return laws[k:] + laws[:k]


def _spread(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values)),
            "n": len(values)}


def _round_ratios(mine: list[dict[str, Any]], ours: dict[int, dict[str, Any]], key: str) -> list[float]:
    """``key`` of each of ``mine`` over ours of the same round, where both have it."""
    out = []
    for r in mine:
        o = ours.get(r.get("repeat", 0))
        if o is not None and key in r and o.get(key, 0.0) > 0:
            out.append(r[key] / o[key])
    return out


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per condition and law over the rounds (``repeat``): tilt and yaw RMS as median/min/max, and the law's tilt
    RMS over ours in the same round (``vs_ours``; rounds where either errored are left out). With the truth, the
    same of the true tilt (``true_vs_ours``) and of the true tilt about its mean (``true_dev_vs_ours``)."""
    good = [r for r in rows if "error" not in r and not r.get("tripped")]
    out = []
    for cond in dict.fromkeys(r["condition"] for r in rows):
        ours_rows = {r.get("repeat", 0): r for r in good if r["condition"] == cond and r["law"] == "ours"}
        for law in dict.fromkeys(r["law"] for r in rows if r["condition"] == cond):
            mine = [r for r in good if r["condition"] == cond and r["law"] == law]
            if not mine:
                continue
            entry: dict[str, Any] = {"condition": cond, "law": law,
                                     "tilt_rms": _spread([r["tilt_rms"] for r in mine]),
                                     "yaw_rms": _spread([r["yaw_rms"] for r in mine])}
            for key in ("tilt_dev_rms", "true_tilt_rms", "true_tilt_dev_rms", "true_yaw_rms"):
                if all(key in r for r in mine):
                    entry[key] = _spread([r[key] for r in mine])
            if law != "ours":
                for key, name in (("tilt_rms", "vs_ours"), ("true_tilt_rms", "true_vs_ours"),
                                  ("true_tilt_dev_rms", "true_dev_vs_ours")):
                    ratios = _round_ratios(mine, ours_rows, key)
                    if ratios:
                        entry[name] = _spread(ratios)
            out.append(entry)
    return out


def _span(s: dict[str, float], digits: int) -> str:
    """A spread of :func:`_spread` as "median [min-max]"."""
    return f"{s['median']:.{digits}f} [{s['min']:.{digits}f}-{s['max']:.{digits}f}]"


def summary_table(entries: list[dict[str, Any]]) -> str:
    lines = [f"{'condition':<10}{'law':<13}{'tilt rms median [min-max]':>30}{'yaw rms median':>16}"
             f"{'tilt / ours, same round':>32}"]
    for e in entries:
        t, y = e["tilt_rms"], e["yaw_rms"]
        vs = e.get("vs_ours")
        ratio = _span(vs, 2) if vs else ""
        true = ""
        for key, label in (("true_tilt_rms", "true tilt"), ("true_tilt_dev_rms", "about its mean"),
                           ("true_yaw_rms", "true yaw")):
            if (tt := e.get(key)) is not None:
                true += f"  {label} {_span(tt, 4)}"
        for key, label in (("true_vs_ours", "true / ours"), ("true_dev_vs_ours", "about mean / ours")):
            if (rv := e.get(key)) is not None:
                true += f"  {label} {_span(rv, 2)}"
        lines.append(f"{e['condition']:<10}{e['law']:<13}{t['median']:>12.4f} [{t['min']:.4f}-{t['max']:.4f}]"
                     f"  n={t['n']}{y['median']:>12.4f}{ratio:>32}{true}")
    return "\n".join(lines)


def table(rows: list[dict[str, Any]]) -> str:
    head = f"{'condition':<10}{'law':<13}" + "".join(f"{a + ' rms/pk':>17}" for a in ("roll", "pitch", "yaw", "tilt"))
    lines = [head]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['condition']:<10}{r['law']:<13}{r['error'][:60]}")
            continue
        cells = "".join(f"{r[a + '_rms']:>9.2f}/{r[a + '_peak']:<7.2f}" for a in ("roll", "pitch", "yaw", "tilt"))
        trip = f"  TRIPPED: {r['tripped']}" if r["tripped"] else ""
        true = f"  true tilt {r['true_tilt_rms']:.4f}/{r['true_tilt_peak']:.3f}" if "true_tilt_rms" in r else ""
        lines.append(f"{r['condition']:<10}{r['law']:<13}{cells}{true}{trip}")
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = list(dict.fromkeys(r["condition"] for r in rows))
    laws = list(dict.fromkeys(r["law"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, what in zip(axes, ("tilt", "yaw"), strict=True):
        w = 0.8 / len(laws)
        for i, law in enumerate(laws):
            cells = [[r[f"{what}_rms"] for r in rows if r["condition"] == c and r["law"] == law
                      and f"{what}_rms" in r] for c in conds]
            vals = np.array([np.median(v) if v else np.nan for v in cells])  # one flight: its value
            lo = np.array([vals[j] - min(v) if v else 0.0 for j, v in enumerate(cells)])
            hi = np.array([max(v) - vals[j] if v else 0.0 for j, v in enumerate(cells)])
            ax.bar(np.arange(len(conds)) + i * w, vals, w, label=law,
                   yerr=np.vstack([lo, hi]) if any(len(v) > 1 for v in cells) else None, capsize=2)
        ax.set_xticks(np.arange(len(conds)) + 0.4 - w / 2, conds)
        ax.set_ylabel(f"{what} error RMS, deg")
        ax.set_yscale("log")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--autopilot", choices=["px4", "ardupilot"], required=True)
    ap.add_argument("--connect", default="udpin:127.0.0.1:14540")
    ap.add_argument("--gcs", default="udpin:127.0.0.1:14550")
    ap.add_argument("--params", help="parameter file for ours and the P loop (default: the autopilot's preset)")
    ap.add_argument("--rate", type=float, help="ATTITUDE rate every law flies at, Hz (default: the design's)")
    ap.add_argument("--hold-s", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=1, help="rounds per condition, laws rotated each round")
    ap.add_argument("--laws", default=",".join(LAWS))
    ap.add_argument("--conditions", help="comma-separated subset (default: all the SITL offers)")
    ap.add_argument("--out", type=Path, default=Path("bench-out/disturbance"))
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    args.out.mkdir(parents=True, exist_ok=True)
    truth_id = (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION if args.autopilot == "px4"
                else mavlink.MAVLINK_MSG_ID_SIMSTATE)
    streams = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0, truth_id: 50.0}  # the estimate, and the simulator's truth
    g = GroundStation(args.gcs, streams=streams)
    if g.flavour != args.autopilot:
        raise SystemExit(f"{args.gcs} is a {g.flavour} autopilot, not {args.autopilot}")
    rows: list[dict[str, Any]] = []
    try:
        dists = disturbances(g)
        if args.conditions:
            keep = args.conditions.split(",")
            dists = [d for d in dists if d.name in keep]
        first = True
        laws = args.laws.split(",")
        for dist in dists:
            for n in range(args.repeat):
                for law in rounds_order(laws, n):
                    print(f"flying {dist.name} / {law}" + (f" (round {n + 1})" if args.repeat > 1 else "") + " ...",
                          flush=True)
                    row = fly(g, args, law, dist, first, args.out / f"round{n + 1}" if args.repeat > 1 else args.out)
                    row["repeat"] = n
                    first = first and "error" in row
                    rows.append(row)
                    print(table([row]).splitlines()[-1], flush=True)
    finally:
        g.close()
    meta = {"autopilot": args.autopilot, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.machine()}, {platform.processor() or '?'}, Python {platform.python_version()}",
            "hold_s": args.hold_s, "params": args.params or "the autopilot's preset",
            "rate_hz": args.rate or "the design's", "repeat": args.repeat}
    entries = summary(rows)
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows, "summary": entries}, indent=2))
    print(table(rows))
    if args.repeat > 1:
        print(summary_table(entries))
    figure(rows, args.out / "disturbance.png", f"{args.autopilot} SITL: error RMS per condition and law "
           f"({meta['date']})")
    print(f"-> {args.out / 'results.json'}, {args.out / 'disturbance.png'}")
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except GroundStationError as exc:  # no autopilot, no PARAM_VALUE: one line, as before the shared station
        raise SystemExit(f"bench_disturbance: {exc}") from None

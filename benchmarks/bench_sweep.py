"""Campaign throughput (`offboard sweep`): the fast path against the reference, runs per second per core.
Prints figures; not a test.

    python3 benchmarks/bench_sweep.py [--runs 512] [--workers 2] [--ts 0.001] [--duration 10]

A grid over the knowledge factor (and, with --noise, 0.1° / 2°/s measurement noise) of the flyable design,
two variants (ndo, no_ndo), the paper's disturbance; the reference is timed on a few runs of the same grid.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def campaign(path: Path, runs: int, ts: float, duration: float, engine: str, noise: bool) -> None:
    ks = ", ".join(f"{0.5 + i / max(1, runs - 1):.6f}" for i in range(runs))
    extra = "noise_att_deg = [0.1]\nnoise_rate_deg_s = [2.0]\n" if noise else ""
    path.write_text(f'[campaign]\nparams = "flyable"\nduration = {duration}\nseed = 1\nengine = "{engine}"\n'
                    f"[grid]\nts = [{ts}]\nknowledge = [{ks}]\n{extra}")


def sweep(cfg: Path, out: Path, workers: int) -> dict[str, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "offboard.cli", "sweep", str(cfg), "--out", str(out), "--workers",
                        str(workers), "--json"], capture_output=True, text=True, check=True)
    s = json.loads(r.stdout)
    s["wall_total_s"] = time.perf_counter() - t0
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=512)
    ap.add_argument("--reference-runs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ts", type=float, default=0.001)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--noise", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        res = {}
        for engine, n in (("fast", a.runs), ("reference", a.reference_runs)):
            cfg = tmp / f"{engine}.toml"
            campaign(cfg, n, a.ts, a.duration, engine, a.noise)
            s = sweep(cfg, tmp / engine, a.workers)
            res[engine] = s["runs_per_s"] / a.workers
            print(f"{engine:>9}: {n} runs of {a.duration:g} s at T = {a.ts * 1000:g} ms, 2 variants"
                  f"{', noise' if a.noise else ''}, {a.workers} workers: {s['wall_s']:.1f} s, "
                  f"{s['runs_per_s']:.2f} runs/s = {s['runs_per_s'] / a.workers:.2f} runs/s/core")
        ratio = res["fast"] / res["reference"]
        print(f"fast / reference: {ratio:.1f}x; a 10 000-run campaign: {10_000 / (res['fast'] * a.workers) / 60:.1f} "
              f"min (fast) vs {10_000 / (res['reference'] * a.workers) / 60:.0f} min (reference)")


if __name__ == "__main__":
    main()

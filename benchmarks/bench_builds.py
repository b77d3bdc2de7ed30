"""The loop over MAVLink with the pure-Python and the compiled build, beside the bare pymavlink loop, in one sitting.
Prints figures; not a test.

    python3 benchmarks/bench_builds.py [--rate 1000] [--seconds 30] [--repeats 3] [--rt-priority N] [--json]

Builds the compiled wheel from this checkout (``OFFBOARD_MYPYC=1 pip wheel``, setup.py) into a temporary
directory, then runs ``offboard bench loop`` for ``ours`` with the checkout's pure source, ``ours`` with the
compiled build, and ``--peer pymavlink``, alternating, ``--repeats`` times each, and prints the medians (and
ranges) of p50/p99/max latency, missed samples and CPU share, and the ratios to the pymavlink loop: of the medians,
and paired (each run against the pymavlink run of its round, with a sign test: at a tail the machine moves
from minute to minute, a pair shares it). Each run reports which build it flew (``compiled_modules``), so a
build that silently fell back to pure Python shows.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from offboard.cli.common import positive_float, positive_int  # the CLI's own checks: a bad value fails before the build

ROOT = Path(__file__).resolve().parents[1]


def build_compiled(into: Path) -> Path:
    """The compiled wheel from a clean copy of the checkout (a build/ left in it would be packed too)."""
    src = into / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns("build", "dist", "*.egg-info", ".git", ".*cache",
                                                             ".hypothesis", "*.so"))
    wheels = into / "wheel"
    env = {**os.environ, "OFFBOARD_MYPYC": "1"}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(wheels), str(src)],
                   check=True, env=env)
    (whl,) = wheels.glob("ndo_offboard-*.whl")
    site = into / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(whl)],
                   check=True)
    return site


def bench(
    pythonpath: Path, peer: str, rate: int, seconds: float, cwd: Path, rt_priority: int | None = None
) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    rt = ["--rt-priority", str(rt_priority)] if rt_priority is not None else []
    out = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "bench", "loop", "--rate", str(rate), "--seconds", str(seconds),
         "--peer", peer, "--json", *rt],
        check=False, env=env, cwd=cwd, capture_output=True, text=True,
    )
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SystemExit(f"bench_builds: `offboard bench loop --peer {peer}` failed ({out.returncode}): {last}")
    result: dict[str, Any] = json.loads(out.stdout)
    return result


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    def med(get: Any) -> dict[str, float]:
        xs = [get(r) for r in runs]
        return {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}

    return {
        "p50_us": med(lambda r: r["latency_us"]["p50"]),
        "p99_us": med(lambda r: r["latency_us"]["p99"]),
        "max_us": med(lambda r: r["latency_us"]["max"]),
        "missed": med(lambda r: r["samples_missed_fraction"]),
        "cpu": med(lambda r: r["cpu_share"]["peer"]),
        "rss_mb_end": med(lambda r: r["rss_mb_end"]),
        "compiled_modules": sorted({len(r["compiled_modules"]) for r in runs}),
        "flying": med(lambda r: r["flying_fraction"]),
    }


def paired(ours: list[dict[str, Any]], peer: list[dict[str, Any]], q: str) -> dict[str, Any]:
    """Each of our runs against the pymavlink run of the same round (minutes apart, the machine's state shared):
    the ratios, how many are ≤ 1, and the two-sided sign test of "neither is lower more often" (scipy)."""
    from scipy.stats import binomtest

    ratios = [a["latency_us"][q] / b["latency_us"][q] for a, b in zip(ours, peer, strict=True)]
    below = sum(r <= 1.0 for r in ratios)
    return {"ratios": ratios, "ratio_median": statistics.median(ratios), "ratio_min": min(ratios),
            "ratio_max": max(ratios), "at_or_below": below, "pairs": len(ratios),
            "sign_test_p": float(binomtest(below, len(ratios), 0.5).pvalue)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=positive_int, default=1000)
    ap.add_argument("--seconds", type=positive_float, default=30.0)
    ap.add_argument("--repeats", type=positive_int, default=3)
    ap.add_argument("--rt-priority", type=positive_int, metavar="N",
                    help="every peer under SCHED_FIFO N (offboard bench loop --rt-priority)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        site = build_compiled(Path(tmp))
        cwd = Path(tmp)  # not the checkout: `-m` puts the working directory first on the path
        variants = {"pure": (ROOT, "ours"), "compiled": (site, "ours"), "pymavlink": (ROOT, "pymavlink")}
        runs: dict[str, list[dict[str, Any]]] = {k: [] for k in variants}
        for i in range(args.repeats):
            for name, (path, peer) in variants.items():
                r = bench(path, peer, args.rate, args.seconds, cwd, args.rt_priority)
                runs[name].append(r)
                lat = r["latency_us"]
                print(f"run {i + 1} {name:9s} p50 {lat['p50']:6.0f} p99 {lat['p99']:6.0f} max {lat['max']:6.0f} µs"
                      f"  missed {r['samples_missed_fraction']:.4f}  cpu {r['cpu_share']['peer']:.2f}"
                      f"  compiled {len(r['compiled_modules'])}", file=sys.stderr)
    out = {name: summary(rs) for name, rs in runs.items()}
    ref = out["pymavlink"]
    for name in ("pure", "compiled"):
        out[name]["ratio_to_pymavlink"] = {
            "p50": out[name]["p50_us"]["median"] / ref["p50_us"]["median"],
            "p99": out[name]["p99_us"]["median"] / ref["p99_us"]["median"],
        }
        out[name]["paired"] = {q: paired(runs[name], runs["pymavlink"], q) for q in ("p50", "p99")}
    if args.json:
        print(json.dumps({"rate_hz": args.rate, "seconds": args.seconds, "repeats": args.repeats,
                          "rt_priority": args.rt_priority, **out}, indent=1))
    else:
        for name, s in out.items():
            print(f"{name:9s} p50 {s['p50_us']['median']:6.0f} ({s['p50_us']['min']:.0f}–{s['p50_us']['max']:.0f})"
                  f"  p99 {s['p99_us']['median']:6.0f} ({s['p99_us']['min']:.0f}–{s['p99_us']['max']:.0f})"
                  f"  max {s['max_us']['median']:6.0f} µs  missed {s['missed']['median']:.4f}"
                  f"  cpu {s['cpu']['median']:.2f}  " + (
                      f"ratio p50 {s['ratio_to_pymavlink']['p50']:.2f} p99 {s['ratio_to_pymavlink']['p99']:.2f}"
                      if "ratio_to_pymavlink" in s else ""))
        for name in ("pure", "compiled"):
            for q, pr in out[name]["paired"].items():
                print(f"{name:9s} {q} paired with the pymavlink run beside it: ratio median {pr['ratio_median']:.2f}"
                      f" ({pr['ratio_min']:.2f}–{pr['ratio_max']:.2f}), at or below in {pr['at_or_below']} of"
                      f" {pr['pairs']}, sign test p = {pr['sign_test_p']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

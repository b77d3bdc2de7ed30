"""`offboard sweep`: a robustness campaign (many offline runs, results in Parquet) and its report."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from offboard.cli.common import EXIT_OK, Subparsers, positive_int
from offboard.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    sweep = sub.add_parser(
        "sweep",
        help="a robustness campaign: many offline runs over a grid / sample (TOML), results in Parquet; "
        "`offboard sweep report DIR` draws the maps",
        description="offboard sweep CONFIG --out DIR [--workers N | --scheduler URL|local] [--json]; "
        "offboard sweep report DIR [--out DIR]",
    )
    sweep.add_argument("target", nargs="+", metavar="CONFIG | report DIR")
    sweep.add_argument("--out", type=Path, help="results directory (campaign) / figures directory (report)")
    where = sweep.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, help="processes of the in-process pool (default: all cores)")
    where.add_argument("--scheduler", metavar="URL|local",
                       help="Dask: tcp://HOST:PORT of a scheduler, or 'local' for a LocalCluster on 127.0.0.1")
    sweep.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    target = args.target
    if target[0] == "report":
        if len(target) != 2:
            raise UsageError("offboard sweep report DIR [--out DIR]")
        from offboard.campaign.execute import read_results
        from offboard.campaign.report import draw_maps, summarize

        results = Path(target[1])
        table = read_results(results)
        rep = summarize(table)
        figures = draw_maps(table, args.out or (results if results.is_dir() else results.parent))
        rep["figures"] = [str(f) for f in figures]
        if args.json:
            print(json.dumps(rep, indent=2))
        else:
            _print_sweep_report(rep)
        return EXIT_OK
    if len(target) != 1:
        raise UsageError("offboard sweep CONFIG --out DIR (or: offboard sweep report DIR)")
    if args.out is None:
        raise UsageError("offboard sweep CONFIG needs --out DIR")
    from offboard.campaign.config import load_campaign
    from offboard.campaign.execute import run_campaign
    from offboard.control.params import load_param_set

    campaign = load_campaign(Path(target[0]))
    for p in campaign.params:
        load_param_set(p)  # a bad design is a usage error now, not a thousand failed runs
    summary = run_campaign(campaign, args.out, workers=args.workers, scheduler=args.scheduler,
                           progress=not (args.no_progress or args.json))
    if args.json:
        print(json.dumps(summary.as_json()))
    else:
        fr = ", ".join(f"{v} {x:.3f}" for v, x in summary.stable_fraction.items())
        print(f"{summary.runs} runs ({summary.computed_now} computed now, {summary.failed} failed) in "
              f"{summary.wall_s:.1f} s, {summary.runs_per_s:.2f} runs/s; stable fraction: {fr} -> "
              f"{args.out / 'runs.parquet'}")
    return EXIT_OK


def _print_sweep_report(summary: dict[str, Any]) -> None:
    print(f"{summary['runs']} runs, {summary['failed']} failed; axes: {', '.join(summary['axes'])}")
    for params, d in summary["designs"].items():
        for v, s in d.items():
            print(f"{params} / {v}: stable in {100 * (s['stable_fraction'] or 0):.1f} % of runs")
            for a, m in s["along"].items():
                print(f"  {a}: every run stable for {m['all_stable_from']} .. {m['all_stable_to']}; first unstable "
                      f"below {m['first_unstable_below']}, above {m['first_unstable_above']}")
            w = s["worst_stable"]
            if w:
                print(f"  worst stable run: #{w['run_id']} peak {w['peak_deg']:.3g} deg")
            if s["diverged_runs"]:
                print(f"  diverged: runs {s['diverged_runs'][:10]}{' …' if len(s['diverged_runs']) > 10 else ''}")
    for f in summary.get("figures", []):
        print(f"figure: {f}")

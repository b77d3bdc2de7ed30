"""`offboard simulate`: the paper's Sec. VI experiment offline (three variants)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from offboard.cli.common import Subparsers, positive_int
from offboard.cli.experiment import (
    add_experiment_args,
    check_plot_dir,
    emit,
    parse_variants,
    progress_bar,
    scenario_from_args,
)

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    sim = sub.add_parser("simulate", help="run the paper's Sec. VI experiment offline (three variants)")
    add_experiment_args(sim, plot_dir="simulate-out")
    sim.add_argument("--substeps", type=positive_int, help="RK4 steps per control sample")
    sim.add_argument(
        "--no-omega-r-feedback",
        action="store_true",
        help="the controller's gyroscopic term uses Omega_r = 0 (as over MAVLink, which has no rotor speeds)",
    )
    sim.add_argument("--workers", type=positive_int, help="processes for the variants (default: up to 3)")
    sim.add_argument(
        "--capacity",
        action="store_true",
        help="also find the largest scale of the disturbance profile the NDO variant rejects",
    )


def run(args: argparse.Namespace) -> int:
    from offboard.experiments.capacity import disturbance_capacity
    from offboard.experiments.experiment import run_experiment

    pset, sc = scenario_from_args(args)
    variants = parse_variants(args)
    check_plot_dir(args)
    workers = args.workers or min(3, os.cpu_count() or 1)
    bar = progress_bar(sc.n_samples * len(variants), "simulate")
    try:
        result = run_experiment(pset, sc, variants, progress=bar.update if bar else None, workers=workers)
    finally:
        if bar is not None:
            bar.close()
    report = result.report()
    if args.capacity:
        report["capacity"] = disturbance_capacity(pset, sc)
    figures = None
    if not args.no_plots:
        from offboard.experiments.plots import write_figures

        def figures() -> list[Path]:
            return write_figures(result, args.plot_dir)

    return emit(report, args, "simulate", figures)

"""Benchmarks behind `offboard bench`: controller step time and offline simulation speed.

Figures, not pass/fail: the targets (step ≤ 20 µs median; three-variant 20 s experiment ≤ 10 s
wall on 2 cores) are compared in the README against what these print.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from typing import Any

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.model import TorqueModel
from offboard.control.params import load_param_set
from offboard.experiments.experiment import run_experiment
from offboard.experiments.scenario import Scenario

__all__ = ["bench_sim", "bench_step", "machine"]


def machine() -> dict[str, Any]:
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }


def bench_step(params: str = "paper", samples: int = 20000, warmup: int = 2000) -> dict[str, Any]:
    """Time ``AttitudeController.step`` (three axes, NDO on) on a realistic moving state."""
    pset = load_param_set(params)
    design = pset.design_at()
    ts = design.ts_s
    ctl = AttitudeController(design, TorqueModel(pset.controller_vehicle, ts), u_limit=(24.0, 24.0, 24.0))
    meas = [
        AttitudeMeasurement(
            (0.3 * math.sin(0.001 * k), -0.2 * math.cos(0.0013 * k), 0.1 * math.sin(0.0007 * k)),
            (0.3 * math.cos(0.001 * k), 0.26 * math.sin(0.0013 * k), 0.07 * math.cos(0.0007 * k)),
            0.1,
        )
        for k in range(samples + warmup)
    ]
    clock = time.perf_counter_ns
    times: list[int] = []
    step = ctl.step
    for k, m in enumerate(meas):
        t0 = clock()
        step(m)
        t1 = clock()
        if k >= warmup:
            times.append(t1 - t0)
    times.sort()
    us = [t / 1000.0 for t in times]
    return {
        "step_us_median": statistics.median(us),
        "step_us_p99": us[int(0.99 * (len(us) - 1))],
        "step_us_min": us[0],
        "samples": len(us),
        "params": pset.name,
        "target_us_median": 20.0,
        **machine(),
    }


def bench_sim(params: str = "paper", workers: int | None = None, repeats: int = 1) -> dict[str, Any]:
    """Wall time of the full three-variant experiment (default scenario of the parameter set)."""
    pset = load_param_set(params)
    sc = Scenario.from_param_set(pset)
    w = workers if workers is not None else min(3, os.cpu_count() or 1)
    walls: list[float] = []
    n_variants = 3
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = run_experiment(pset, sc, workers=w)
        walls.append(time.perf_counter() - t0)
        n_variants = len(res.traces)
    wall = statistics.median(walls)
    sim_s = sc.duration_s * n_variants
    return {
        "wall_s": wall,
        "sim_s": sim_s,
        "realtime_factor": sim_s / wall,
        "experiment_duration_s": sc.duration_s,
        "variants": n_variants,
        "workers": w,
        "samples_per_variant": sc.n_samples,
        "substeps": sc.substeps,
        "repeats": repeats,
        "target_wall_s": 10.0,
        "params": pset.name,
        **machine(),
    }

"""One campaign run: the offline experiment (the pure core against the nonlinear plant) for one RunSpec,
reduced to a row of figures of merit. Pure apart from reading the parameter file; deterministic in the
spec (the noise seed is part of it), so where and in which order it runs does not change its row."""

from __future__ import annotations

import math
import os
import socket
import time
from functools import lru_cache
from typing import Any

import numpy as np

from offboard.campaign.config import RunSpec
from offboard.campaign.fast import group_key, run_batch, supported
from offboard.campaign.metrics import variant_metrics
from offboard.control.params import ParamSet, load_param_set
from offboard.experiments.runner import run_variant
from offboard.experiments.scenario import Scenario

__all__ = ["TIMING_COLUMNS", "compute_batch", "compute_run"]

TIMING_COLUMNS = ("wall_s", "worker")


@lru_cache(maxsize=16)
def _pset(name: str) -> ParamSet:
    return load_param_set(name)


def _scenario(pset: ParamSet, spec: RunSpec) -> Scenario:
    x = dict(spec.inputs)
    changes: dict[str, Any] = {"duration_s": spec.duration_s, "noise_seed": spec.noise_seed}
    if "ts" in x:
        changes["ts_s"] = x["ts"]
    if "knowledge" in x:
        changes["knowledge_factor"] = x["knowledge"]
    if "disturbance_scale" in x:
        changes["disturbance_scale"] = x["disturbance_scale"]
    if "delay_ms" in x:
        changes["sensor_delay_s"] = x["delay_ms"] / 1000.0
    if "noise_att_deg" in x:
        changes["noise_att_deg"] = x["noise_att_deg"]
    if "noise_rate_deg_s" in x:
        changes["noise_rate_deg_s"] = x["noise_rate_deg_s"]
    groups = tuple((k.removeprefix("knowledge_"), x[k]) for k in x if k.startswith("knowledge_"))
    if groups:
        changes["knowledge_groups"] = groups
    if "initial_deg" in x:
        changes["initial_euler_rad"] = (math.radians(x["initial_deg"]),) * 3
    return Scenario.from_param_set(pset).with_overrides(**changes)


def compute_run(spec: RunSpec) -> dict[str, Any]:
    """The row of one run: run_id, params, the inputs, the seed, per variant the metrics, and timing."""
    t0 = time.perf_counter()
    pset = _pset(spec.params)
    row: dict[str, Any] = {"run_id": spec.run_id, "params": spec.params, **dict(spec.inputs),
                           "noise_seed": spec.noise_seed, "error": None}
    try:
        sc = _scenario(pset, spec)
        design = pset.design_at(sc.ts_s)
        for v in spec.variants:
            tr = run_variant(pset, sc, v, design=design)
            sel = tr.t_s >= spec.metric_from_s - 1e-12
            e = tr.error_deg[sel]
            ok = not tr.diverged and e.size > 0
            quarter = max(1, e.shape[0] // 4)
            row.update(variant_metrics(
                v, diverged_at_s=tr.diverged_at_s, window_ok=ok,
                peak=float(np.max(np.abs(e))) if ok else None,
                rms=float(np.sqrt(np.mean(e * e, axis=0)).max()) if ok else None,
                first_quarter=float(np.max(np.abs(e[:quarter]))) if ok else None,
                last_quarter=float(np.max(np.abs(e[-quarter:]))) if ok else None,
                saturated_fraction=float(np.mean(tr.saturated)) if tr.saturated.size else None,
                tolerance_deg=spec.tolerance_deg,
            ))
    except Exception as exc:  # a design that cannot be built at this T, a bad scenario: a failed run, not a crash
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


def compute_batch(specs: list[RunSpec], engine: str = "fast") -> list[dict[str, Any]]:
    """Rows of many runs: batched through the vectorized fast path where it covers them (one group of
    design, sampling time, length and disturbance shape at a time), else one by one on the reference."""
    if engine == "reference":
        return [compute_run(s) for s in specs]
    rows: dict[int, dict[str, Any]] = {}
    groups: dict[tuple[Any, ...], list[tuple[RunSpec, Scenario]]] = {}
    for spec in specs:
        try:
            pset = _pset(spec.params)
            sc = _scenario(pset, spec)
            pset.design_at(sc.ts_s)
        except Exception:
            rows[spec.run_id] = compute_run(spec)  # the reference says why, as a failed run
            continue
        if not supported(pset, sc):
            rows[spec.run_id] = compute_run(spec)
            continue
        groups.setdefault((group_key(spec.params, sc), spec.variants, spec.metric_from_s, spec.tolerance_deg),
                          []).append((spec, sc))
    for key, members in groups.items():
        t0 = time.perf_counter()
        _, variants, metric_from, tolerance = key
        pset = _pset(members[0][0].params)
        for spec, _sc in members:
            rows[spec.run_id] = {"run_id": spec.run_id, "params": spec.params, **dict(spec.inputs),
                                 "noise_seed": spec.noise_seed, "error": None}
        for v in variants:
            for (spec, _sc), part in zip(members, run_batch(pset, [m[1] for m in members], v, metric_from,
                                                              tolerance), strict=True):
                rows[spec.run_id].update(part)
        wall = (time.perf_counter() - t0) / len(members)
        for spec, _sc in members:
            rows[spec.run_id]["wall_s"] = wall  # the batch's time, shared
            rows[spec.run_id]["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return [rows[s.run_id] for s in specs]

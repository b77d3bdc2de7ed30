"""A campaign file (TOML), validated, expanded into one :class:`RunSpec` per run.

    [campaign]
    params = "flyable"            # a preset or a file, or a list of them (then `params` is an axis)
    duration = 10.0               # simulated s per run
    seed = 1                      # every run's noise seed derives from it (numpy SeedSequence)
    variants = ["ndo", "no_ndo"]  # of ndo, no_ndo, full_info
    metric_from = 5.0             # s: the figures of merit are taken from here to the end
    tolerance_deg = 5.0           # optional: a run is "stable" only if it never diverged and its peak error
                                  # from metric_from on stays below this (default: not diverged, i.e. < 90°)
    engine = "fast"               # "fast": vectorized across runs (campaign.fast); "reference": one by one

    [grid]                        # full factorial; each a list
    knowledge = [0.6, 0.8, 1.0]
    knowledge_inertia = [0.8, 1.2]  # and _arm, _rot_drag, _rotor, _mass: a group's factor on top of knowledge
    disturbance_scale = [0.5, 1.0]
    ts = [0.001, 0.01]
    delay_ms = [0, 20]
    noise_att_deg = [0.0, 0.1]
    noise_rate_deg_s = [0.0, 2.0]
    initial_deg = [-30, 0]        # the same angle on all three axes

    [sample]                      # sampled axes (crossed with the grid): Latin hypercube, Sobol or random
    method = "lhs"
    n = 64
    [sample.ranges]
    knowledge = [0.5, 1.5]

Unknown keys are an error. A run's inputs are its columns in the results, named as here.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.errors import UsageError

__all__ = ["AXES", "Campaign", "RunSpec", "load_campaign"]

AXES: dict[str, tuple[float, float]] = {  # name → allowed range
    "knowledge": (0.05, 5.0),
    # on top of `knowledge`, per parameter group of the controller's model (Scenario.KNOWLEDGE_GROUPS)
    "knowledge_inertia": (0.05, 5.0),
    "knowledge_arm": (0.05, 5.0),
    "knowledge_rot_drag": (0.05, 5.0),
    "knowledge_rotor": (0.05, 5.0),
    "knowledge_mass": (0.05, 5.0),
    "disturbance_scale": (-100.0, 100.0),
    "ts": (1e-4, 0.05),
    "delay_ms": (0.0, 500.0),
    "noise_att_deg": (0.0, 10.0),
    "noise_rate_deg_s": (0.0, 100.0),
    "initial_deg": (-80.0, 80.0),
}
VARIANTS = ("ndo", "no_ndo", "full_info")


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run: which design, the swept inputs (by config name), the seed of its measurement noise."""

    run_id: int
    params: str
    inputs: tuple[tuple[str, float], ...]
    noise_seed: int
    duration_s: float
    variants: tuple[str, ...]
    metric_from_s: float
    tolerance_deg: float | None = None


@dataclass(frozen=True, slots=True)
class Campaign:
    params: tuple[str, ...]
    duration_s: float
    seed: int
    variants: tuple[str, ...]
    metric_from_s: float
    tolerance_deg: float | None
    engine: str
    grid: dict[str, tuple[float, ...]] = field(default_factory=dict)
    sample_method: str | None = None
    sample_n: int = 0
    sample_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    source: Path | None = None

    @property
    def axis_names(self) -> list[str]:
        return [*self.grid, *(k for k in self.sample_ranges if k not in self.grid)]

    def runs(self) -> list[RunSpec]:
        """Every run, in a fixed order (run_id = position); seeds derive from ``seed`` and run_id only."""
        grid_points = list(itertools.product(*self.grid.values())) if self.grid else [()]
        samples: list[dict[str, float]] = [{}]
        if self.sample_method is not None:
            samples = _sample(self.sample_method, self.sample_n, self.sample_ranges, self.seed)
        specs = []
        combos = itertools.product(self.params, grid_points, samples)
        seeds = np.random.SeedSequence(self.seed)
        n_total = len(self.params) * len(grid_points) * len(samples)
        child = seeds.generate_state(n_total, dtype=np.uint32)
        for run_id, (params, point, sample) in enumerate(combos):
            inputs = dict(zip(self.grid, point, strict=True)) | sample
            specs.append(RunSpec(run_id, params, tuple((k, float(v)) for k, v in inputs.items()),
                                 int(child[run_id]) + 1, self.duration_s, self.variants, self.metric_from_s,
                                 self.tolerance_deg))
        return specs


def _sample(method: str, n: int, ranges: Mapping[str, tuple[float, float]], seed: int) -> list[dict[str, float]]:
    from scipy.stats import qmc

    d = len(ranges)
    if method == "lhs":
        u = qmc.LatinHypercube(d=d, seed=seed).random(n)
    elif method == "sobol":
        u = qmc.Sobol(d=d, scramble=True, seed=seed).random(n)
    else:
        u = np.random.default_rng(seed).random((n, d))
    lo = np.array([r[0] for r in ranges.values()])
    hi = np.array([r[1] for r in ranges.values()])
    x = qmc.scale(u, lo, hi) if d else u
    return [dict(zip(ranges, (float(v) for v in row), strict=True)) for row in x]


def _num(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise UsageError(f"{where}: {v!r} is not a finite number")
    return float(v)


def _in_range(where: str, name: str, v: float) -> float:
    lo, hi = AXES[name]
    if not lo <= v <= hi:
        raise UsageError(f"{where}: {v:g} outside [{lo:g}, {hi:g}]")
    return v


def parse_campaign(raw: Mapping[str, Any], source: Path | None = None) -> Campaign:
    unknown = set(raw) - {"campaign", "grid", "sample"}
    if unknown:
        raise UsageError(f"unknown table(s): {', '.join(sorted(unknown))} (use [campaign], [grid], [sample])")
    c = dict(raw.get("campaign", {}))
    params = c.pop("params", "flyable")
    params_t = tuple(params) if isinstance(params, list) else (params,)
    if not params_t or not all(isinstance(p, str) and p for p in params_t):
        raise UsageError("campaign.params: a preset name or file, or a list of them")
    duration = _num("campaign.duration", c.pop("duration", 20.0))
    seed = c.pop("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UsageError(f"campaign.seed: {seed!r} is not an integer ≥ 0")
    variants = tuple(c.pop("variants", ["ndo", "no_ndo"]))
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        raise UsageError(f"campaign.variants: {bad or 'none'}; choose from {', '.join(VARIANTS)}")
    metric_from = _num("campaign.metric_from", c.pop("metric_from", 5.0 if duration > 5.0 else 0.0))
    engine = c.pop("engine", "fast")
    if engine not in ("fast", "reference"):
        raise UsageError(f"campaign.engine: {engine!r}; use fast or reference")
    tol_raw = c.pop("tolerance_deg", None)
    tolerance = None if tol_raw is None else _num("campaign.tolerance_deg", tol_raw)
    if tolerance is not None and not tolerance > 0:
        raise UsageError("campaign.tolerance_deg must be > 0")
    if not 0 < duration <= 600 or not 0 <= metric_from < duration:
        raise UsageError("campaign.duration must be in (0, 600] s and metric_from in [0, duration)")
    if c:
        raise UsageError(f"campaign: unknown key(s) {', '.join(sorted(c))}")
    grid: dict[str, tuple[float, ...]] = {}
    for k, vals in dict(raw.get("grid", {})).items():
        if k not in AXES:
            raise UsageError(f"grid.{k}: unknown axis (axes: {', '.join(AXES)})")
        if not isinstance(vals, list) or not vals:
            raise UsageError(f"grid.{k}: a non-empty list")
        grid[k] = tuple(_in_range(f"grid.{k}", k, _num(f"grid.{k}", v)) for v in vals)
    s = dict(raw.get("sample", {}))
    method = s.pop("method", None) if s else None
    n = s.pop("n", 0)
    ranges_raw = dict(s.pop("ranges", {}))
    if s:
        raise UsageError(f"sample: unknown key(s) {', '.join(sorted(s))}")
    ranges: dict[str, tuple[float, float]] = {}
    if method is not None:
        if method not in ("lhs", "sobol", "random"):
            raise UsageError(f"sample.method: {method!r}; use lhs, sobol or random")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 1_000_000:
            raise UsageError(f"sample.n: {n!r}; an integer in 1..1000000")
        for k, r in ranges_raw.items():
            if k not in AXES:
                raise UsageError(f"sample.ranges.{k}: unknown axis (axes: {', '.join(AXES)})")
            if k in grid:
                raise UsageError(f"sample.ranges.{k}: already a grid axis")
            if not isinstance(r, list) or len(r) != 2:
                raise UsageError(f"sample.ranges.{k}: [low, high]")
            lo, hi = (_in_range(f"sample.ranges.{k}", k, _num(f"sample.ranges.{k}", x)) for x in r)
            if not lo < hi:
                raise UsageError(f"sample.ranges.{k}: low must be < high")
            ranges[k] = (lo, hi)
        if not ranges:
            raise UsageError("sample: give [sample.ranges] for the sampled axes")
    elif ranges_raw or n:
        raise UsageError("sample: give a method (lhs, sobol or random)")
    return Campaign(params_t, duration, seed, variants, metric_from, tolerance, engine, grid, method, int(n), ranges,
                    source)


def load_campaign(path: Path) -> Campaign:
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{path}: no such campaign file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not valid TOML: {exc}") from None
    try:
        return parse_campaign(raw, path)
    except UsageError as exc:
        raise UsageError(f"{path}: {exc}") from None

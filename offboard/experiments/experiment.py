"""The Sec. VI experiment: three variants, figures of merit, the report `offboard simulate` prints."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from offboard.control.design import AxisDesigns
from offboard.control.params import ParamSet
from offboard.experiments.metrics import AXES, axis_metrics
from offboard.experiments.runner import VARIANTS, Trace, run_variant
from offboard.experiments.scenario import Scenario
from offboard.worker_pool import parent_bound_pool

__all__ = ["ExperimentResult", "run_experiment"]


@dataclass(frozen=True, slots=True)
class ExperimentResult:
    pset: ParamSet
    scenario: Scenario
    design: AxisDesigns
    traces: dict[str, Trace]

    def metrics(self) -> dict[str, dict[str, dict[str, Any]]]:
        sc = self.scenario
        return {
            name: {ax: axis_metrics(tr, i, sc.ts_s, sc.duration_s) for i, ax in enumerate(AXES)}
            for name, tr in self.traces.items()
        }

    def report(self) -> dict[str, Any]:
        """The JSON object of `offboard simulate --json` (keys are a stable interface)."""
        m = self.metrics()
        ratio: dict[str, float | None] = {}
        for ax in AXES:
            try:
                a = m["no_ndo"][ax]["peak_8_20_deg"]
                b = m["ndo"][ax]["peak_8_20_deg"]
            except KeyError:
                ratio[ax] = None
                continue
            ratio[ax] = (a / b) if (a is not None and b) else None
        extra: dict[str, Any] = {}
        for ax in AXES:
            try:
                pn, pf = m["ndo"][ax]["p2p_8_20_deg"], m["no_ndo"][ax]["p2p_8_20_deg"]
                fi = m["full_info"][ax]["peak_8_20_deg"]
                nd = m["ndo"][ax]["peak_8_20_deg"]
            except KeyError:
                continue
            extra[ax] = {
                "p2p_ratio_ndo_over_no_ndo": (pn / pf) if (pn is not None and pf) else None,
                "peak_ratio_ndo_over_full_info": (nd / fi) if (nd is not None and fi) else None,
            }
        interp = {
            "param_set": self.pset.name,
            "param_file": str(self.pset.path) if self.pset.path else None,
            **self.pset.interpretation,
            "angles": "attitude error from the zero reference, degrees; yaw wrapped to ±180°",
            "u_max_abs": (
                "largest applied |u| (N for roll/pitch, N·m for yaw); u_demand_max_abs is what eq. (24) asked for"
            ),
            "settle": "time after 5 s until |error| stays inside the band on [5, 8) s; null if it never does",
            "reject_10pct_after_5s_s": "time after 5 s until |error| stays within 10 % of its [5, 8) s peak",
            "causal_state": "x2(k) = Xi(k) + T*dXi/dt(k) (eq. 12); NDO updated with u(k-1)'s outcome at k",
            "gyroscopic_term": "roll uses pitch rate, pitch uses roll rate with opposite sign (errata E1)",
            "scenario": self.scenario.summary(),
            "design": self.design.summary(),
        }
        return {
            "variants": m,
            "peak_ratio_no_ndo_over_ndo": ratio,
            "ratios": extra,
            "diverged": {name: tr.divergence_reason for name, tr in self.traces.items() if tr.diverged},
            "interpretation": interp,
        }


def _run_one(args: tuple[ParamSet, Scenario, str]) -> Trace:
    return run_variant(*args)


def run_experiment(
    pset: ParamSet,
    scenario: Scenario,
    variants: Sequence[str] = tuple(VARIANTS),
    *,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
) -> ExperimentResult:
    """Run the variants (in ``workers`` processes when > 1) and collect their traces."""
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f"unknown variant {v!r} (choose from {', '.join(VARIANTS)})")
    design = pset.design_at(scenario.ts_s)
    traces: dict[str, Trace] = {}
    if workers > 1 and len(variants) > 1:
        with parent_bound_pool(min(workers, len(variants))) as pool:
            for v, tr in zip(variants, pool.map(_run_one, [(pset, scenario, v) for v in variants]), strict=True):
                traces[v] = tr
                if progress is not None:
                    progress(scenario.n_samples)
    else:
        for v in variants:
            traces[v] = run_variant(pset, scenario, v, design=design, progress=progress)
    return ExperimentResult(pset=pset, scenario=scenario, design=design, traces=traces)

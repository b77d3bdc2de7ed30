"""What disturbance a design can reject: static actuator authority and a search over profile scale.

"Rejected" here means: the run does not diverge, the error is back within 0.5° before the
time-varying part starts (at 7.99 s), and the peak on [8.5, end] s stays below 5°, on every
axis. The search scales the whole scenario profile (0/10/eq. 30 by default) and bisects
between the largest scale that passed and the smallest that failed.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from offboard.control.params import ParamSet
from offboard.experiments.metrics import AXES, axis_metrics
from offboard.experiments.runner import run_variant
from offboard.experiments.scenario import Scenario
from sim_bridge.disturbance import to_angular_acceleration

__all__ = ["disturbance_capacity", "static_authority"]

SETTLED_DEG = 0.5
PEAK_DEG = 5.0


def static_authority(pset: ParamSet, sc: Scenario) -> tuple[float, float, float]:
    """Largest constant disturbance (in the scenario's unit) each saturated channel can cancel."""
    v = pset.vehicle
    ix, iy, iz = v.inertia_kg_m2
    arm = v.moment_arm_m
    accel = tuple(sc.saturation[a] * arm[a] / (ix, iy, iz)[a] for a in range(3))
    k = to_angular_acceleration(sc.disturbance_unit, v)
    return (accel[0] / k[0], accel[1] / k[1], accel[2] / k[2])


def _rejected(pset: ParamSet, sc: Scenario, scale: float, variant: str) -> tuple[bool, str]:
    trial = replace(sc, disturbance_scale=sc.disturbance_scale * scale)
    tr = run_variant(pset, trial, variant)
    if tr.diverged:
        return False, tr.divergence_reason or "diverged"
    for i, ax in enumerate(AXES):
        m = axis_metrics(tr, i, sc.ts_s, sc.duration_s)
        e799 = m["err_at_7p99_deg"]
        if e799 is not None and abs(e799) > SETTLED_DEG:
            return False, f"{ax}: error {e799:.3g}° at 7.99 s"
        pk = m["peak_8p5_20_deg"]
        if pk is not None and pk > PEAK_DEG:
            return False, f"{ax}: peak {pk:.3g}° on [8.5, end] s"
    return True, "rejected"


def disturbance_capacity(
    pset: ParamSet, sc: Scenario, variant: str = "ndo", iterations: int = 6, max_scale: float = 64.0
) -> dict[str, Any]:
    auth = static_authority(pset, sc)
    ok, fail = 0.0, math.inf
    why_fail = ""
    scale = 1.0
    trials: list[dict[str, Any]] = []
    while scale <= max_scale:
        passed, why = _rejected(pset, sc, scale, variant)
        trials.append({"scale": scale, "rejected": passed, "why": why})
        if passed:
            ok = scale
            scale *= 2.0
        else:
            fail, why_fail = scale, why
            break
    if math.isfinite(fail):
        lo = ok if ok > 0 else 0.0
        hi = fail
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            passed, why = _rejected(pset, sc, mid, variant)
            trials.append({"scale": mid, "rejected": passed, "why": why})
            if passed:
                lo = mid
            else:
                hi, why_fail = mid, why
        ok, fail = lo, hi
    return {
        "unit": {"torque": "N*m", "acceleration": "rad/s^2", "channel": "N"}[sc.disturbance_unit],
        "criterion": f"no divergence, |e(7.99 s)| <= {SETTLED_DEG} deg, peak on [8.5, end] <= {PEAK_DEG} deg",
        "axes": {ax: {"static_authority": None if math.isinf(auth[i]) else auth[i]} for i, ax in enumerate(AXES)},
        "max_rejected_scale": ok,
        "min_failed_scale": None if math.isinf(fail) else fail,
        "first_failure": why_fail or None,
        "searched_up_to": max_scale,
        "trials": trials,
        "variant": variant,
    }

"""Offline closed loop: the pure controller against the nonlinear plant, one variant at a time.

Variants of Sec. VI: ``ndo`` (the proposal), ``no_ndo`` (d̂ = 0) and ``full_info`` (no NDO,
the true disturbance fed to the law). Each sample: measure the plant at t_k, run one
controller step, hold the command for T while RK4 integrates the plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from offboard.control.controller import AttitudeController, AttitudeMeasurement, DisturbanceSource
from offboard.control.design import ControllerDesign
from offboard.control.model import TorqueModel
from offboard.control.params import ParamSet
from offboard.sim.scenario import Scenario
from sim_bridge.disturbance import to_angular_acceleration
from sim_bridge.dynamics import QuadrotorPlant

__all__ = ["VARIANTS", "Trace", "run_variant"]

VARIANTS: dict[str, DisturbanceSource] = {"ndo": "ndo", "no_ndo": "none", "full_info": "known"}
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Trace:
    """Sampled signals of one run (rows = samples; columns = roll, pitch, yaw)."""

    variant: str
    t_s: FloatArray
    euler_rad: FloatArray
    euler_rate_rad_s: FloatArray
    d_true: FloatArray  # in the profile's unit
    d_hat: FloatArray  # the law's disturbance, converted to the profile's unit with the controller's model
    u: FloatArray  # applied channel command
    u_demand: FloatArray
    saturated: npt.NDArray[np.bool_]
    diverged: bool
    diverged_at_s: float | None
    divergence_reason: str | None

    @property
    def error_deg(self) -> FloatArray:
        """Attitude error from the zero reference, degrees (yaw wrapped to ±180°)."""
        e = np.degrees(self.euler_rad)
        e[:, 2] -= 360.0 * np.round(e[:, 2] / 360.0)
        return e


def run_variant(
    pset: ParamSet,
    scenario: Scenario,
    variant: str,
    *,
    design: ControllerDesign | None = None,
    progress: Callable[[int], None] | None = None,
) -> Trace:
    """Run one variant of the experiment and return its trace (stops early on divergence)."""
    source = VARIANTS[variant]
    ts = scenario.ts_s
    design = design or pset.design_at(ts)
    believed = pset.vehicle.scaled(scenario.knowledge_factor)
    controller = AttitudeController(
        design,
        TorqueModel(believed, ts),
        u_limit=scenario.saturation,
        d_hat_bound_rad_s2=scenario.d_hat_bound_rad_s2,
        disturbance=source,
    )
    plant = QuadrotorPlant(
        pset.vehicle,
        u_limit=scenario.saturation,
        disturbance=scenario.profile(),
        disturbance_unit=scenario.disturbance_unit,
        euler0_rad=scenario.initial_euler_rad,
        euler_rate0_rad_s=scenario.initial_rate_rad_s,
    )
    profile = plant.disturbance
    d_to_accel_believed = to_angular_acceleration(scenario.disturbance_unit, believed)
    inv_t2 = 1.0 / (ts * ts)
    weight = pset.vehicle.m_kg * pset.vehicle.g_m_s2
    limit_rad = math.radians(scenario.divergence_deg)
    n = scenario.n_samples
    rows_t: list[float] = []
    rows_ang: list[tuple[float, float, float]] = []
    rows_rate: list[tuple[float, float, float]] = []
    rows_dt: list[tuple[float, float, float]] = []
    rows_dh: list[tuple[float, float, float]] = []
    rows_u: list[tuple[float, float, float]] = []
    rows_ud: list[tuple[float, float, float]] = []
    rows_sat: list[tuple[bool, bool, bool]] = []
    diverged_at: float | None = None
    reason: str | None = None
    known = source == "known"
    report_every = max(1, n // 100)
    if pset.bumpless_start:
        s0 = plant.state
        controller.engage(AttitudeMeasurement((s0[6], s0[7], s0[8]), (s0[9], s0[10], s0[11])))
    for k in range(n):
        t = k * ts
        s = plant.state
        ang = (s[6], s[7], s[8])
        rate = (s[9], s[10], s[11])
        if not all(math.isfinite(x) for x in s):
            diverged_at, reason = t, "a state became non-finite"
            break
        worst = max(abs(ang[0]), abs(ang[1]), abs(math.remainder(ang[2], 2.0 * math.pi)))
        if worst > limit_rad:
            diverged_at = t
            reason = f"an angle left ±{scenario.divergence_deg:g}° at t = {t:.3f} s"
            break
        d_acc = plant.disturbance_accel(t) if known else None
        omega_r = plant.omega_r_rad_s if scenario.omega_r_feedback else 0.0
        out = controller.step(AttitudeMeasurement(ang, rate, omega_r), (0.0, 0.0, 0.0), d_acc)
        tilt = math.cos(ang[0]) * math.cos(ang[1])
        u1 = min(weight / tilt, 2.0 * weight) if tilt > 0.05 else 2.0 * weight
        rows_t.append(t)
        rows_ang.append(ang)
        rows_rate.append(rate)
        rows_dt.append(profile(t))
        dh = out.d_hat
        rows_dh.append(
            (
                dh[0] * inv_t2 / d_to_accel_believed[0],
                dh[1] * inv_t2 / d_to_accel_believed[1],
                dh[2] * inv_t2 / d_to_accel_believed[2],
            )
        )
        rows_u.append(out.u)
        rows_ud.append(out.u_demand)
        rows_sat.append(out.saturated)
        plant.advance(ts, u1, out.u, scenario.substeps)
        if progress is not None and (k + 1) % report_every == 0:
            progress(report_every)

    def arr(rows: list[tuple[float, float, float]]) -> FloatArray:
        return np.asarray(rows, dtype=np.float64).reshape(-1, 3)

    return Trace(
        variant=variant,
        t_s=np.asarray(rows_t, dtype=np.float64),
        euler_rad=arr(rows_ang),
        euler_rate_rad_s=arr(rows_rate),
        d_true=arr(rows_dt),
        d_hat=arr(rows_dh),
        u=arr(rows_u),
        u_demand=arr(rows_ud),
        saturated=np.asarray(rows_sat, dtype=np.bool_).reshape(-1, 3),
        diverged=diverged_at is not None,
        diverged_at_s=diverged_at,
        divergence_reason=reason,
    )

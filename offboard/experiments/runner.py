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

from offboard.control.controller import AttitudeController, AttitudeMeasurement, ControlOutput, DisturbanceSource
from offboard.control.design import AxisDesigns
from offboard.control.kinematics import euler_rates_from_body_rates, largest_angle_rad
from offboard.control.model import TorqueModel, Vec3
from offboard.control.params import ParamSet
from offboard.experiments.scenario import Scenario
from sim_bridge.disturbance import Profile, to_angular_acceleration
from sim_bridge.dynamics import QuadrotorPlant
from sim_bridge.sensors import AttitudeSensor

__all__ = ["VARIANTS", "Trace", "TraceRecorder", "run_variant"]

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


class TraceRecorder:
    """Collects one run's samples into a :class:`Trace` (offline here, over MAVLink in the loopback)."""

    def __init__(self, ts_s: float, profile: Profile, d_to_accel_believed: Vec3) -> None:
        self._ts = ts_s
        self._profile = profile
        self._inv_t2 = 1.0 / (ts_s * ts_s)
        self._conv = d_to_accel_believed
        self._rows: list[tuple[float, ...]] = []

    def record(self, k: int, meas: AttitudeMeasurement, out: ControlOutput) -> None:
        """Sample k: the measurement, the true disturbance, and d̂ in the profile's unit (controller's model)."""
        t = k * self._ts
        dh, c, s = out.d_hat, self._conv, self._inv_t2
        self._rows.append(
            (
                t,
                *meas.euler_rad,
                *meas.euler_rate_rad_s,
                *self._profile(t),
                dh[0] * s / c[0],
                dh[1] * s / c[1],
                dh[2] * s / c[2],
                *out.u,
                *out.u_demand,
                *(float(x) for x in out.saturated),
            )
        )

    def trace(self, variant: str, diverged_at_s: float | None, reason: str | None) -> Trace:
        a = np.asarray(self._rows, dtype=np.float64).reshape(-1, 22)
        return Trace(
            variant=variant,
            t_s=a[:, 0].copy(),
            euler_rad=a[:, 1:4].copy(),
            euler_rate_rad_s=a[:, 4:7].copy(),
            d_true=a[:, 7:10].copy(),
            d_hat=a[:, 10:13].copy(),
            u=a[:, 13:16].copy(),
            u_demand=a[:, 16:19].copy(),
            saturated=a[:, 19:22] > 0.5,
            diverged=diverged_at_s is not None,
            diverged_at_s=diverged_at_s,
            divergence_reason=reason,
        )


def _measured(sensor: AttitudeSensor, euler: Vec3, euler_rate: Vec3, omega_r: float) -> AttitudeMeasurement:
    sensor.sample(euler, euler_rate)
    e, body = sensor.report()
    try:
        rates = euler_rates_from_body_rates(e, body)
    except ValueError:
        rates = (math.nan, math.nan, math.nan)  # gimbal lock: the controller refuses the sample
    return AttitudeMeasurement(e, rates, omega_r)


def run_variant(
    pset: ParamSet,
    scenario: Scenario,
    variant: str,
    *,
    design: AxisDesigns | None = None,
    progress: Callable[[int], None] | None = None,
) -> Trace:
    """Run one variant of the experiment and return its trace (stops early on divergence)."""
    source = VARIANTS[variant]
    ts = scenario.ts_s
    design = design or pset.design_at(ts)
    believed = scenario.believed(pset.vehicle)
    controller = AttitudeController(
        design,
        TorqueModel(believed, ts),
        u_limit=scenario.saturation,
        d_hat_bound_rad_s2=scenario.d_hat_bound_rad_s2,
        disturbance=source,
        attitude_filter_s=pset.attitude_filter_s,
        attitude_bias=pset.rate_bias,
        ndo_residual=pset.ndo_residual,
    )
    plant = QuadrotorPlant(
        pset.vehicle,
        u_limit=scenario.saturation,
        disturbance=scenario.profile(),
        disturbance_unit=scenario.disturbance_unit,
        euler0_rad=scenario.initial_euler_rad,
        euler_rate0_rad_s=scenario.initial_rate_rad_s,
    )
    recorder = TraceRecorder(ts, plant.disturbance, to_angular_acceleration(scenario.disturbance_unit, believed))
    weight = pset.vehicle.m_kg * pset.vehicle.g_m_s2
    limit_rad = math.radians(scenario.divergence_deg)
    n = scenario.n_samples
    diverged_at: float | None = None
    reason: str | None = None
    known = source == "known"
    report_every = max(1, n // 100)
    sensor = None
    if scenario.noise_att_deg > 0 or scenario.noise_rate_deg_s > 0 or scenario.sensor_delay_s > 0:
        sensor = AttitudeSensor(
            scenario.noise_att_deg, scenario.noise_rate_deg_s, round(scenario.sensor_delay_s / ts), scenario.noise_seed
        )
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
        if largest_angle_rad(ang) > limit_rad:
            diverged_at = t
            reason = f"an angle left ±{scenario.divergence_deg:g}° at t = {t:.3f} s"
            break
        d_acc = plant.disturbance_accel(t) if known else None
        omega_r = plant.omega_r_rad_s if scenario.omega_r_feedback else 0.0
        meas = AttitudeMeasurement(ang, rate, omega_r)
        if sensor is None:
            out = controller.step(meas, (0.0, 0.0, 0.0), d_acc)
        else:  # the controller sees what an estimator and a gyro report; the trace keeps the truth
            out = controller.step(_measured(sensor, ang, rate, omega_r), (0.0, 0.0, 0.0), d_acc)
        tilt = math.cos(ang[0]) * math.cos(ang[1])
        u1 = min(weight / tilt, 2.0 * weight) if tilt > 0.05 else 2.0 * weight
        recorder.record(k, meas, out)
        plant.advance(ts, u1, out.u, scenario.substeps)
        if progress is not None and (k + 1) % report_every == 0:
            progress(report_every)
    return recorder.trace(variant, diverged_at, reason)

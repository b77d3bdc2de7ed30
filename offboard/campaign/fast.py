"""The campaign's fast path: many runs of the offline experiment at once, vectorized across runs with numpy.

The same arithmetic as the reference (``offboard.experiments.runner.run_variant``: the pure
``AttitudeController`` against ``sim_bridge``'s ``QuadrotorPlant`` and ``AttitudeSensor``), written once
per step for an array of runs instead of once per run: the Python overhead of a step is paid once for
the whole batch. The reference stays the definition — ``tests/campaign/test_fast.py`` checks this
against it on random designs and scenarios to within float tolerance — and runs whatever this does not
cover (an attitude filter, a disturbance file; :func:`supported`).

Only the attitude half of the plant is integrated: eqs. (5)–(7) do not depend on position, and the
collective thrust is the runner's tilt-compensated weight.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from offboard.campaign.metrics import variant_metrics
from offboard.control.model import TorqueModel
from offboard.control.params import ParamSet
from offboard.experiments.runner import VARIANTS
from offboard.experiments.scenario import Scenario
from sim_bridge.disturbance import eq30, to_angular_acceleration

__all__ = ["run_batch", "supported"]

F = npt.NDArray[np.float64]
TWO_PI = 2.0 * math.pi


def supported(pset: ParamSet, sc: Scenario) -> bool:
    """Whether the vectorized loop can fly it: one design on all three axes, no attitude filter, D1's NDO residual,
    a profile it knows."""
    return (pset.yaw_design_spec is None and pset.attitude_filter_s == 0.0 and pset.ndo_residual == "angle"
            and sc.disturbance in ("paper", "zero", "constant"))


def group_key(pset_name: str, sc: Scenario) -> tuple[Any, ...]:
    """Runs that can share a batch: same design, sampling, length, disturbance shape and limits."""
    return (pset_name, sc.ts_s, sc.n_samples, sc.substeps, sc.disturbance, sc.disturbance_unit,
            sc.disturbance_value, sc.saturation, sc.d_hat_bound_rad_s2, sc.divergence_deg, sc.omega_r_feedback)


def _base_profile(kind: str, value: float, t: float) -> float:
    """The profile without its scale (paper: 0 / 10 / eq. 30; constant: value from 5 s)."""
    if kind == "paper":
        return 0.0 if t < 5.0 else (10.0 if t < 8.0 else eq30(t))
    if kind == "constant":
        return value if t >= 5.0 else 0.0
    return 0.0


class _Noise:
    """The exact draws of each run's AttitudeSensor(seed) — per step three angle then three rate gaussians
    (when on) from random.Random — produced a block of steps at a time (memory bounded by the block)."""

    BLOCK = 512

    def __init__(self, scenarios: Sequence[Scenario], on: npt.NDArray[np.bool_]) -> None:
        self._rngs = [random.Random(sc.noise_seed) if on[i] else None for i, sc in enumerate(scenarios)]
        self._sigma = [(math.radians(sc.noise_att_deg), math.radians(sc.noise_rate_deg_s)) for sc in scenarios]
        self._start = 0
        n = len(scenarios)
        self._att = np.zeros((self.BLOCK, n, 3))
        self._rate = np.zeros((self.BLOCK, n, 3))
        self._fill(0)

    def _fill(self, start: int) -> None:
        self._start = start
        self._att[:] = 0.0
        self._rate[:] = 0.0
        for i, rng in enumerate(self._rngs):
            if rng is None:
                continue
            sa, sr = self._sigma[i]
            g = rng.gauss
            for j in range(self.BLOCK):
                if sa > 0:
                    self._att[j, i] = (g(0.0, sa), g(0.0, sa), g(0.0, sa))
                if sr > 0:
                    self._rate[j, i] = (g(0.0, sr), g(0.0, sr), g(0.0, sr))

    def at(self, k: int) -> tuple[F, F]:
        if k >= self._start + self.BLOCK:
            self._fill(k)
        return self._att[k - self._start], self._rate[k - self._start]


def run_batch(pset: ParamSet, scenarios: Sequence[Scenario], variant: str, metric_from_s: float,
              tolerance_deg: float | None) -> list[dict[str, Any]]:
    """Per scenario (all of one :func:`group_key`), the campaign metrics of ``variant`` (as compute_run's)."""
    source = VARIANTS[variant]
    sc0 = scenarios[0]
    N = len(scenarios)
    ts = sc0.ts_s
    n = sc0.n_samples
    designs = pset.design_at(ts)
    if not designs.is_uniform:  # the vectorized loop holds one design for the three axes
        raise ValueError("the fast engine flies one design on all three axes; this set has its own yaw design")
    design = designs.roll
    spec = design.spec
    r1, r2, r3 = spec.rho
    b0 = spec.model_numerator
    L = spec.ndo_gain
    K, ci, cp, pole = design.precontroller_gain, design.c_int, design.c_pole, design.precontroller_pole
    int_sign = K * ci * b0
    lim = np.array(sc0.saturation)
    bound = np.array(sc0.d_hat_bound_rad_s2) * ts * ts
    # the controller's model per run (knowledge factor), as TorqueModel holds it
    drag = np.empty((N, 3))
    coup = np.empty((N, 3))
    gyro = np.empty((N, 2))
    g = np.empty((N, 3))
    conv = np.empty((N, 3))  # profile → believed angular acceleration (the d-hat the trace logs)
    for i, sc in enumerate(scenarios):
        believed = sc.believed(pset.vehicle)
        m = TorqueModel(believed, ts)
        drag[i], coup[i], gyro[i], g[i] = m._drag, m._inertia_coupling, m._gyro, m.g
        conv[i] = to_angular_acceleration(sc.disturbance_unit, believed)
    # the true plant (constants as QuadrotorPlant holds them)
    v = pset.vehicle
    ix, iy, iz = v.inertia_kg_m2
    cr, cpc, cy = (iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz
    gr, gp = v.jr_kg_m2 / ix, v.jr_kg_m2 / iy
    lr, lp, iyaw = v.l_m / ix, v.l_m / iy, 1.0 / iz
    dr, dp, dy = v.k_rot[0] * v.l_m / ix, v.k_rot[1] * v.l_m / iy, v.k_rot[2] / iz
    kd = np.array(to_angular_acceleration(sc0.disturbance_unit, v))
    d_over_b, b = v.d_drag / v.b_lift, v.b_lift
    weight = v.m_kg * v.g_m_s2
    scale = np.array([sc.disturbance_scale for sc in scenarios])
    kind, dval = sc0.disturbance, sc0.disturbance_value
    substeps = sc0.substeps
    limit_rad = math.radians(sc0.divergence_deg)
    # state
    ang = np.array([sc.initial_euler_rad for sc in scenarios], dtype=np.float64)
    rate = np.array([sc.initial_rate_rad_s for sc in scenarios], dtype=np.float64)
    omega_r = np.zeros(N)
    t_plant = 0.0
    # sensors (the runner makes one only when a run asks for noise or delay)
    has_sensor = np.array([sc.noise_att_deg > 0 or sc.noise_rate_deg_s > 0 or sc.sensor_delay_s > 0
                           for sc in scenarios])
    delay = np.array([round(sc.sensor_delay_s / ts) for sc in scenarios])
    sensing = bool(has_sensor.any())
    ring = int(delay.max()) + 1  # the sensor's buffer (deque(maxlen = delay + 1)) as a ring per run
    noise = _Noise(scenarios, has_sensor) if sensing else None
    hist_e = np.zeros((ring, N, 3)) if sensing else np.zeros((0, N, 3))
    hist_b = np.zeros((ring, N, 3)) if sensing else np.zeros((0, N, 3))
    rows_idx = np.arange(N)
    # controller state
    d_hat_ndo = np.zeros((N, 3))
    pred = np.zeros((N, 3))
    has_pred = np.zeros(N, dtype=bool)
    integ = np.zeros((N, 3))
    lag = np.zeros((N, 3))
    if pset.bumpless_start:
        integ = (sum(spec.rho) / b0) * ang / (K * ci)
    # metrics
    alive = np.ones(N, dtype=bool)
    diverged_at = np.full(N, np.nan)
    first_k = next((k for k in range(n) if k * ts >= metric_from_s - 1e-12), n)
    win = n - first_k
    quarter = max(1, win // 4)
    peak = np.zeros(N)
    q_first = np.zeros(N)
    q_last = np.zeros(N)
    sumsq = np.zeros((N, 3))
    sat_count = np.zeros(N)
    rec_count = np.zeros(N)
    for k in range(n):
        t = k * ts
        # divergence, as the runner checks it before each sample
        finite = np.isfinite(ang).all(axis=1) & np.isfinite(rate).all(axis=1)
        largest = np.maximum(np.maximum(np.abs(ang[:, 0]), np.abs(ang[:, 1])),
                             np.abs(np.remainder(ang[:, 2] + math.pi, TWO_PI) - math.pi))
        newly = alive & (~finite | (largest > limit_rad))
        if newly.any():
            diverged_at[newly] = t
            alive &= ~newly
            ang[newly], rate[newly] = 0.0, 0.0  # frozen: nothing recorded from here
        if not alive.any():
            break
        # what the controller measures
        meas_ang, meas_rate = ang, rate
        if noise is not None:
            n_att, n_rate = noise.at(k)
            sphi, cphi = np.sin(ang[:, 0]), np.cos(ang[:, 0])
            sth, cth = np.sin(ang[:, 1]), np.cos(ang[:, 1])
            body = np.stack([rate[:, 0] - sth * rate[:, 2],
                             cphi * rate[:, 1] + sphi * cth * rate[:, 2],
                             -sphi * rate[:, 1] + cphi * cth * rate[:, 2]], axis=1)
            hist_e[k % ring] = ang + n_att
            hist_b[k % ring] = body + n_rate
            j = np.maximum(0, k - delay) % ring
            e_rep, b_rep = hist_e[j, rows_idx], hist_b[j, rows_idx]
            sphi, cphi = np.sin(e_rep[:, 0]), np.cos(e_rep[:, 0])
            cth = np.cos(e_rep[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                tth = np.tan(e_rep[:, 1])
                qr = sphi * b_rep[:, 1] + cphi * b_rep[:, 2]
                er = np.stack([b_rep[:, 0] + qr * tth, cphi * b_rep[:, 1] - sphi * b_rep[:, 2], qr / cth], axis=1)
            er[np.abs(cth) < 1e-9] = np.nan  # gimbal lock: the controller refuses the sample
            meas_ang = np.where(has_sensor[:, None], e_rep, ang)
            meas_rate = np.where(has_sensor[:, None], er, rate)
        om_fb = omega_r if sc0.omega_r_feedback else np.zeros(N)
        # the controller step (AttitudeController.step, reference 0)
        x1 = np.remainder(meas_ang + math.pi, TWO_PI) - math.pi
        x2 = x1 + ts * meas_rate
        err = -x1
        valid = np.isfinite(x2).all(axis=1) & np.isfinite(om_fb)
        raw = (1.0 - L) * d_hat_ndo + L * (x2 - pred)
        raw = np.where(raw > bound, bound, np.where(raw < -bound, -bound, raw))
        raw = np.where(np.isnan(raw), d_hat_ndo, raw)
        upd = (valid & has_pred)[:, None]
        d_hat_ndo = np.where(upd, raw, d_hat_ndo)
        if source == "ndo":
            d_hat = d_hat_ndo
        elif source == "known":
            base = _base_profile(kind, dval, t)
            d_hat = (scale * base)[:, None] * kd[None, :] * (ts * ts)
        else:
            d_hat = np.zeros((N, 3))
        dphi, dth, dpsi = x2[:, 0] - x1[:, 0], x2[:, 1] - x1[:, 1], x2[:, 2] - x1[:, 2]
        f = np.stack([
            (2.0 - drag[:, 0]) * x2[:, 0] + (drag[:, 0] - 1.0) * x1[:, 0] + dth * dpsi * coup[:, 0]
            + dth * gyro[:, 0] * om_fb,
            (2.0 - drag[:, 1]) * x2[:, 1] + (drag[:, 1] - 1.0) * x1[:, 1] + dphi * dpsi * coup[:, 1]
            - dphi * gyro[:, 1] * om_fb,
            (2.0 - drag[:, 2]) * x2[:, 2] + (drag[:, 2] - 1.0) * x1[:, 2] + dphi * dth * coup[:, 2],
        ], axis=1)
        vv = K * (err + ci * integ + cp * lag)
        with np.errstate(invalid="ignore", over="ignore"):
            ud = (b0 * vv - r1 * (f + d_hat) - r2 * x2 - r3 * x1) / (g * r1)
        u = np.clip(ud, -lim, lim)
        sat = (ud > lim) | (ud < -lim)
        hold = sat & ((int_sign / (g * r1)) * err * ud > 0.0)
        ok = valid & np.isfinite(ud).all(axis=1) & alive
        u = np.where(ok[:, None], u, 0.0)
        sat = np.where(ok[:, None], sat, False)
        pred = np.where(ok[:, None], f + g * u, pred)
        has_pred = ok.copy()  # a refused sample forgets the prediction (DisturbanceObserver.forget)
        integ = np.where(ok[:, None] & ~hold, integ + err, integ)
        lag = np.where(ok[:, None], pole * lag + err, lag)
        # record (the true attitude)
        e_deg = np.degrees(ang)
        e_deg[:, 2] -= 360.0 * np.round(e_deg[:, 2] / 360.0)
        rec = alive
        sat_count += np.where(rec, sat.sum(axis=1), 0)
        rec_count += rec
        if k >= first_k:
            a = np.abs(e_deg).max(axis=1)
            peak = np.where(rec, np.maximum(peak, a), peak)
            sumsq += np.where(rec[:, None], e_deg * e_deg, 0.0)
            if k < first_k + quarter:
                q_first = np.where(rec, np.maximum(q_first, a), q_first)
            if k >= n - quarter:
                q_last = np.where(rec, np.maximum(q_last, a), q_last)
        # the plant over one sample (QuadrotorPlant.advance: u saturated again, ZOH, RK4)
        tilt = np.cos(ang[:, 0]) * np.cos(ang[:, 1])
        with np.errstate(divide="ignore"):
            u1 = np.where(tilt > 0.05, np.minimum(weight / tilt, 2.0 * weight), 2.0 * weight)
        up = np.where(np.isnan(u), 0.0, u)
        up = np.clip(up, -lim, lim)
        s24 = 0.5 * (u1 + up[:, 2] / d_over_b)
        s13 = 0.5 * (u1 - up[:, 2] / d_over_b)
        fr = (0.5 * (s13 - up[:, 1]), 0.5 * (s24 - up[:, 0]), 0.5 * (s13 + up[:, 1]), 0.5 * (s24 + up[:, 0]))
        om = [np.sqrt(np.maximum(x, 0.0) / b) for x in fr]
        omega_r = -om[0] + om[1] - om[2] + om[3]
        h = ts / substeps
        tt = t_plant
        y = np.concatenate([ang, rate], axis=1)

        def deriv(tq: float, y: F, up: F = up, omega_r: F = omega_r) -> F:
            d = _base_profile(kind, dval, tq) * scale
            ph, th, ps = y[:, 3], y[:, 4], y[:, 5]
            return np.stack([
                ph, th, ps,
                th * ps * cr + gr * th * omega_r + lr * up[:, 0] - dr * ph + kd[0] * d,
                ph * ps * cpc - gp * ph * omega_r + lp * up[:, 1] - dp * th + kd[1] * d,
                ph * th * cy + iyaw * up[:, 2] - dy * ps + kd[2] * d,
            ], axis=1)

        for _ in range(substeps):
            k1 = deriv(tt, y)
            k2 = deriv(tt + 0.5 * h, y + 0.5 * h * k1)
            k3 = deriv(tt + 0.5 * h, y + 0.5 * h * k2)
            k4 = deriv(tt + h, y + h * k3)
            y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            tt += h
        t_plant = t_plant + ts
        ang = np.where(alive[:, None], y[:, :3], ang)
        rate = np.where(alive[:, None], y[:, 3:], rate)
    out = []
    for i in range(N):
        whole = bool(np.isnan(diverged_at[i])) and win > 0
        out.append(variant_metrics(
            variant, diverged_at_s=None if np.isnan(diverged_at[i]) else float(diverged_at[i]), window_ok=whole,
            peak=float(peak[i]), rms=float(np.sqrt(sumsq[i] / win).max()) if win else None,
            first_quarter=float(q_first[i]), last_quarter=float(q_last[i]),
            saturated_fraction=float(sat_count[i] / (3 * rec_count[i])) if rec_count[i] else None,
            tolerance_deg=tolerance_deg,
        ))
    return out

"""Identification of the autopilot's inner loop from logged setpoints and responses (pure, no I/O).

The `rates` and `attitude` output modes fly the paper's law on a model of the loop below them
(architecture.md); these fits measure that model instead of guessing it (notes.md §2: on ArduCopter
SITL the assumed τ decided the hover error by a factor of six).

* rate loop, first order + transport delay:  τ ẏ = K u(t − d) − y
* attitude loop, second order + delay:       ÿ = ω_n² (K u(t − d) − y) − 2ζω_n ẏ

The fit is output-error least squares (scipy.optimize): the continuous model is simulated from the
logged setpoint (piecewise constant, held) on a 1 ms grid and compared with the logged response at the
log's own sample times — no resampling of the response, so sample jitter (notes.md §2: PX4's 8/12 ms)
and measurement noise bias nothing. The delay is searched on the grid; for each, the continuous
parameters are fitted on the *fit* segment. Quality is the variance accounted for, VAF = 1 −
var(y − ŷ)/var(y), of the simulation on the *check* segment — data not used to fit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize, signal

from offboard.control.errors import ParameterError

__all__ = ["LoopFit", "fit_first_order", "fit_second_order", "vaf"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LoopFit:
    """One axis' identified inner loop. ``omega_n_rad_s``/``zeta`` only for second order, ``tau_s`` only for first."""

    order: int
    period_s: float
    delay_s: float
    gain: float
    vaf_fit: float
    vaf_check: float
    tau_s: float = math.nan
    omega_n_rad_s: float = math.nan
    zeta: float = math.nan
    samples: int = 0
    residual_rms: float = math.nan  # RMS of (response − model) on the check segment: noise and model error

    def acceptable(self, min_vaf: float) -> bool:
        return math.isfinite(self.vaf_check) and self.vaf_check >= min_vaf


def vaf(y: FloatArray, y_hat: FloatArray) -> float:
    """Variance accounted for: 1 − var(y − ŷ)/var(y) (1 is perfect; ≤ 0 explains nothing)."""
    v = float(np.var(y))
    return 1.0 - float(np.var(y - y_hat)) / v if v > 0 else math.nan


MAX_DELAY_S = 0.25  # PX4's and ArduCopter's yaw fits sat on an earlier bound of 0.1 s (notes.md §2)
GRID_S = 0.001  # the models are simulated on this grid; the response is compared at the log's own times


def _input_on_grid(t: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    grid = np.arange(t[0], t[-1] + GRID_S, GRID_S)
    idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
    return grid, u[idx]


def _response(params: FloatArray, order: int, delay_steps: int, u_grid: FloatArray) -> FloatArray:
    """The model's output on the grid, from rest (ZOH discretization, input delayed by whole grid steps)."""
    u_late = np.concatenate([np.zeros(delay_steps), u_grid[: len(u_grid) - delay_steps]])
    if order == 1:
        tau, k = params
        a = math.exp(-GRID_S / tau)
        return np.asarray(signal.lfilter([0.0, k * (1.0 - a)], [1.0, -a], u_late), dtype=np.float64)
    num, den = _second_order_zoh(*params)
    return np.asarray(signal.lfilter(num, den, u_late), dtype=np.float64)


def _second_order_zoh(wn: float, zeta: float, k: float) -> tuple[FloatArray, FloatArray]:
    """k·ω_n²/(s² + 2ζω_n s + ω_n²) held over GRID_S, as a z-transfer function: what scipy's
    ``cont2discrete(..., method="zoh")`` gives (a test holds it to that), written out for the 2×2 state
    x = (y, ẏ) — the fit evaluates it thousands of times, and cont2discrete's generality cost half its time.
    With Φ = e^{A·h} and Γ = ∫₀ʰ e^{A·s} ds·B: G(z) = (Γ₁ z + Φ₁₂Γ₂ − Φ₂₂Γ₁)/(z² − tr Φ·z + det Φ)."""
    a = np.array([[0.0, 1.0, 0.0], [-wn * wn, -2.0 * zeta * wn, k * wn * wn], [0.0, 0.0, 0.0]])
    m = linalg.expm(a * GRID_S)  # [[Φ, Γ], [0, 1]]
    p11, p12, p21, p22, g1, g2 = m[0, 0], m[0, 1], m[1, 0], m[1, 1], m[0, 2], m[1, 2]
    num = np.array([0.0, g1, p12 * g2 - p22 * g1])
    den = np.array([1.0, -(p11 + p22), p11 * p22 - p12 * p21])
    return num, den


def _fit_output_error(
    t_s: Sequence[float], u: Sequence[float], y: Sequence[float], order: int, split_s: float, max_delay_s: float
) -> tuple[FloatArray, float, float, float, int, float]:
    """Output-error least squares (unbiased for measurement noise, whatever the sample jitter): for each
    delay on the grid, the continuous parameters that make the simulated response match the logged one on
    the fit segment; the delay kept is the best fit's. Returns (params, delay_s, vaf_fit, vaf_check, n,
    residual RMS on the check segment)."""
    t = np.asarray(t_s, dtype=np.float64)
    uu = np.asarray(u, dtype=np.float64)
    yy = np.asarray(y, dtype=np.float64)
    if len(t) < 20 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(uu)) or not np.all(np.isfinite(yy)):
        raise ParameterError("identification log: need at least 20 finite samples with increasing times")
    if float(np.ptp(uu)) == 0.0:
        raise ParameterError("identification log without excitation (the setpoint never changed)")
    grid, u_grid = _input_on_grid(t, uu)
    fit_mask = t < split_s
    check_mask = ~fit_mask
    if fit_mask.sum() < 10 or check_mask.sum() < 10:
        raise ParameterError("identification log: the fit and check segments need 10 samples each")
    if order == 1:
        x0, lo, hi = np.array([0.05, 1.0]), np.array([0.002, 0.05]), np.array([2.0, 20.0])
    else:
        x0, lo, hi = np.array([10.0, 0.8, 1.0]), np.array([0.5, 0.05, 0.05]), np.array([200.0, 5.0, 20.0])
    best: tuple[float, FloatArray, int] | None = None
    for n in range(0, round(max_delay_s / GRID_S) + 1, 2):

        def resid(p: FloatArray, n: int = n) -> FloatArray:
            y_sim = np.interp(t[fit_mask], grid, _response(p, order, n, u_grid))
            return np.asarray(y_sim - yy[fit_mask], dtype=np.float64)

        sol = optimize.least_squares(resid, x0, bounds=(lo, hi), x_scale="jac")
        if best is None or sol.cost < best[0]:
            best = (float(sol.cost), np.asarray(sol.x, dtype=np.float64), n)
    assert best is not None
    _, params, n = best
    y_hat = np.interp(t, grid, _response(params, order, n, u_grid))
    residual = float(np.sqrt(np.mean((yy[check_mask] - y_hat[check_mask]) ** 2)))
    return (params, n * GRID_S, vaf(yy[fit_mask], y_hat[fit_mask]), vaf(yy[check_mask], y_hat[check_mask]), len(t),
            residual)


def fit_first_order(
    t_s: Sequence[float], u: Sequence[float], y: Sequence[float], *, split_s: float,
    max_delay_s: float = MAX_DELAY_S,
) -> LoopFit:
    """Rate loop: τ, gain and delay from setpoint ``u`` and response ``y`` (fit before ``split_s``, check after)."""
    p, delay, q_fit, q_check, n, res = _fit_output_error(t_s, u, y, 1, split_s, max_delay_s)
    period = float(np.median(np.diff(np.asarray(t_s))))
    return LoopFit(1, period, delay, float(p[1]), q_fit, q_check, tau_s=float(p[0]), samples=n, residual_rms=res)


def fit_second_order(
    t_s: Sequence[float], u: Sequence[float], y: Sequence[float], *, split_s: float,
    max_delay_s: float = MAX_DELAY_S,
) -> LoopFit:
    """Attitude loop: ω_n, ζ, gain and delay (fit before ``split_s``, check after)."""
    p, delay, q_fit, q_check, n, res = _fit_output_error(t_s, u, y, 2, split_s, max_delay_s)
    period = float(np.median(np.diff(np.asarray(t_s))))
    return LoopFit(
        2, period, delay, float(p[2]), q_fit, q_check, omega_n_rad_s=float(p[0]), zeta=float(p[1]), samples=n,
        residual_rms=res,
    )

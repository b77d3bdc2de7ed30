"""A complementary filter on the measured attitude: gyro-propagated, pulled to the estimate.

Why (docs/paper-decisions.md, D14): the law and the NDO use x2(k) = Ξ(k) + T·Ξ̇(k) (eq. 12), so the
NDO's residual x2(k) − f(k−1) − g·u(k−1) carries the *angle* noise of every sample at full weight.
Divided by T² to an acceleration that is σ_Ξ·√(L/2)/T² rad/s² of "disturbance" — with an EKF's 0.1° at
100 Hz and the flyable NDO (L = 0.39) that is ~8 rad/s², twice the roll authority, and the observer
made the vehicle worse than none (17° against 5.5°). Between samples the attitude is known far better
from the integrated rate than from the next estimate, so

    Ξ_p(k) = Ξ_f(k−1) + T·(Ξ̇(k−1) + Ξ̇(k))/2            (trapezoid: exact to O(T³) for clean signals)
    Ξ_f(k) = Ξ_p(k) + (1 − a)·wrap(Ξ(k) − Ξ_p(k)),   a = e^{−T/τ_f}

passes the estimate below 1/τ_f and the integrated rate above it: no lag for a correct rate, white
angle noise scaled by √((1−a)/(1+a)). ``τ_f = 0`` (the paper presets) passes the measurement through.
"""

from __future__ import annotations

import math

from offboard.control.errors import ParameterError
from offboard.control.model import Vec3

__all__ = ["AttitudeFilter"]

_TWO_PI = 2.0 * math.pi


def _wrap(x: float) -> float:
    return (x + math.pi) % _TWO_PI - math.pi


class AttitudeFilter:
    """Three-axis complementary filter with time constant ``tau_s`` at sampling time ``ts_s``."""

    __slots__ = ("_a", "_angle", "_rate", "_tau", "_ts")

    def __init__(self, tau_s: float, ts_s: float) -> None:
        if isinstance(tau_s, bool) or not (math.isfinite(tau_s) and tau_s >= 0):
            raise ParameterError(f"attitude filter time constant must be >= 0 s (0 = off), got {tau_s!r}")
        if tau_s and tau_s < ts_s:
            raise ParameterError(
                f"attitude filter time constant {tau_s} s is shorter than the sampling time {ts_s} s "
                "(it would do nothing); use 0 for off or at least a few samples"
            )
        self._tau = float(tau_s)
        self._ts = ts_s
        self._a = math.exp(-ts_s / tau_s) if tau_s > 0 else 0.0
        self._angle: Vec3 | None = None
        self._rate: Vec3 = (0.0, 0.0, 0.0)

    @property
    def tau_s(self) -> float:
        return self._tau

    @property
    def enabled(self) -> bool:
        return self._a > 0.0

    def reset(self) -> None:
        """Forget the state: the next measurement is taken as it is."""
        self._angle = None

    def take_state(self, other: AttitudeFilter) -> None:
        """Continue from ``other``'s filtered angle (a retune; the time constant may differ)."""
        self._angle = other._angle if self._a else None
        self._rate = other._rate

    def update(self, angle: Vec3, rate: Vec3) -> Vec3:
        """The filtered angles for this sample's measured angles and Euler rates.

        A non-finite input is passed through unchanged (the controller refuses the sample) and
        the state is kept, so one bad sample does not poison the next ones.
        """
        if not self._a:
            return angle
        if not all(math.isfinite(x) for x in (*angle, *rate)):
            return angle
        prev = self._angle
        if prev is None:
            out = angle
        else:
            h = 0.5 * self._ts
            w0, k = self._rate, 1.0 - self._a
            out_l = [0.0, 0.0, 0.0]
            for i in range(3):
                pred = prev[i] + h * (w0[i] + rate[i])
                out_l[i] = _wrap(pred + k * _wrap(angle[i] - pred))
            out = (out_l[0], out_l[1], out_l[2])
        self._angle = out
        self._rate = rate
        return out

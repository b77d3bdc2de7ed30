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

Rate bias (2026-12-22): a reported rate with a constant bias b makes that filter sit τ_f·b away from the
estimate — ArduCopter SITL reports −0.012 to −0.019 °/s in a steady hover, and with τ_f = 0.5 s our hold was
off level by 0.006–0.009° on each axis, to the fourth decimal −τ_f × the mean reported rate (the bench's
tlogs), while the P loop, which reads the angle alone, held 0.0000°: that offset was most of the "still-air
noise" of our law there. So the filter also estimates the bias, the second-order complementary filter of
attitude estimation (the integral term of Mahony's filter):

    Ξ_p(k) = Ξ_f(k−1) + T·((Ξ̇(k−1) + Ξ̇(k))/2 − b̂(k−1)),   e = wrap(Ξ(k) − Ξ_p(k))
    Ξ_f(k) = Ξ_p(k) + (1 − a)·e,                          b̂(k) = b̂(k−1) − T·e/(τ_f·τ_b)

whose error obeys s² + s/τ_f + 1/(τ_f·τ_b) = 0: real poles near −1/τ_f and −1/τ_b for τ_b = 8·τ_f (the
bias is learnt over a few τ_b); |b̂| ≤ 0.02 rad/s; and only while the axis turns slower than 2 °/s, as gyro
bias is learnt at rest: PX4 SIH's angle and rate disagree during a 10° step (their latencies differ), and
learnt as bias that left the holds after its steps 0.14–0.20° off, against 0.03–0.04° without learning (the
sitl group, 2026-12-22). The law takes the rate less b̂ too (:meth:`AttitudeFilter.unbiased`).

``learn_bias=False`` (``[controller] rate_bias = false``, live ``ATT_BIAS_ON`` 0) keeps b̂ = 0: the first-order
filter above. Where the autopilot reports no bias it only costs: PX4 SIH's hover shows none (−τ_f × its mean
rate 0.003°, against offsets of −0.007/−0.003° that P has too), and with the NDO on, learning it raised our
still-air tilt RMS from 0.024–0.026° to 0.029–0.032° (2026-12-22, docs/disturbance.md), so the PX4 presets do not.
"""

from __future__ import annotations

import math

from offboard.control.errors import ParameterError
from offboard.control.model import Vec3

__all__ = ["BIAS_LEARN_BELOW_RAD_S", "BIAS_LIMIT_RAD_S", "BIAS_TIME_FACTOR", "AttitudeFilter"]

_TWO_PI = 2.0 * math.pi
BIAS_TIME_FACTOR = 8.0  # τ_b = 8·τ_f (module docstring)
BIAS_LIMIT_RAD_S = 0.02
BIAS_LEARN_BELOW_RAD_S = math.radians(2.0)  # learnt only while the axis' rate is below this (module docstring)


def _wrap(x: float) -> float:
    return (x + math.pi) % _TWO_PI - math.pi


class AttitudeFilter:
    """Three-axis complementary filter with time constant ``tau_s`` at sampling time ``ts_s``."""

    __slots__ = ("_a", "_angle", "_bias", "_kb", "_rate", "_tau", "_ts")

    def __init__(self, tau_s: float, ts_s: float, learn_bias: bool = True) -> None:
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
        self._kb = ts_s / (tau_s * BIAS_TIME_FACTOR * tau_s) if tau_s > 0 and learn_bias else 0.0
        self._angle: Vec3 | None = None
        self._rate: Vec3 = (0.0, 0.0, 0.0)
        self._bias: list[float] = [0.0, 0.0, 0.0]

    @property
    def tau_s(self) -> float:
        return self._tau

    @property
    def enabled(self) -> bool:
        return self._a > 0.0

    @property
    def learns_bias(self) -> bool:
        """Whether b̂ is estimated (on, and not ``learn_bias=False``)."""
        return self._kb > 0.0

    @property
    def rate_bias(self) -> Vec3:
        """b̂, the reported rates' estimated bias (rad/s; 0 when off)."""
        b = self._bias
        return (b[0], b[1], b[2])

    def unbiased(self, rate: Vec3) -> Vec3:
        """The measured rates less the estimated bias (the rates themselves when no bias is learnt — the filter off
        or ``learn_bias=False``, where b̂ stays 0: no work per sample on those paths)."""
        if not self._kb:
            return rate
        b = self._bias
        return (rate[0] - b[0], rate[1] - b[1], rate[2] - b[2])

    def reset(self) -> None:
        """Forget the angle: the next measurement is taken as it is (the rate bias, the sensor's, is kept)."""
        self._angle = None

    def take_state(self, other: AttitudeFilter) -> None:
        """Continue from ``other``'s filtered angle and bias (a retune; the time constant may differ; a filter that
        does not learn the bias starts from none)."""
        self._angle = other._angle if self._a else None
        self._rate = other._rate
        self._bias = list(other._bias) if self._kb else [0.0, 0.0, 0.0]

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
            ts = self._ts
            h = 0.5 * ts
            w0, k, kb, b = self._rate, 1.0 - self._a, self._kb, self._bias
            out_l = [0.0, 0.0, 0.0]
            for i in range(3):
                pred = prev[i] + h * (w0[i] + rate[i]) - ts * b[i]
                e = _wrap(angle[i] - pred)
                out_l[i] = _wrap(pred + k * e)
                if kb and -BIAS_LEARN_BELOW_RAD_S < rate[i] < BIAS_LEARN_BELOW_RAD_S:
                    b[i] = min(BIAS_LIMIT_RAD_S, max(-BIAS_LIMIT_RAD_S, b[i] - kb * e))
            out = (out_l[0], out_l[1], out_l[2])
        self._angle = out
        self._rate = rate
        return out

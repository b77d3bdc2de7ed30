"""A notch on the disturbance estimate the law uses (D21): d̂ passes a second-order IIR notch before eq. (24).

Why: an observer fast enough to matter on a real autopilot meets a lightly damped mode of the loop below that
the identified first-order model does not hold — on ArduCopter the 20 Hz gyro low-pass inside its rate loop,
seen at 16–17 Hz (docs/disturbance.md). The observer reads that mode as a disturbance and the law feeds it
back. A notch at the mode takes the observer's gain away there and leaves it where the disturbances are (the
paper's eq. (30) is below 1 Hz); the observer itself (eqs. 13–14) is unchanged: it keeps comparing the
measurement with the command actually applied, so its estimate and its stability (eq. 18) are the paper's.

The filter is scipy's :func:`scipy.signal.iirnotch` (the bilinear transform of s² + ω0² over s² + (ω0/Q)s +
ω0², with Q = f0 / bandwidth), written out so that the per-sample path needs no scipy; its unity gain at 0 Hz
means a constant disturbance is used in full. tests/control/test_notch.py holds it to scipy's coefficients and
its steady state to lfilter's.
"""

from __future__ import annotations

import math

from offboard.control.errors import DesignError
from offboard.control.model import Vec3

__all__ = ["Biquad", "NotchFilter", "notch_coefficients"]

Biquad = tuple[tuple[float, float, float], tuple[float, float, float]]  # (b0, b1, b2), (1, a1, a2)


def notch_coefficients(f0_hz: float, bandwidth_hz: float, ts_s: float) -> Biquad:
    """scipy.signal.iirnotch(f0, Q = f0 / bandwidth, fs = 1 / ts) for 0 < f0 < Nyquist and 0 < bandwidth ≤ 2·f0."""
    fs = 1.0 / ts_s
    if not (math.isfinite(f0_hz) and 0.0 < f0_hz < fs / 2.0):
        raise DesignError(f"notch frequency {f0_hz!r} Hz must be above 0 and below the Nyquist rate {fs / 2:g} Hz")
    if not (math.isfinite(bandwidth_hz) and 0.0 < bandwidth_hz <= 2.0 * f0_hz):
        raise DesignError(f"notch bandwidth {bandwidth_hz!r} Hz must be above 0 and at most twice its frequency "
                          f"({2 * f0_hz:g} Hz)")
    w0 = 2.0 * math.pi * f0_hz / fs
    bw = w0 * bandwidth_hz / f0_hz  # ω0 / Q
    gain = 1.0 / (1.0 + math.tan(bw / 2.0))
    c = math.cos(w0)
    return (gain, -2.0 * c * gain, gain), (1.0, -2.0 * c * gain, 2.0 * gain - 1.0)


class NotchFilter:
    """Three axes of an optional notch (direct form II transposed); an axis without one passes its input."""

    __slots__ = ("_coef", "_s1", "_s2", "active")

    def __init__(self, notches: tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
                 ts_s: float) -> None:
        """``notches``: (f0 Hz, bandwidth Hz) per axis, f0 = 0 for none (its bandwidth then unused)."""
        self._coef: list[Biquad | None] = [None if f0 == 0.0 else notch_coefficients(f0, bw, ts_s)
                                           for f0, bw in notches]
        self._s1 = [0.0, 0.0, 0.0]
        self._s2 = [0.0, 0.0, 0.0]
        self.active: bool = any(c is not None for c in self._coef)  # read every sample: fixed at construction

    def settle(self, value: Vec3) -> None:
        """Start at rest on ``value`` (its steady state for that input: the output then equals it, bumpless)."""
        for i in range(3):
            c = self._coef[i]
            if c is None:
                continue
            (_, b1, b2), (_, a1, a2) = c
            x = value[i]
            y = x  # unity DC gain: at rest the output equals the input
            self._s2[i] = b2 * x - a2 * y
            self._s1[i] = b1 * x - a1 * y + self._s2[i]

    def reset(self) -> None:
        self._s1 = [0.0, 0.0, 0.0]
        self._s2 = [0.0, 0.0, 0.0]

    def take_state(self, other: NotchFilter, value: Vec3) -> None:
        """A retune: continue ``other``'s state on every axis whose notch is unchanged; start the others at rest
        on ``value`` (the estimate carried over), so the d̂ the law uses does not jump."""
        self.settle(value)
        for i in range(3):
            if self._coef[i] is not None and self._coef[i] == other._coef[i]:
                self._s1[i], self._s2[i] = other._s1[i], other._s2[i]

    def update(self, x: Vec3) -> Vec3:
        """One sample in, one out."""
        out = [x[0], x[1], x[2]]
        for i in range(3):
            c = self._coef[i]
            if c is None:
                continue
            (b0, b1, b2), (_, a1, a2) = c
            xi = x[i]
            y = b0 * xi + self._s1[i]
            self._s1[i] = b1 * xi - a1 * y + self._s2[i]
            self._s2[i] = b2 * xi - a2 * y
            out[i] = y
        return (out[0], out[1], out[2])

"""The discrete nonlinear disturbance observer, eqs. (13)–(14), implemented causally.

With β(x2) = L·x2 (the paper's choice), eqs. (13)–(14) give

    d̂(k+1) = (1 − L)·d̂(k) + L·(x2(k+1) − f(k) − g·u(k)),

the model residual low-pass filtered with pole 1 − L. This is the form implemented: it is
algebraically identical to the z-recursion (a test runs both side by side) and lets the
estimate be bounded without winding up the internal state.

Causality: x2(k+1) = Ξ(k+2) is known only at sample k+1, so the update that uses the outcome
of u(k) runs at the start of sample k+1, before u(k+1) is computed. u(k) is the command
actually applied (after saturation), so saturation is not mistaken for a disturbance.

What x2(k+1) is observed as (D22). D1 measures x2 = Ξ(k) + T·Ξ̇(k), so x2(k+1) − x2(k) holds the new *angle*
sample's step Ξ(k+1) − Ξ(k) besides the rate's: wherever the autopilot's angle and its rate disagree (an EKF's
corrections, which no gyro sees) the residual reads the difference, over T², as an acceleration. On PX4 SIH in
still air that is 10× the rest of d̂ below 0.25 Hz (2026-12-25, docs/paper-decisions.md D22).
With ``t_rate`` given, :meth:`update` observes x2(k+1) as x2(k) + T·Ξ̇(k+1) instead: the model's own shift
x1(k+1) = x2(k) and the new rate, so only the rate equation is compared — on a rate-loop model exactly the
forward-Euler ω(k+1) − ω(k) = T(ω̇ model + d). The two are the same where angle and rate agree (the models of
the design checks); a torque that moves the vehicle moves the rate, and is seen either way.
"""

from __future__ import annotations

import math

from offboard.control.errors import DesignError
from offboard.control.model import Vec3

__all__ = ["DisturbanceObserver"]


class DisturbanceObserver:
    """Three-axis NDO with gain L (eq. 14; one for all axes or one per axis) and an optional bound on |d̂|
    (model units, rad/step²)."""

    __slots__ = ("_base", "_bound", "_d_hat", "_gain", "_pred")

    def __init__(self, gain: float | Vec3, bound: Vec3 = (math.inf, math.inf, math.inf)) -> None:
        gains = (gain, gain, gain) if isinstance(gain, int | float) else tuple(gain)
        if len(gains) != 3 or not all(math.isfinite(x) and abs(1.0 - x) < 1.0 for x in gains):
            raise DesignError(f"NDO gain L = {gain!r} must satisfy |1 − L| < 1 (eq. 18)")
        if any(not b > 0 for b in bound):
            raise DesignError(f"NDO bound must be > 0 on every axis, got {bound!r}")
        self._gain: Vec3 = (float(gains[0]), float(gains[1]), float(gains[2]))
        self._bound = bound
        self._d_hat: list[float] = [0.0, 0.0, 0.0]
        self._pred: Vec3 | None = None
        self._base: Vec3 | None = None  # x2(k) the pending prediction started from (D22)

    @property
    def gain(self) -> Vec3:
        """L per axis."""
        return self._gain

    @property
    def estimate(self) -> Vec3:
        """d̂(k), the current estimate (rad per step², i.e. T²·d̄)."""
        d = self._d_hat
        return (d[0], d[1], d[2])

    def reset(self, d_hat: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self._d_hat = list(d_hat)
        self._pred = None
        self._base = None

    def update(self, x2_now: Vec3, t_rate: Vec3 | None = None) -> Vec3:
        """Take x2(k) = Ξ(k+1) (predicted from this sample's measurement) and return d̂(k).

        Uses the prediction f(k−1) + g·u(k−1) stored by :meth:`record`. On the first sample
        (nothing recorded yet) the estimate stays at its reset value. ``t_rate`` = T·Ξ̇(k): x2(k) is observed
        as the x2(k−1) recorded plus it, not ``x2_now`` (D22; the module's docstring).
        """
        pred = self._pred
        if pred is not None:
            base = self._base
            if t_rate is not None and base is not None:
                x2_now = (base[0] + t_rate[0], base[1] + t_rate[1], base[2] + t_rate[2])
            L = self._gain
            d = self._d_hat
            for i in range(3):
                raw = (1.0 - L[i]) * d[i] + L[i] * (x2_now[i] - pred[i])
                b = self._bound[i]
                if raw > b:
                    raw = b
                elif raw < -b:
                    raw = -b
                elif math.isnan(raw):  # a bad sample: keep the previous estimate
                    raw = d[i]
                d[i] = raw
        return self.estimate

    def take_state(self, other: DisturbanceObserver) -> None:
        """Continue from ``other``'s estimate and pending prediction (a retune: same T, new gain or bound)."""
        b = self._bound
        self._d_hat = [max(-b[i], min(b[i], other._d_hat[i])) for i in range(3)]
        self._pred = other._pred
        self._base = other._base

    def forget(self) -> None:
        """Drop the stored prediction: the next sample does not update the estimate (used
        after a sample whose command was not computed, so no stale residual is formed)."""
        self._pred = None
        self._base = None

    def record(self, f_now: Vec3, g: Vec3, u_applied: Vec3, x2_now: Vec3 | None = None) -> None:
        """Store f(k) + g·u(k), the model's prediction of x2(k+1) without disturbance, and x2(k) it started
        from (for :meth:`update`'s ``t_rate``)."""
        self._base = x2_now
        self._pred = (
            f_now[0] + g[0] * u_applied[0],
            f_now[1] + g[1] * u_applied[1],
            f_now[2] + g[2] * u_applied[2],
        )

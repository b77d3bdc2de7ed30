"""The baselines our controller is compared with, flown by the same service (`offboard run --law`) (pure).

* ``p`` — a classical proportional attitude loop: body-rate setpoint u = K_p ⊙ (r − Ξ), at the same rate,
  limits, engage and hand-back as ours (rates output). Its gain per axis comes from one stated rule on the
  identified rate loop (first order τ, gain K, delay d): the crossover that leaves a **60° phase margin**,
  i.e. the ω_c solving atan(ω_c τ) + ω_c d = 30°, and K_p = ω_c / K (the open loop K K_p e^{−sd}/(s(τs + 1))
  crosses 0 dB at ≈ K K_p for ω_c τ ≲ 0.6). That is the textbook first tuning of an outer P loop around an
  inner rate loop — what a user would fly before reaching for anything else.
* ``autopilot`` — the autopilot's own attitude controller: the reference angles (level, the heading held at
  engage) sent as the attitude setpoint (attitude output). Nothing of ours is in that loop.

docs/paper-decisions.md D18 says why these two.
"""

from __future__ import annotations

import math

from scipy import optimize

from offboard.control.errors import ParameterError
from offboard.control.model import Vec3
from offboard.control.params import InnerLoopConfig

__all__ = ["PHASE_MARGIN_DEG", "p_gain_for_loop", "p_gains"]

PHASE_MARGIN_DEG = 60.0


def p_gain_for_loop(tau_s: float, delay_s: float, gain: float = 1.0,
                    phase_margin_deg: float = PHASE_MARGIN_DEG) -> float:
    """K_p (1/s) of the P loop around a rate loop τ, K, delay d: the crossover with the phase margin asked."""
    if not (tau_s > 0 and delay_s >= 0 and gain > 0 and 0 < phase_margin_deg < 90):
        raise ParameterError(f"P gain: need tau > 0, delay >= 0, gain > 0, margin in (0, 90)°; got "
                             f"{tau_s!r}, {delay_s!r}, {gain!r}, {phase_margin_deg!r}")
    budget = math.radians(90.0 - phase_margin_deg)  # what the lag and the delay may take at crossover

    def lag(w: float) -> float:
        return math.atan(w * tau_s) + w * delay_s - budget

    hi = 1.0
    while lag(hi) < 0:
        hi *= 2.0
    omega = float(optimize.brentq(lag, 1e-9, hi, xtol=1e-9))
    return omega / gain


def p_gains(inner: InnerLoopConfig, gains: Vec3 = (1.0, 1.0, 1.0)) -> Vec3:
    """The P gain per axis for the rate loop ``inner`` describes (its τ and delays; the identified gains K)."""
    d = inner.delays_s
    k = [p_gain_for_loop(inner.tau_s[a], d[a], gains[a]) for a in range(3)]
    return (k[0], k[1], k[2])

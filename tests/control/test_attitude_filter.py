"""The complementary attitude filter (D14): transparent for clean signals, attenuates white angle noise
by the first-order filter's theoretical factor, wraps yaw, passes bad samples through, refuses bad setups."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.attitude_filter import AttitudeFilter
from offboard.control.errors import ParameterError


@settings(max_examples=40, deadline=None)
@given(
    amp=st.floats(0.05, 0.6),
    freq_hz=st.floats(0.1, 2.0),
    ts=st.sampled_from([0.001, 0.004, 0.01, 0.02]),
    tau=st.floats(0.05, 1.0),
)
def test_clean_signals_pass_unchanged_within_the_trapezoid_error_bound(
    amp: float, freq_hz: float, ts: float, tau: float
) -> None:
    """Angles A·sin(ωt) with exact rates: the error stays below the trapezoid rule's local error
    T³·max|jerk|/12, accumulated by the filter's DC gain 1/(1 − a) (a bound from the quadrature, not the code)."""
    f = AttitudeFilter(tau, ts)
    w = 2 * math.pi * freq_hz
    a = math.exp(-ts / tau)
    bound = ts**3 * amp * w**3 / 12 / (1 - a) * 1.05 + 1e-12
    worst = 0.0
    for k in range(int(3.0 / ts)):
        t = k * ts
        ang = (amp * math.sin(w * t), -amp * math.sin(w * t), 0.5 * amp * math.cos(w * t))
        rate = (amp * w * math.cos(w * t), -amp * w * math.cos(w * t), -0.5 * amp * w * math.sin(w * t))
        out = f.update(ang, rate)
        worst = max(worst, *(abs(o - x) for o, x in zip(out, ang, strict=True)))
    assert worst <= bound


@pytest.mark.parametrize(("ts", "tau"), [(0.01, 0.5), (0.004, 0.2), (0.02, 0.1)])
def test_white_angle_noise_is_attenuated_by_the_first_order_factor(ts: float, tau: float) -> None:
    """Still vehicle, exact (zero) rate, white angle noise σ: the output's σ is σ·√((1−a)/(1+a))."""
    rng = np.random.default_rng(3)
    sigma = math.radians(0.1)
    f = AttitudeFilter(tau, ts)
    noise = rng.normal(0.0, sigma, size=(40_000, 3))
    out = np.array([f.update(tuple(n), (0.0, 0.0, 0.0)) for n in noise])[2000:]
    a = math.exp(-ts / tau)
    expected = sigma * math.sqrt((1 - a) / (1 + a))
    assert out.std(axis=0) == pytest.approx([expected] * 3, rel=0.08)


def test_yaw_through_180_degrees_stays_wrapped_and_continuous() -> None:
    f = AttitudeFilter(0.5, 0.01)
    rate = (0.0, 0.0, 1.0)  # rad/s
    yaw0 = math.pi - 0.5
    for k in range(200):
        truth = (yaw0 + k * 0.01 + math.pi) % (2 * math.pi) - math.pi
        out = f.update((0.0, 0.0, truth), rate)
        assert -math.pi <= out[2] < math.pi
        assert abs((out[2] - truth + math.pi) % (2 * math.pi) - math.pi) < 1e-9


def test_a_bad_sample_passes_through_and_does_not_poison_the_state() -> None:
    f = AttitudeFilter(0.5, 0.01)
    f.update((0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    bad = f.update((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert math.isnan(bad[0])
    assert f.update((0.1, 0.0, 0.0), (0.0, 0.0, 0.0))[0] == pytest.approx(0.1)


def test_off_passes_the_measurement_and_reset_takes_the_next_one_as_it_is() -> None:
    off = AttitudeFilter(0.0, 0.01)
    assert not off.enabled
    assert off.update((0.3, 0.2, 0.1), (5.0, 5.0, 5.0)) == (0.3, 0.2, 0.1)
    on = AttitudeFilter(0.5, 0.01)
    on.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert on.update((0.2, 0.0, 0.0), (0.0, 0.0, 0.0))[0] < 0.01
    on.reset()
    assert on.update((0.2, 0.0, 0.0), (0.0, 0.0, 0.0))[0] == 0.2


@pytest.mark.parametrize(("tau", "ts"), [(-0.1, 0.01), (math.nan, 0.01), (math.inf, 0.01), (0.005, 0.01)])
def test_bad_time_constants_are_refused(tau: float, ts: float) -> None:
    with pytest.raises(ParameterError, match="attitude filter"):
        AttitudeFilter(tau, ts)

"""The complementary attitude filter (D14): transparent for clean signals, attenuates white angle noise
by the first-order filter's theoretical factor, wraps yaw, passes bad samples through, refuses bad setups."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import linalg

from offboard.control.attitude_filter import BIAS_TIME_FACTOR, AttitudeFilter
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


def _white_noise_gain(ts: float, tau: float) -> float:
    """σ_out/σ_in of the recursion the module states, for white angle noise and a zero rate: its stationary
    variance from the discrete Lyapunov equation (scipy), states (Ξ_f, b̂)."""
    k = 1.0 - math.exp(-ts / tau)
    kb = ts / (tau * BIAS_TIME_FACTOR * tau)
    a_mat = np.array([[1.0 - k, -(1.0 - k) * ts], [kb, 1.0 - kb * ts]])
    b_vec = np.array([[k], [-kb]])
    return math.sqrt(linalg.solve_discrete_lyapunov(a_mat, b_vec @ b_vec.T)[0, 0])


@pytest.mark.parametrize(("ts", "tau"), [(0.01, 0.5), (0.004, 0.2), (0.02, 0.1)])
def test_white_angle_noise_is_attenuated_as_the_recursion_predicts(ts: float, tau: float) -> None:
    """Still vehicle, exact (zero) rate, white angle noise σ: the output's σ is what the stated recursion's
    Lyapunov equation gives, and within 12 % of the first-order filter's σ·√((1−a)/(1+a)) (the bias loop's
    price)."""
    rng = np.random.default_rng(3)
    sigma = math.radians(0.1)
    f = AttitudeFilter(tau, ts)
    noise = rng.normal(0.0, sigma, size=(60_000, 3))
    out = np.array([f.update(tuple(n), (0.0, 0.0, 0.0)) for n in noise])[5000:]
    a = math.exp(-ts / tau)
    first_order = math.sqrt((1 - a) / (1 + a))
    gain = _white_noise_gain(ts, tau)
    assert 1.0 < gain / first_order < 1.12
    assert out.std(axis=0) == pytest.approx([sigma * gain] * 3, rel=0.06)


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


@pytest.mark.parametrize(("ts", "tau", "bias_deg_s"), [(0.01, 0.5, -0.015), (0.004, 0.2, 0.3), (0.01, 0.5, 0.5)])
def test_a_constant_rate_bias_is_learnt_and_leaves_no_offset(ts: float, tau: float, bias_deg_s: float) -> None:
    """A still vehicle whose reported rate carries a constant bias b (ArduCopter SITL's hover: about −0.015 °/s).
    A first-order complementary filter would sit τ_f·b off the estimate; this one learns b (within 1 % after six
    of its time constants, 8·τ_f) and then passes the estimate without offset; the law's rate is less b̂."""
    b = math.radians(bias_deg_s)
    truth = (0.02, -0.01, 1.0)
    f = AttitudeFilter(tau, ts)
    n = int(6 * 8 * tau / ts * 1.5)
    for _ in range(n):
        out = f.update(truth, (b, b, b))
    assert f.rate_bias == pytest.approx((b, b, b), rel=0.01)
    assert max(abs(o - x) for o, x in zip(out, truth, strict=True)) < 0.01 * tau * abs(b)
    assert f.unbiased((b, 0.0, -b)) == pytest.approx((0.0, -b, -2 * b), abs=0.01 * abs(b))


def test_the_bias_is_learnt_only_at_rest_bounded_and_survives_a_retune() -> None:
    f = AttitudeFilter(0.5, 0.01)
    for _ in range(20_000):  # 1 rad/s reported, the angle still: a manoeuvre's mismatch, not a bias
        f.update((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert f.rate_bias == (0.0, 0.0, 0.0)
    for _ in range(20_000):  # 0.03 rad/s of "bias" (1.7 deg/s, learnt): beyond the bound, clamped
        f.update((0.0, 0.0, 0.0), (0.03, 0.03, 0.03))
    assert f.rate_bias == (0.02, 0.02, 0.02)
    g = AttitudeFilter(0.3, 0.01)
    g.take_state(f)
    assert g.rate_bias == f.rate_bias
    f.reset()  # a re-engage: the angle is taken afresh, the sensor's bias is kept
    assert f.rate_bias == (0.02, 0.02, 0.02)
    assert AttitudeFilter(0.0, 0.01).unbiased((0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)


def test_without_bias_learning_it_is_the_first_order_filter_and_sits_tau_f_times_the_bias_off() -> None:
    """``learn_bias=False`` (the PX4 presets, ATT_BIAS_ON 0): b̂ stays 0, every sample is the first-order
    recursion of the module docstring written out here, and a constant bias b leaves the estimate τ_f·b off
    (the offset the learning removes); a retune into it drops a learnt bias, one out of it starts from none."""
    ts, tau, b = 0.01, 0.5, math.radians(0.5)
    a = math.exp(-ts / tau)
    f = AttitudeFilter(tau, ts, learn_bias=False)
    assert f.enabled and not f.learns_bias and AttitudeFilter(tau, ts).learns_bias
    rng = np.random.default_rng(7)
    prev_out, prev_rate = None, (0.0, 0.0, 0.0)
    for _ in range(5000):
        ang = tuple(float(x) for x in rng.normal(0.0, 0.002, 3))
        rate = (b, b, b)
        out = f.update(ang, rate)  # type: ignore[arg-type]
        if prev_out is not None:
            for i in range(3):
                pred = prev_out[i] + 0.5 * ts * (prev_rate[i] + rate[i])
                assert out[i] == pytest.approx(pred + (1 - a) * (ang[i] - pred), abs=1e-12)
        prev_out, prev_rate = out, rate
    assert f.rate_bias == (0.0, 0.0, 0.0)
    assert f.unbiased((0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)
    still = AttitudeFilter(tau, ts, learn_bias=False)
    for _ in range(5000):
        out = still.update((0.0, 0.0, 0.0), (b, b, b))
    assert out == pytest.approx((tau * b,) * 3, rel=0.02)  # the first-order filter's offset: τ_f·b
    learnt = AttitudeFilter(tau, ts)
    for _ in range(20_000):
        learnt.update((0.0, 0.0, 0.0), (b, b, b))
    assert learnt.rate_bias[0] == pytest.approx(b, rel=0.01)
    off = AttitudeFilter(tau, ts, learn_bias=False)
    off.take_state(learnt)
    assert off.rate_bias == (0.0, 0.0, 0.0)
    on = AttitudeFilter(tau, ts)
    on.take_state(off)
    assert on.rate_bias == (0.0, 0.0, 0.0)

"""The inner-loop fits recover what scipy.signal simulates: first order + delay, second order + delay,
from jittered, noisy logs; a poor fit is seen as poor on data it was not fitted to."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from offboard.control.identify import GRID_S, _second_order_zoh, fit_first_order, fit_second_order

FINE = 0.0005


def doublets(t: np.ndarray, amp: float) -> np.ndarray:
    """Doublets of 0.2-0.4 s separated by rests, like `offboard identify` sends."""
    u = np.zeros_like(t)
    for start, d in ((0.5, 0.3), (2.0, 0.2), (3.5, 0.4), (5.0, 0.25), (6.5, 0.35), (8.0, 0.3)):
        u[(t >= start) & (t < start + d)] = amp
        u[(t >= start + d) & (t < start + 2 * d)] = -amp
    return u


def simulate(sys: signal.lti, delay_s: float, duration_s: float, rng: np.random.Generator, noise: float,
             period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A vehicle answering our setpoints: samples near the period with jitter (PX4's 4 ms grid gives ±20 %);
    each setpoint is decided at a sample, held until the next, and reaches the loop ``delay_s`` later."""
    ts = [0.0]
    while ts[-1] < duration_s - 2 * period_s:
        ts.append(ts[-1] + period_s * rng.uniform(0.8, 1.2))
    ts_a = np.array(ts)
    u_samples = doublets(ts_a, 0.5)
    t = np.arange(0.0, duration_s, FINE)
    held = u_samples[np.clip(np.searchsorted(ts_a, t - delay_s, side="right") - 1, 0, len(ts_a) - 1)]
    held[t < delay_s] = 0.0
    _, y, _ = signal.lsim(sys, held, t)
    idx = np.minimum(np.round(ts_a / FINE).astype(int), len(t) - 1)
    return ts_a, u_samples, y[idx] + rng.normal(0.0, noise, len(idx))


@pytest.mark.long
@pytest.mark.offline  # 15 fits: ~25 s; the replays and the bridge's identify keep the fit in the quick group
@settings(max_examples=15, deadline=None)
@given(
    tau=st.floats(0.015, 0.15),
    gain=st.floats(0.7, 1.2),
    delay=st.sampled_from([0.0, 0.01, 0.02, 0.04]),
    seed=st.integers(0, 2**16),
)
def test_first_order_plus_delay_is_recovered(tau: float, gain: float, delay: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t, u, y = simulate(signal.lti([gain], [tau, 1.0]), delay, 10.0, rng, noise=0.003, period_s=0.01)
    fit = fit_first_order(t, u, y, split_s=5.0)
    assert fit.tau_s == pytest.approx(tau, rel=0.15, abs=0.004)
    assert fit.gain == pytest.approx(gain, rel=0.05)
    assert abs(fit.delay_s - delay) <= 0.004 + 0.05 * tau  # a slow loop hides a short delay
    assert fit.vaf_check > 0.97 and fit.acceptable(0.9)


@pytest.mark.long
@pytest.mark.offline
@pytest.mark.parametrize(("wn", "zeta", "delay"), [(11.0, 0.9, 0.0), (8.0, 0.6, 0.02), (15.0, 1.2, 0.01)])
def test_second_order_plus_delay_is_recovered(wn: float, zeta: float, delay: float) -> None:
    rng = np.random.default_rng(3)
    sys = signal.lti([wn * wn], [1.0, 2 * zeta * wn, wn * wn])
    t, u, y = simulate(sys, delay, 10.0, rng, noise=0.001, period_s=0.01)
    fit = fit_second_order(t, u, y, split_s=5.0)
    assert fit.omega_n_rad_s == pytest.approx(wn, rel=0.12)
    assert fit.zeta == pytest.approx(zeta, rel=0.15)
    assert fit.gain == pytest.approx(1.0, rel=0.05)
    assert fit.vaf_check > 0.97


def test_a_wrong_model_order_shows_on_the_check_data() -> None:
    """A lightly damped second-order loop fitted as first order: poor on the check segment, so refused."""
    rng = np.random.default_rng(5)
    t, u, y = simulate(signal.lti([100.0], [1.0, 2.0, 100.0]), 0.0, 10.0, rng, noise=0.001, period_s=0.01)
    fit = fit_first_order(t, u, y, split_s=5.0)
    assert not fit.acceptable(0.9), fit


def test_pure_noise_is_not_a_model() -> None:
    rng = np.random.default_rng(9)
    t = np.cumsum(np.full(1000, 0.01))
    u = doublets(t, 0.5)
    y = rng.normal(0.0, 0.1, len(t))
    fit = fit_first_order(t, u, y, split_s=5.0)
    assert not fit.acceptable(0.5)
    assert math.isfinite(fit.vaf_check)


@settings(max_examples=40, deadline=None)
@given(wn=st.floats(0.5, 200.0), zeta=st.floats(0.05, 5.0), k=st.floats(0.05, 20.0))
def test_the_second_order_zoh_is_scipys(wn: float, zeta: float, k: float) -> None:
    """The fit's written-out ZOH discretization (run thousands of times per fit) is scipy's cont2discrete."""
    num, den, _ = signal.cont2discrete(([k * wn * wn], [1.0, 2.0 * zeta * wn, wn * wn]), GRID_S, method="zoh")
    ours_num, ours_den = _second_order_zoh(wn, zeta, k)
    np.testing.assert_allclose(ours_den, den, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ours_num, np.ravel(num), rtol=1e-7, atol=1e-12 * k)

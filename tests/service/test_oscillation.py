"""The oscillation watch: PX4's recorded yaw limit cycle trips it; noise six sigma inside the band, a damped
step response and a slow drift do not (scipy's own second-order step response, not ours)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from offboard.service.oscillation import DEFAULT_BANDS_RAD, OscillationWatch
from tests.replay.recorded import frames

TS = 0.01


def feed(watch: OscillationWatch, errors: np.ndarray, axis: int = 2) -> tuple[float, object] | None:
    for k, e in enumerate(errors):
        err = [0.0, 0.0, 0.0]
        err[axis] = float(e)
        osc = watch.update(k * TS, (err[0], err[1], err[2]))
        if osc is not None:
            return k * TS, osc
    return None


def test_pxs_recorded_yaw_limit_cycle_trips_it_within_seconds() -> None:
    """tests/data/sitl/px4_engage_handback: the shipped design on PX4 SIH, yaw swinging ±17° at ~0.8 Hz."""
    att = [m for m in frames("px4_engage_handback") if m.get_type() == "ATTITUDE"]
    yaw = np.unwrap([m.yaw for m in att])
    t = np.array([m.time_boot_ms for m in att]) / 1000.0
    watch = OscillationWatch()
    hit = None
    for k in range(len(att)):
        osc = watch.update(float(t[k]), (0.0, 0.0, float(yaw[0] - yaw[k])))  # error from the heading held
        if osc is not None:
            hit = (t[k] - t[0], osc)
            break
    assert hit is not None
    after, osc = hit
    assert after < 10.0
    assert osc.axis == 2 and 0.5 < osc.frequency_hz < 1.2 and math.degrees(osc.amplitude_rad) > 10.0  # type: ignore[attr-defined]
    assert "sustained oscillation on yaw" in osc.describe()  # type: ignore[attr-defined]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 2))
def test_noise_inside_the_band_never_trips(seed: int, axis: int) -> None:
    rng = np.random.default_rng(seed)
    sigma = DEFAULT_BANDS_RAD[axis] / 6.0
    assert feed(OscillationWatch(), rng.normal(0.0, sigma, 6000), axis) is None  # 60 s


@pytest.mark.parametrize("freq", [0.5, 0.8, 1.5, 3.0])
def test_a_limit_cycle_twice_the_band_trips_and_its_frequency_is_read(freq: float) -> None:
    t = np.arange(0, 20, TS)
    rng = np.random.default_rng(1)
    e = 2.0 * DEFAULT_BANDS_RAD[0] * np.sin(2 * np.pi * freq * t) + rng.normal(0, DEFAULT_BANDS_RAD[0] / 6, t.size)
    hit = feed(OscillationWatch(), e, axis=0)
    assert hit is not None
    when, osc = hit
    assert when < 3.5 / freq + 0.5  # six swings: three periods
    assert osc.frequency_hz == pytest.approx(freq, rel=0.1)  # type: ignore[attr-defined]


@pytest.mark.parametrize("zeta", [0.3, 0.5, 0.8])
def test_a_step_that_rings_down_does_not(zeta: float) -> None:
    """A 20° yaw step through a second-order loop (ω_n 3 rad/s): the error rings a few times, then settles."""
    t = np.arange(0, 20, TS)
    _, y = signal.step(([9.0], [1.0, 2 * zeta * 3.0, 9.0]), T=t)
    assert feed(OscillationWatch(), math.radians(20.0) * (1.0 - y), axis=2) is None


def test_the_report_gives_rms_and_peak_per_axis_then_starts_again() -> None:
    w = OscillationWatch()
    for k in range(100):
        w.update(k * TS, (0.01, -0.02 if k % 2 else 0.02, 0.0))
    rms, peak = w.report()
    assert rms == pytest.approx((0.01, 0.02, 0.0)) and peak == pytest.approx((0.01, 0.02, 0.0))
    assert w.report() == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

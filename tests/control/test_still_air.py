"""identify's still-air verdict (offboard.control.still_air): the RMS it compares, and when an observer counts
as worse than none — against numpy, and on the figures the SITLs flew (docs/disturbance.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.control.still_air import (
    MODE_EXCESS,
    MODE_FLOOR_RAD,
    MODE_MIN_HZ,
    WORSE_FLOOR_RAD,
    WORSE_RATIO,
    Hold,
    StillAirTry,
    hold_of,
    mode_of,
    tilt_spectrum,
)

deg = math.radians


def _try(tilt: float, tilt_off: float, yaw: float = 0.01, yaw_off: float = 0.01) -> StillAirTry:
    return StillAirTry(-50.0, -0.4, Hold(deg(tilt), deg(yaw), 500), Hold(deg(tilt_off), deg(yaw_off), 500))


def test_the_hold_is_the_rms_numpy_gives() -> None:
    e = np.random.default_rng(3).normal(0.0, 1e-3, size=(700, 3))
    h = hold_of([tuple(r) for r in e])
    assert h.tilt_rms_rad == pytest.approx(math.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)), rel=1e-12)
    assert h.yaw_rms_rad == pytest.approx(float(np.sqrt(np.mean(e[:, 2] ** 2))), rel=1e-12)
    assert h.samples == 700
    with pytest.raises(ValueError, match="no samples"):
        hold_of([])


@pytest.mark.parametrize(
    ("tilt", "off", "worse"),
    [
        (0.0255, 0.0035, True),  # ArduCopter, NDO -80 behind its 20 Hz gyro filter: the 16 Hz oscillation
        (0.40, 0.021, True),  # PX4 SIH, NDO -36: a limit cycle
        (0.0037, 0.0034, False),  # ArduCopter's preset (NDO -50): the observer's own noise, kept
        (0.0256, 0.0204, False),  # PX4's preset: 1.25x, within the runs' spread, kept
        (0.0060, 0.0010, False),  # 6x, but by 0.005 deg: the estimator's resolution, kept
    ],
)
def test_the_verdict_on_what_the_sitls_flew(tilt: float, off: float, worse: bool) -> None:
    t = _try(tilt, off)
    assert t.tilt_worse is worse and not t.yaw_worse
    assert t.record()["verdict"] == ("tilt observer worse than none" if worse else "kept")


@given(st.floats(1e-6, 0.1), st.floats(1e-6, 0.1), st.floats(1.0, 100.0))
def test_worse_is_both_the_ratio_and_the_floor_and_grows_with_the_error(with_ndo: float, without: float,
                                                                         k: float) -> None:
    t = StillAirTry(-1.0, -1.0, Hold(0.0, with_ndo, 1), Hold(0.0, without, 1))
    assert t.yaw_worse == (with_ndo > WORSE_RATIO * without and with_ndo - without > WORSE_FLOOR_RAD)
    if t.yaw_worse:  # more error with the observer never makes it better
        assert StillAirTry(-1.0, -1.0, Hold(0.0, with_ndo * k, 1), Hold(0.0, without, 1)).yaw_worse


def _still(rate_hz: float, seconds: float, tone_deg: float = 0.0, tone_hz: float = 17.0,
           seed: int = 5) -> list[tuple[float, float, float]]:
    """A still-air window: white attitude noise of 0.001° per axis, plus a tone on roll and pitch."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(rate_hz * seconds)) / rate_hz
    tone = math.radians(tone_deg) * np.sin(2 * math.pi * tone_hz * t)
    e = rng.normal(0.0, math.radians(0.001), size=(len(t), 3))
    e[:, 0] += tone
    e[:, 1] += 0.7 * tone
    return [tuple(r) for r in e]


def test_the_spectrum_adds_up_to_the_tilts_variance() -> None:
    errs = _still(250.0, 5.0, tone_deg=0.003)
    f, p = tilt_spectrum(errs, 250.0)
    e = np.asarray(errs)
    assert f[-1] == pytest.approx(125.0) and len(f) == len(p)
    assert float(p.sum()) == pytest.approx(float(e[:, 0].var() + e[:, 1].var()), rel=0.05)


def test_a_mode_the_observer_excites_is_found_at_its_frequency_and_noise_is_not() -> None:
    quiet = _still(250.0, 5.0, seed=1)
    m = mode_of(_still(250.0, 5.0, tone_deg=0.003, tone_hz=17.6), quiet, 250.0)
    assert m is not None and m.excited
    assert m.freq_hz == pytest.approx(17.6, abs=0.3) and m.share > 0.5 and m.excess > MODE_EXCESS
    noise = mode_of(_still(250.0, 5.0, seed=2), quiet, 250.0)
    assert noise is not None and not noise.excited  # the same noise with and without: no excess
    low = mode_of(_still(250.0, 5.0, tone_deg=0.003, tone_hz=2.0), quiet, 250.0)
    assert low is not None and low.freq_hz >= MODE_MIN_HZ and not low.excited  # the wander below 4 Hz is not looked at
    tiny = mode_of(_still(250.0, 5.0, tone_deg=0.0004, tone_hz=17.6), [(0.0, 0.0, 0.0)] * 1250, 250.0)
    assert tiny is not None and tiny.excess == math.inf and not tiny.excited  # below the floor: resolution
    assert tiny.band_rms_rad < MODE_FLOOR_RAD
    assert mode_of(quiet[:40], quiet, 250.0) is None and mode_of(quiet, quiet, 8.0) is None
    rec = StillAirTry(-22.0, -0.1, hold_of(quiet), hold_of(quiet), m).record()
    assert rec["mode_hz"] == pytest.approx(m.freq_hz, abs=0.01) and rec["mode_share"] > 0.5

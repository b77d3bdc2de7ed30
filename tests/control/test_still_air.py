"""identify's still-air verdict (offboard.control.still_air): the RMS it compares, and when an observer counts
as worse than none — against numpy, and on the figures the SITLs flew (docs/disturbance.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.control.still_air import WORSE_FLOOR_RAD, WORSE_RATIO, Hold, StillAirTry, hold_of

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

"""Where the notch on d̂ goes (D21, amended 2026-12-25): three still-air holds flown on ArduCopter SITL at 250 Hz
(master 90700977c553, `INS_GYRO_FILTER` 20), `rates_ardupilot_250hz` with the observer comparing the rate (D22)
and its notch at 18 Hz (the preset until then), at 21 Hz (since), and the same design without the observer; the
last 30 s of each 60 s hold of `bench_disturbance.py --conditions still --hold-s 60`, all three in one session
(08:36–08:52 UTC).

From the recordings alone (the autopilot's ATTITUDE as the service received it; the mode found the way identify's
still-air check finds it, :func:`offboard.control.still_air.mode_of`):
* without the observer ArduCopter's loop holds its mode at 21.8–23.5 Hz (22.2 Hz in this window);
* with the observer behind the 18 Hz notch the mode sits lower, at 20–21.5 Hz (20.7), and higher: over ±1 Hz of
  it the tilt's power is more than 5× the no-observer hold's there (18×), and the hold's tilt RMS more than 4 %
  over the no-observer hold's (6.6 %);
* behind the 21 Hz notch it sits at 21.3–22.8 Hz (21.7), under 3× the no-observer power there (1.9×), and the
  hold's tilt RMS is within 3 % of the no-observer hold's (2.6 % under it).
"""

from __future__ import annotations

import math

import pytest

from offboard.control.still_air import hold_of, mode_of, tilt_spectrum
from tests.replay.recorded import frames

Errors = list[tuple[float, float, float]]

RATE_HZ = 250.0
HOLDS = {18.0: "ap_still_notch18", 21.0: "ap_still_notch21", 0.0: "ap_still_no_ndo"}


def _errors(name: str) -> Errors:
    """The hold's attitude errors as the still-air check takes them (level − angle; yaw unused here)."""
    rows = [(-m.roll, -m.pitch, 0.0) for m in frames(name)
            if m.get_type() == "ATTITUDE" and m.get_srcComponent() == 1]
    assert len(rows) > 0.9 * 30.0 * RATE_HZ, (name, len(rows))  # 30 s at 250 Hz, nearly every sample
    return rows


def _tilt_rms(e: Errors) -> float:
    return hold_of(e).tilt_rms_rad  # the still-air check's own figure


def _band(e: Errors, lo: float, hi: float) -> float:
    f, p = tilt_spectrum(e, RATE_HZ)
    return float(p[(f >= lo) & (f <= hi)].sum())


@pytest.fixture(scope="module")
def holds() -> dict[float, Errors]:
    return {notch: _errors(name) for notch, name in HOLDS.items()}


def test_without_the_observer_the_loops_mode_is_near_22_hz(holds: dict[float, Errors]) -> None:
    mode = mode_of(holds[0.0], holds[0.0], RATE_HZ)  # the largest peak above 4 Hz, as the check finds it
    assert mode is not None and 21.8 <= mode.freq_hz <= 23.5, mode


def test_the_18_hz_notch_moves_the_mode_down_and_up_and_costs_still_air(holds: dict[float, Errors]) -> None:
    mode = mode_of(holds[18.0], holds[0.0], RATE_HZ)
    assert mode is not None and 20.0 <= mode.freq_hz <= 21.5, mode
    near = (mode.freq_hz - 1.0, mode.freq_hz + 1.0)
    assert _band(holds[18.0], *near) > 5.0 * _band(holds[0.0], *near)
    assert _tilt_rms(holds[18.0]) > 1.04 * _tilt_rms(holds[0.0]), (_tilt_rms(holds[18.0]), _tilt_rms(holds[0.0]))


def test_the_21_hz_notch_leaves_the_mode_near_the_loops_and_still_air_as_without(holds: dict[float, Errors]) -> None:
    mode = mode_of(holds[21.0], holds[0.0], RATE_HZ)
    assert mode is not None and 21.3 <= mode.freq_hz <= 22.8, mode
    near = (mode.freq_hz - 1.0, mode.freq_hz + 1.0)
    assert _band(holds[21.0], *near) < 3.0 * _band(holds[0.0], *near)
    ratio = _tilt_rms(holds[21.0]) / _tilt_rms(holds[0.0])
    assert ratio < 1.03, ratio
    assert math.degrees(_tilt_rms(holds[21.0])) < 0.0025

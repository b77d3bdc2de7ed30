"""The weak motor at 250 Hz on ArduCopter SITL (2026-12-24, `INS_GYRO_FILTER` 20, its default; D20), two flights
of `benchmarks/bench_disturbance.py`'s weak-motor condition (8 s level, then `SIM_ENGINE_MUL` 0.85 on motor 1
for 20 s), ATTITUDE only (the autopilot's, as our service received it):

* ``ap_motor_250hz_ndo27``: the roll/pitch design identify chose at 250 Hz without a bound, −16 rad/s with NDO
  −27.2. Pitch grows into a limit cycle at the gyro filter's mode (16.8 Hz, ~0.04°), although that design held
  still air and identify's still-air check;
* ``ap_motor_250hz_ndo16``: the design identify wrote on the shipped base with its bound (`[identify]
  ndo_ratio_max = 1.0`): −16 rad/s with NDO −16. No limit cycle.

From the recording alone, independently of our code: the RMS and the spectrum of pitch after the fault.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.replay.recorded import frames

GRID_S = 0.004  # 250 Hz


def _pitch_after_fault(name: str) -> np.ndarray:
    """Pitch (deg) from 5 s after the fault to 2 s before it is cleared, on a 250 Hz grid, detrended."""
    rows = [(m.time_boot_ms / 1000.0, np.degrees(m.pitch)) for m in frames(name) if m.get_type() == "ATTITUDE"]
    t, pitch = np.array(rows).T
    t0 = t[0]  # the service's start: 8 s of level hold after "in control" (~2 s), then the fault
    keep = (t - t0 > 15.0) & (t - t0 < 28.0)
    grid = np.arange(t[keep][0], t[keep][-1], GRID_S)
    y = np.interp(grid, t[keep], pitch[keep])
    return y - np.polyval(np.polyfit(grid, y, 1), grid)


def _peak_hz(y: np.ndarray) -> float:
    power = np.abs(np.fft.rfft(y * np.hanning(len(y)))) ** 2
    freq = np.fft.rfftfreq(len(y), GRID_S)
    band = freq > 2.0
    return float(freq[band][np.argmax(power[band])])


def test_the_observer_identify_chose_unbounded_limit_cycles_under_the_weak_motor() -> None:
    y = _pitch_after_fault("ap_motor_250hz_ndo27")
    assert float(np.std(y)) > 0.02  # 0.043 deg in the flight: 20x the bounded design's
    assert 15.0 < _peak_hz(y) < 19.0  # 16.8 Hz: the 20 Hz gyro low-pass's mode (D19, D20)


def test_the_bounded_observer_does_not() -> None:
    y = _pitch_after_fault("ap_motor_250hz_ndo16")
    assert float(np.std(y)) < 0.005  # 0.002 deg in the flight
    assert float(np.std(_pitch_after_fault("ap_motor_250hz_ndo27"))) > 8 * float(np.std(y))


@pytest.mark.parametrize("name", ["ap_motor_250hz_ndo27", "ap_motor_250hz_ndo16"])
def test_both_flights_were_flown_at_250_hz(name: str) -> None:
    t = np.array([m.time_boot_ms for m in frames(name) if m.get_type() == "ATTITUDE"]) / 1000.0
    assert len(t) / (t[-1] - t[0]) == pytest.approx(250.0, rel=0.02)

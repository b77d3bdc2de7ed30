"""The gyro low-pass a design was identified with (offboard.service.gyro_filter): `run` warns when the vehicle's
differs. The warning's rule here; the bridge, which has no gyro filter, records and warns nothing
(test_identify.py); the real autopilots' parameters are read in the sitl group (tests/sitl/cases.py)."""

from __future__ import annotations

from offboard.control.params import load_param_set
from offboard.service.gyro_filter import GYRO_LOWPASS_PARAM, lowpass_mismatch


def test_a_different_filter_is_named_with_both_cutoffs_and_the_remedy() -> None:
    msg = lowpass_mismatch(20.0, 40.0, "ardupilot")
    assert msg is not None
    assert "INS_GYRO_FILTER is 40 Hz" in msg and "identified with 20 Hz" in msg and "offboard identify" in msg
    assert "IMU_GYRO_CUTOFF is 30 Hz" in (lowpass_mismatch(40, 30.0, "px4") or "")


def test_the_same_filter_or_an_unknown_one_says_nothing() -> None:
    assert lowpass_mismatch(20.0, 20.3, "ardupilot") is None  # within 0.5 Hz: a float's round trip
    assert lowpass_mismatch(20.0, None, "ardupilot") is None  # the vehicle does not say (the bridge)
    assert lowpass_mismatch(None, 40.0, "px4") is None  # the file does not say (identified before 2026-12-22)
    assert lowpass_mismatch("20", 40.0, "px4") is None and lowpass_mismatch(True, 40.0, "px4") is None


def test_the_sitl_presets_record_the_filter_their_sitl_has() -> None:
    """As read from each SITL (PX4 SIH: IMU_GYRO_CUTOFF 40 Hz; ArduCopter: INS_GYRO_FILTER 20 Hz, its default)."""
    assert set(GYRO_LOWPASS_PARAM) == {"px4", "ardupilot"}
    for name, hz in (("rates_px4", 40.0), ("attitude_px4", 40.0), ("rates_ardupilot", 20.0),
                     ("rates_ardupilot_250hz", 20.0), ("attitude_ardupilot", 20.0)):
        assert load_param_set(name).identification["gyro_lowpass_hz"] == hz

"""The bridge's gyro low-pass (SIM_GYRO_LPF_HZ): scipy's Butterworth filter, step by step, and in the plant's
reported rates over MAVLink (a real autopilot's rate loop and ATTITUDE read the filtered gyro)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from pymavlink import mavutil
from scipy import signal

from sim_bridge.gyro_lowpass import GyroLowPass

from .conftest import Bridge, command, gcs, recv

M = mavutil.mavlink


def test_the_recursion_is_scipys_butterworth_from_rest() -> None:
    x = np.concatenate([np.full(20, 0.4), np.random.default_rng(5).normal(size=800)])
    f = GyroLowPass(20.0, 0.001)
    got = np.array([f.step((v, -2.0 * v, 0.0))[:2] for v in x])
    b, a = signal.butter(2, 20.0, fs=1000.0)
    ref, _ = signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])
    assert np.max(np.abs(got[:, 0] - ref)) < 1e-12 and np.max(np.abs(got[:, 1] + 2.0 * ref)) < 1e-12
    with pytest.raises(ValueError, match="must be in"):
        GyroLowPass(600.0, 0.001)


def test_the_reported_rates_lag_behind_a_rate_step(start_bridge: Callable[..., Bridge]) -> None:
    """A roll-rate step through offboard rates: with a 10 Hz gyro filter the rate ATTITUDE reports reaches half the
    step later than without (the filter is in the rate loop and in the report)."""
    lag = {}
    for hz in (0.0, 10.0):
        m = gcs(start_bridge("--flavour", "px4", "--lockstep").port)
        m.param_set_send("SIM_GYRO_LPF_HZ", hz)
        assert recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_GYRO_LPF_HZ") is not None
        assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        for _ in range(20):
            m.mav.set_attitude_target_send(0, 1, 1, 0b10000000, (1, 0, 0, 0), 0, 0, 0, 0.5)
            recv(m, "ATTITUDE", 2.0)
        assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0  # OFFBOARD
        t_half = None
        for k in range(300):
            m.mav.set_attitude_target_send(k, 1, 1, 0b10000000, (1, 0, 0, 0), 0.5, 0, 0, 0.5)  # 0.5 rad/s roll
            att = recv(m, "ATTITUDE", 2.0)
            assert att is not None
            if t_half is None and att.rollspeed > 0.25:
                t_half = k
        assert t_half is not None, hz
        lag[hz] = t_half
    assert lag[10.0] > lag[0.0] + 5, lag  # samples of SIM_LOCKSTEP_DT


def _set(m: object, name: str, value: float) -> float:
    m.param_set_send(name, value)  # type: ignore[attr-defined]
    pv = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == name)
    assert pv is not None
    return float(pv.param_value)


def test_a_cutoff_beyond_the_plant_steps_band_is_refused(start_bridge: Callable[..., Bridge]) -> None:
    m = gcs(start_bridge("--flavour", "px4").port)
    assert _set(m, "SIM_GYRO_LPF_HZ", 100.0) == 100.0  # at the 1 ms plant step: taken
    assert _set(m, "SIM_INNER_HZ", 50.0) == 50.0
    assert _set(m, "SIM_TS", 0.005) == pytest.approx(0.001)  # a step that puts 100 Hz past its band: refused
    assert _set(m, "SIM_GYRO_LPF_HZ", 20.0) == 20.0
    assert _set(m, "SIM_TS", 0.02) == pytest.approx(0.02)  # 50 Hz step, 20 Hz filter: inside
    assert _set(m, "SIM_GYRO_LPF_HZ", 40.0) == 20.0  # past that step's Nyquist: refused, the value kept

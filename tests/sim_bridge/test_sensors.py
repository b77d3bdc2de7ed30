"""The estimator the bridge imitates: seeded noise and latency on what ATTITUDE reports."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from .conftest import Bridge, command, gcs, recv, set_param, set_px4_int_param

M = mavutil.mavlink


def samples(m: Any, n: int, moments: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[Any]:
    out = []
    while m.recv_match(blocking=False) is not None:  # drop what is queued, then ask the plant's time
        pass
    now = recv(m, "ATTITUDE", 2.0)  # the plant's time now: only newer ATTITUDEs answer our setpoints
    assert now is not None
    last = now.time_boot_ms
    for _ in range(n):
        m.mav.set_actuator_control_target_send(0, 0, 1, 1, (*moments, 0.5, 0, 0, 0, 0))
        a = recv(m, "ATTITUDE", 2.0, lambda a, last=last: a.time_boot_ms > last)
        assert a is not None
        last = a.time_boot_ms
        out.append(a)
    return out


def noisy_run(start_bridge: Callable[..., Bridge], seed: int) -> list[Any]:
    m = gcs(start_bridge("--flavour", "px4", "--lockstep").port)
    set_param(m, "SIM_NOISE_ATT", 0.5)
    set_param(m, "SIM_NOISE_RATE", 2.0)
    set_px4_int_param(m, "SIM_SEED", seed)
    return samples(m, 1500)


def test_noise_has_the_asked_spread_and_is_reproducible(start_bridge: Callable[..., Bridge]) -> None:
    a = noisy_run(start_bridge, 7)
    roll = [math.degrees(x.roll) for x in a]
    gyro = [math.degrees(x.rollspeed) for x in a]
    assert abs(statistics.fmean(roll)) < 0.05 and 0.45 < statistics.stdev(roll) < 0.55  # disarmed: truth is 0
    assert 1.8 < statistics.stdev(gyro) < 2.2
    b = noisy_run(start_bridge, 7)
    c = noisy_run(start_bridge, 8)
    assert [x.roll for x in a] == [x.roll for x in b]  # same seed, same sensor
    assert [x.roll for x in a] != [x.roll for x in c]


def test_latency_delays_the_report_by_whole_steps(start_bridge: Callable[..., Bridge]) -> None:
    def response(delay_s: float) -> list[float]:
        m = gcs(start_bridge("--flavour", "px4", "--lockstep").port)
        set_param(m, "SIM_DELAY_S", delay_s)
        assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        samples(m, 10)
        assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
        return [x.roll for x in samples(m, 60, (0.5, 0.0, 0.0))]

    now, late = response(0.0), response(0.02)  # 20 plant steps of 1 ms
    assert late[:20] == [0.0] * 20 and now[0] > 0.0
    assert late[20:60] == now[:40]

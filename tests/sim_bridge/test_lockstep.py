"""Lockstep over real sockets: one control sample per command, and the same commands give the same flight."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from .conftest import Bridge, command, gcs, recv, set_px4_int_param

M = mavutil.mavlink


def fly(b: Bridge, samples: int = 300) -> list[tuple[int, float, float, float, float, float, float]]:
    """Arm, enter OFFBOARD on actuator setpoints, fly a fixed moment sequence under the paper's disturbance."""
    m = gcs(b.port)
    set_px4_int_param(m, "SIM_DIST_TYPE", 2)  # paper schedule: 0 / 10 / eq. (30)
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    # the plant's time now (a lockstep plant repeats its state every 0.2 s): answers are only what is newer,
    # so a repeat that crosses our first setpoint is not mistaken for its answer
    while m.recv_match(blocking=False) is not None:  # drop what is queued, then ask the plant's time
        pass
    now = recv(m, "ATTITUDE", 2.0)
    assert now is not None
    last = now.time_boot_ms
    out = []

    def send(k: int, moments: tuple[float, float, float]) -> None:
        nonlocal last
        m.mav.set_actuator_control_target_send(0, 0, 1, 1, (*moments, 0.5, 0, 0, 0, 0))
        att: Any = recv(m, "ATTITUDE", 3.0, lambda a: a.time_boot_ms > last)
        assert att is not None, f"no ATTITUDE answered setpoint {k}"
        last = att.time_boot_ms
        out.append((att.time_boot_ms, att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed, att.yawspeed))

    for k in range(10):
        send(k, (0.0, 0.0, 0.0))
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    for k in range(samples):
        s = 0.8 * math.sin(0.02 * k)
        send(k, (s, -0.5 * s, 0.1 * math.cos(0.03 * k)))
    return out


def test_same_commands_same_flight(start_bridge: Callable[..., Bridge]) -> None:
    a = fly(start_bridge("--flavour", "px4", "--lockstep"))
    b = fly(start_bridge("--flavour", "px4", "--lockstep"))
    assert a == b  # bit-for-bit: no wall-clock input reaches the plant
    # one control sample (SIM_LOCKSTEP_DT = 1 ms) per command, no more, no less
    t = [row[0] for row in a]
    assert all(t2 - t1 == 1 for t1, t2 in itertools.pairwise(t)), t
    # and the plant really flew: the commanded roll moment moved it
    assert max(abs(row[1]) for row in a) > math.radians(0.5)


def test_explicit_step_and_lockstep_dt(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot", "--lockstep")
    m = gcs(b.port)
    m.param_set_send("SIM_LOCKSTEP_DT", 0.004)
    assert recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_LOCKSTEP_DT") is not None
    a0 = recv(m, "ATTITUDE", 2.0)  # idle: the current state is repeated so a controller can start
    assert a0 is not None
    assert command(m, M.MAV_CMD_USER_1, 250) == 0  # 250 samples of 4 ms
    a1 = recv(m, "ATTITUDE", 2.0, lambda a: a.time_boot_ms > a0.time_boot_ms)
    assert a1 is not None and a1.time_boot_ms - a0.time_boot_ms == 1000


def test_explicit_step_is_refused_in_real_time(start_bridge: Callable[..., Bridge]) -> None:
    m = gcs(start_bridge("--flavour", "px4").port)
    assert command(m, M.MAV_CMD_USER_1, 10) == M.MAV_RESULT_DENIED


def test_a_resent_setpoint_is_answered_not_applied_with_lockstep_ack(start_bridge: Callable[..., Bridge]) -> None:
    """SIM_LOCKSTEP_ACK = 1: a setpoint stamped with a state the plant has left is a re-send (a late
    original crossed the plant's repeat): the plant answers it and does not step again."""
    m = gcs(start_bridge("--flavour", "px4", "--lockstep").port)
    set_px4_int_param(m, "SIM_LOCKSTEP_ACK", 1)
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    while m.recv_match(blocking=False) is not None:
        pass
    a0: Any = recv(m, "ATTITUDE", 2.0)
    assert a0 is not None

    def send(stamp_ms: int, newer_than: int | None, wait_s: float = 2.0) -> Any:
        m.mav.set_actuator_control_target_send(stamp_ms * 1000, 0, 1, 1, (0.2, 0.0, 0.0, 0.5, 0, 0, 0, 0))
        return recv(m, "ATTITUDE", wait_s, lambda a: newer_than is None or a.time_boot_ms > newer_than)

    a1 = send(a0.time_boot_ms, a0.time_boot_ms)  # answers the state it was computed from: applied
    assert a1 is not None and a1.time_boot_ms - a0.time_boot_ms == 1
    again = send(a0.time_boot_ms, None)  # the same setpoint once more: answered with the state it made
    assert again is not None and again.time_boot_ms == a1.time_boot_ms
    assert recv(m, "ATTITUDE", 0.5, lambda a: a.time_boot_ms > a1.time_boot_ms) is None  # and not stepped
    a2 = send(a1.time_boot_ms, a1.time_boot_ms)  # the next sample's setpoint steps again
    assert a2 is not None and a2.time_boot_ms - a1.time_boot_ms == 1
    # without it (the default) every setpoint steps, whatever its stamp (clients that stamp 0 keep working)
    set_px4_int_param(m, "SIM_LOCKSTEP_ACK", 0)
    a3 = send(a0.time_boot_ms, a2.time_boot_ms)
    assert a3 is not None and a3.time_boot_ms - a2.time_boot_ms == 1

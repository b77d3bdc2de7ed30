"""The plant's physics as a client sees it: live disturbance switching and the flavours' thrust semantics."""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from .conftest import Bridge, command, gcs, recv, set_param

M = mavutil.mavlink
LEVEL = (1.0, 0.0, 0.0, 0.0)


def step_actuators(m: Any, n: int, thrust: float = 0.5) -> Any:
    att = None
    for _ in range(n):
        m.mav.set_actuator_control_target_send(0, 0, 1, 1, (0, 0, 0, thrust, 0, 0, 0, 0))
        att = recv(m, "ATTITUDE", 2.0)
    return att


def set_ap_int(m: Any, name: str, value: int) -> None:
    m.mav.param_set_send(1, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_INT32)  # ArduPilot: C cast
    pv = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == name)
    assert pv is not None and pv.param_value == float(value)


def test_disturbance_switched_on_in_flight_moves_only_its_axes(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot", "--lockstep")
    m = gcs(b.port)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 4) == 0  # GUIDED
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    calm = step_actuators(m, 200)
    assert abs(calm.roll) < 1e-9 and abs(calm.pitch) < 1e-9  # zero moments, no disturbance: it stays level
    set_ap_int(m, "SIM_DIST_AXES", 1)  # roll only
    set_param(m, "SIM_DIST_AMP", 2.0)  # N·m
    set_ap_int(m, "SIM_DIST_TYPE", 1)  # constant, switched on now
    att = step_actuators(m, 200)  # 0.2 s open loop: roll ≈ ½ (d / I_x) t²
    expect = 0.5 * (2.0 / 1.25) * 0.2**2
    assert att.roll > 0 and abs(att.roll - expect) / expect < 0.15, (att.roll, expect)
    assert abs(att.pitch) < 1e-6 and abs(att.yaw) < 1e-6
    set_ap_int(m, "SIM_DIST_TYPE", 0)
    r0 = step_actuators(m, 1).rollspeed
    r1 = step_actuators(m, 100).rollspeed
    assert abs(r1 - r0) < 0.02 * abs(r0) + 1e-3  # off again: the rate stops growing (only drag acts)


def _climb(m: Any, thrust: float, samples: int) -> float:
    """Fly level attitude targets with ``thrust``; return the final climb rate (up positive), m/s."""
    pos = None
    for _ in range(samples):
        m.mav.set_attitude_target_send(0, 1, 1, 7, LEVEL, 0, 0, 0, thrust)
        pos = recv(m, "LOCAL_POSITION_NED", 2.0) or pos
    assert pos is not None
    return -float(pos.vz)


def test_ardupilot_thrust_is_climb_rate_unless_guid_options_bit3(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot", "--lockstep")
    m = gcs(b.port)
    assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1000) == 0
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 20) == 0  # GUIDED_NOGPS
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert abs(_climb(m, 0.5, 1500)) < 0.05  # 0.5 = hold altitude
    assert _climb(m, 1.0, 3000) > 2.0  # full stick climbs (towards the 2.5 m/s limit)
    set_ap_int(m, "GUID_OPTIONS", 8)  # thrust is thrust
    hover = 0.37  # MOT_THST_HOVER
    v0 = _climb(m, hover, 200)
    v1 = _climb(m, hover, 1000)
    assert abs(v1 - v0) < 0.05  # hover thrust: no acceleration
    v2 = _climb(m, 0.5, 1000)
    assert v2 - v1 > 0.5  # above hover thrust it accelerates up


def test_px4_thrust_is_normalized_thrust(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", "--lockstep")
    m = gcs(b.port)
    assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1000) == 0
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    _climb(m, 0.5, 20)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    _climb(m, 0.6, 1500)  # off the ground (it stops a sinking vehicle), climbing ~3 m/s
    v0 = _climb(m, 0.5, 10)  # MPC_THR_HOVER = 0.5
    v1 = _climb(m, 0.5, 1000)
    assert abs(v1 - v0) < 0.05
    assert _climb(m, 0.3, 1000) < v1 - 0.5  # below hover: it sinks


def test_real_time_overrun_is_reported_and_the_clock_resynchronizes(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4")
    m = gcs(b.port)
    a0 = recv(m, "ATTITUDE", 2.0)
    os.kill(b.proc.pid, signal.SIGSTOP)  # a stalled host: 1.5 s the plant cannot simulate
    try:
        time.sleep(1.5)
    finally:
        os.kill(b.proc.pid, signal.SIGCONT)
    st = recv(m, "STATUSTEXT", 3.0, lambda s: "overrun" in s.text)
    assert st is not None and "steps dropped" in st.text
    dropped = int(st.text.split(",")[1].split()[0])
    assert 1000 <= dropped <= 1500, st.text  # 1.5 s behind, up to 250 steps caught up, the rest dropped
    time.sleep(0.5)
    while m.recv_match(blocking=False) is not None:
        pass
    a1 = recv(m, "ATTITUDE", 2.0)
    # simulated time is behind the wall clock by what was dropped, and runs at pace again
    a2 = None
    t1 = time.monotonic()
    time.sleep(1.0)
    while m.recv_match(blocking=False) is not None:
        pass
    a2 = recv(m, "ATTITUDE", 2.0)
    rate = (a2.time_boot_ms - a1.time_boot_ms) / 1000 / (time.monotonic() - t1)
    assert 0.85 < rate < 1.15, rate
    assert a1.time_boot_ms > a0.time_boot_ms
    assert math.isfinite(a2.roll)

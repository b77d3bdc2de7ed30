"""Offboard-loss failsafe: fires within the timeout after the stream stops, and not before."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink import mavutil

from .conftest import Bridge, command, gcs, recv, set_param, set_px4_int_param

M = mavutil.mavlink


def drain(m: Any) -> list[Any]:
    out = []
    while (msg := m.recv_match(blocking=False)) is not None:
        out.append(msg)
    return out


def test_px4_failsafe_real_time(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4")
    m = gcs(b.port)
    set_param(m, "COM_OF_LOSS_T", 0.5)
    set_px4_int_param(m, "COM_OBL_RC_ACT", 5)  # Hold
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    for _ in range(20):
        m.mav.set_attitude_target_send(0, 1, 1, 0, (1, 0, 0, 0), 0, 0, 0, 0.5)
        time.sleep(0.02)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    # streaming at 20 Hz for 2 s: no failsafe, still OFFBOARD
    seen: list[Any] = []
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        m.mav.set_attitude_target_send(0, 1, 1, 0, (1, 0, 0, 0), 0, 0, 0, 0.5)
        t_last = time.monotonic()
        time.sleep(0.05)
        seen += drain(m)
    assert not [s for s in seen if s.get_type() == "STATUSTEXT" and "Failsafe" in s.text]
    hbs = [h for h in seen if h.get_type() == "HEARTBEAT" and h.get_srcComponent() == 1]
    assert hbs and all(mavutil.mode_string_v10(h) == "OFFBOARD" for h in hbs)
    # stop: the failsafe fires after COM_OF_LOSS_T, not before, and says so
    st = recv(m, "STATUSTEXT", 3.0, lambda s: "Failsafe activated" in s.text)
    delay = time.monotonic() - t_last  # from the last setpoint sent
    assert st is not None
    assert 0.48 <= delay <= 0.5 + 0.3, delay
    age = float(re.search(r"\(([\d.]+) s\)", st.text).group(1))  # type: ignore[union-attr]
    assert 0.5 <= age <= 0.52  # in simulated time the check is exact to a plant step
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert mavutil.mode_string_v10(hb) == "LOITER"  # COM_OBL_RC_ACT = 5: Hold
    assert hb.system_status == M.MAV_STATE_CRITICAL
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def lockstep_step(m: Any, samples: int) -> None:
    assert command(m, M.MAV_CMD_USER_1, samples) == 0


def test_px4_failsafe_in_lockstep_is_exact(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", "--lockstep")
    m = gcs(b.port)
    set_px4_int_param(m, "COM_OBL_RC_ACT", 4)  # Land
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    for _ in range(50):
        m.mav.set_attitude_target_send(0, 1, 1, 0, (1, 0, 0, 0), 0, 0, 0, 0.5)
        assert recv(m, "ATTITUDE", 2.0) is not None  # each setpoint is answered by one step
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    drain(m)
    lockstep_step(m, 990)  # 0.991 s of simulated silence < COM_OF_LOSS_T = 1 s
    time.sleep(0.3)
    assert not [s for s in drain(m) if s.get_type() == "STATUSTEXT" and "Failsafe" in s.text]
    lockstep_step(m, 20)
    st = recv(m, "STATUSTEXT", 2.0, lambda s: "Failsafe activated" in s.text)
    assert st is not None and "(1.00 s)" in st.text
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert mavutil.mode_string_v10(hb) == "LAND"


def test_throttle_ignored_setpoints_are_not_proof_of_life_on_px4(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", "--lockstep")
    m = gcs(b.port)
    for _ in range(10):
        m.mav.set_attitude_target_send(0, 1, 1, 64, (1, 0, 0, 0), 0, 0, 0, 0.0)
        recv(m, "ATTITUDE", 2.0)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_ardupilot_levels_after_guid_timeout(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot", "--lockstep")
    m = gcs(b.port)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 4) == 0  # GUIDED
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    # roll 10 deg target
    qr = (math.cos(math.radians(5)), math.sin(math.radians(5)), 0.0, 0.0)
    for _ in range(500):
        m.mav.set_attitude_target_send(0, 1, 1, 7, qr, 0, 0, 0, 0.5)
        att = recv(m, "ATTITUDE", 2.0)
    assert att is not None and att.roll > 0.05
    drain(m)
    lockstep_step(m, 2900)  # GUID_TIMEOUT = 3 s
    time.sleep(0.3)
    assert not [s for s in drain(m) if s.get_type() == "STATUSTEXT" and "timeout" in s.text]
    lockstep_step(m, 200)
    assert recv(m, "STATUSTEXT", 2.0, lambda s: "timeout, levelling" in s.text) is not None
    lockstep_step(m, 3000)
    att = recv(m, "ATTITUDE", 2.0)
    assert abs(att.roll) < 0.01  # levelled
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert mavutil.mode_string_v10(hb) == "GUIDED"  # ArduPilot stays in Guided


@pytest.mark.parametrize(("nav_rcl_act", "mode"), [(None, "RTL"), (1, "LOITER"), (3, "LAND")])
def test_px4_default_loss_action_without_rc_takes_the_rc_loss_action(
    start_bridge: Callable[..., Bridge], nav_rcl_act: int | None, mode: str
) -> None:
    """PX4's default COM_OBL_RC_ACT = 0 (Position) is a stick mode; without RC PX4 takes NAV_RCL_ACT's action
    instead (failsafe.cpp). Real PX4 SITL with every default (NAV_RCL_ACT = 2) left OFFBOARD for AUTO.RTL
    1.05 s after the last setpoint (notes.md §2); an earlier bridge stayed in OFFBOARD, which was wrong."""
    b = start_bridge("--flavour", "px4", "--lockstep")
    m = gcs(b.port)
    if nav_rcl_act is not None:
        set_px4_int_param(m, "NAV_RCL_ACT", nav_rcl_act)
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    for _ in range(50):
        m.mav.set_attitude_target_send(0, 1, 1, 0, (1, 0, 0, 0), 0, 0, 0, 0.5)
        assert recv(m, "ATTITUDE", 2.0) is not None
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    drain(m)
    lockstep_step(m, 900)  # 0.9 s of silence: not yet
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert mavutil.mode_string_v10(hb) == "OFFBOARD"
    lockstep_step(m, 300)
    st = recv(m, "STATUSTEXT", 2.0, lambda s: "Failsafe activated" in s.text)
    assert st is not None
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1 and mavutil.mode_string_v10(h) != "OFFBOARD")
    assert hb is not None and mavutil.mode_string_v10(hb) == mode

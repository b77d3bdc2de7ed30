"""pymavlink's mavutil sees a PX4- or ArduPilot-like autopilot: modes, armed state, commands, streams."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink import mavutil

from .conftest import Bridge, command, gcs, recv

M = mavutil.mavlink


def heartbeat_state(m: Any) -> tuple[str, bool]:
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert hb is not None
    return mavutil.mode_string_v10(hb), bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def wait_mode(m: Any, name: str, timeout: float = 4.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if heartbeat_state(m)[0] == name:
            return True
    return False


def stream_setpoints(m: Any, n: int, type_mask: int = 0, q: tuple[float, ...] = (1, 0, 0, 0),
                     thrust: float = 0.5, period: float = 0.02) -> None:
    for _ in range(n):
        m.mav.set_attitude_target_send(0, 1, 1, type_mask, q, 0.0, 0.0, 0.0, thrust)
        time.sleep(period)


def test_px4_heartbeat_modes_and_arming(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4")
    m = gcs(b.port)
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert heartbeat_state(m) == ("POSCTL", False)
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert heartbeat_state(m)[1] is True
    assert m.motors_armed()
    # OFFBOARD is refused until setpoints stream, as PX4 does
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED
    stream_setpoints(m, 10)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert hb.custom_mode == 0x00060000
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == "OFFBOARD"
    assert hb.system_status == M.MAV_STATE_ACTIVE
    # the level-hold fallback mode, by SET_MODE with PX4's custom_mode encoding
    m.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2 << 16)
    assert wait_mode(m, "ALTCTL")
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    assert heartbeat_state(m)[1] is False


def test_ardupilot_heartbeat_modes_and_streams(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot")
    m = gcs(b.port)
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert heartbeat_state(m) == ("STABILIZE", False)
    # like ArduPilot SITL: no ATTITUDE until asked
    assert recv(m, "ATTITUDE", 1.5) is None
    m.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 20, 1)
    assert recv(m, "ATTITUDE", 2.0) is not None
    for mode_number, name in ((20, "GUIDED_NOGPS"), (4, "GUIDED"), (2, "ALT_HOLD")):
        assert command(m, M.MAV_CMD_DO_SET_MODE, 1, mode_number) == M.MAV_RESULT_ACCEPTED
        assert wait_mode(m, name)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 99) == M.MAV_RESULT_DENIED  # no such mode
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert heartbeat_state(m) == ("ALT_HOLD", True)


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_every_command_is_acknowledged(start_bridge: Callable[..., Bridge], flavour: str) -> None:
    b = start_bridge("--flavour", flavour)
    m = gcs(b.port)
    assert command(m, M.MAV_CMD_DO_SET_SERVO) == M.MAV_RESULT_UNSUPPORTED
    # ArduPilot's GUIDED take-off is emulated (refused here: disarmed, not in GUIDED); PX4's is not
    want = M.MAV_RESULT_DENIED if flavour == "ardupilot" else M.MAV_RESULT_UNSUPPORTED
    assert command(m, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == want
    assert command(m, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    av = recv(m, "AUTOPILOT_VERSION")
    bytewise = bool(av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
    assert bytewise == (flavour == "px4")
    assert command(m, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert recv(m, "HOME_POSITION") is not None
    # SET_MESSAGE_INTERVAL is acknowledged and obeyed (ATTITUDE_QUATERNION at 200 Hz)
    assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 5000) == 0
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < 1.0:
        if recv(m, "ATTITUDE_QUATERNION", 0.5) is not None:
            n += 1
    assert 150 <= n <= 250
    assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 5000) == M.MAV_RESULT_DENIED
    # TIMESYNC is answered
    m.mav.timesync_send(0, 123456789)
    ts = recv(m, "TIMESYNC", 2.0, lambda t: t.ts1 == 123456789)
    assert ts is not None and ts.tc1 > 0


def test_arming_is_refused_when_tilted(start_bridge: Callable[..., Bridge], tmp_path: Any) -> None:
    b = start_bridge("--flavour", "px4")
    m = gcs(b.port)
    m.param_set_send("SIM_INIT_ROLL", 60.0)
    assert recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_INIT_ROLL").param_value == 60.0
    m.param_set_send("SIM_RESET", 1.0)
    att = recv(m, "ATTITUDE", 3.0, lambda a: a.roll > 1.0)
    assert att is not None and math.degrees(att.roll) == pytest.approx(60.0)
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_DENIED
    st = recv(m, "STATUSTEXT", 2.0, lambda s: "Arming denied" in s.text)
    assert st is not None and "tilt" in st.text
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == M.MAV_RESULT_ACCEPTED  # forced


def test_setpoint_type_masks_follow_the_flavour(start_bridge: Callable[..., Bridge]) -> None:
    ap = start_bridge("--flavour", "ardupilot")
    m = gcs(ap.port)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 20) == M.MAV_RESULT_ACCEPTED
    m.mav.set_attitude_target_send(0, 1, 1, 64, (1, 0, 0, 0), 0, 0, 0, 0.5)  # throttle ignored: dropped
    assert recv(m, "STATUSTEXT", 2.0, lambda s: "type_mask 64" in s.text) is not None
    m.mav.set_attitude_target_send(0, 1, 1, 1, (1, 0, 0, 0), 0, 0, 0, 0.5)  # partial rate mask: dropped
    assert recv(m, "STATUSTEXT", 2.0, lambda s: "type_mask 1 " in s.text) is not None
    m.mav.set_attitude_target_send(0, 1, 1, 7, (0.9, 0.1, 0, 0), 0, 0, 0, 0.5)  # non-unit quaternion
    assert recv(m, "STATUSTEXT", 2.0, lambda s: "quaternion" in s.text) is not None
    px = start_bridge("--flavour", "px4")
    p = gcs(px.port)
    p.mav.set_attitude_target_send(0, 1, 1, 128 | 1, (1, 0, 0, 0), 0, 0, 0, 0.5)  # rates without roll
    assert recv(p, "STATUSTEXT", 2.0, lambda s: "type_mask 129" in s.text) is not None

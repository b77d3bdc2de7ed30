"""sim-bridge reports the world as real autopilots do: NED/FRD, checked against scipy's Rotation and
against the direction the vehicle actually moves (LOCAL_POSITION_NED)."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import numpy as np
import pytest
from pymavlink import mavutil
from scipy.spatial.transform import Rotation

from .conftest import Bridge, command, gcs, recv, set_param

M = mavutil.mavlink


def _q(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """MAVLink (w, x, y, z), NED → FRD, made by scipy — not by our own frames module."""
    x, y, z, w = Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True).as_quat()
    return [w, x, y, z]


@pytest.mark.parametrize("init", [(10.0, -20.0, 30.0), (-5.0, 15.0, 170.0), (0.0, 0.0, -120.0)])
def test_attitude_and_quaternion_agree_with_scipy(start_bridge: Callable[..., Bridge], init: tuple[float, ...]) -> None:
    b = start_bridge("--flavour", "px4", "--lockstep")
    m = gcs(b.port)
    for name, value in zip(("SIM_INIT_ROLL", "SIM_INIT_PITCH", "SIM_INIT_YAW"), init, strict=True):
        set_param(m, name, value)
    m.mav.param_set_send(1, 1, b"SIM_RESET", struct.unpack("<f", struct.pack("<i", 1))[0], M.MAV_PARAM_TYPE_INT32)
    recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_RESET")
    m.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 31, 1e5, 0, 0, 0, 0, 0)
    assert command(m, M.MAV_CMD_USER_1, 1) == 0
    att = recv(m, "ATTITUDE", 2.0, lambda a: abs(math.degrees(a.yaw) - init[2]) < 1.0)
    qm = recv(m, "ATTITUDE_QUATERNION", 2.0)
    assert att is not None and qm is not None
    assert [math.degrees(x) for x in (att.roll, att.pitch, att.yaw)] == pytest.approx(list(init), abs=1e-3)
    yaw, pitch, roll = Rotation.from_quat([qm.q2, qm.q3, qm.q4, qm.q1]).as_euler("ZYX", degrees=True)
    assert [roll, pitch, yaw] == pytest.approx(list(init), abs=1e-3)
    assert all(-math.pi <= x <= math.pi for x in (att.roll, att.pitch, att.yaw))


@pytest.mark.parametrize(
    "setpoint",
    [(0.0, 8.0, 0.0), (8.0, 0.0, 0.0), (0.0, 8.0, 90.0), (-8.0, 0.0, 45.0)],
    ids=["pitch-up-north", "roll-right-north", "pitch-up-east", "roll-left-northeast"],
)
def test_the_vehicle_moves_where_its_thrust_points(
    start_bridge: Callable[..., Bridge], setpoint: tuple[float, ...]
) -> None:
    """Thrust is along body −z (FRD); rotated to NED by the reported attitude it must point where the
    vehicle accelerates. Pitch up facing north must move it south."""
    b = start_bridge("--flavour", "px4", "--lockstep")
    m = gcs(b.port)
    set_param(m, "SIM_LOCKSTEP_DT", 0.01)
    q = _q(*setpoint)
    for _ in range(20):
        m.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, 0.6)  # climbs: off the ground
        recv(m, "ATTITUDE", 2.0)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    for _ in range(200):  # 2 s of simulated time
        m.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, 0.6)  # climbs: off the ground
        att = recv(m, "ATTITUDE", 2.0)
    assert att is not None
    assert [math.degrees(att.roll), math.degrees(att.pitch)] == pytest.approx(list(setpoint[:2]), abs=0.5)
    assert math.remainder(math.degrees(att.yaw) - setpoint[2], 360.0) == pytest.approx(0.0, abs=1.0)
    m.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 32, 0, 0, 0, 0, 0, 0)
    lp = recv(m, "LOCAL_POSITION_NED", 2.0)
    assert lp is not None
    r = Rotation.from_euler("ZYX", [att.yaw, att.pitch, att.roll])  # FRD → NED
    thrust_ned = r.apply([0.0, 0.0, -1.0])
    v_h = np.array([lp.vx, lp.vy])
    assert np.linalg.norm(v_h) > 0.3
    direction = thrust_ned[:2] / np.linalg.norm(thrust_ned[:2])
    assert float(v_h @ direction) / np.linalg.norm(v_h) > 0.99  # same direction
    if setpoint == (0.0, 8.0, 0.0):
        assert lp.vx < -0.3  # south

"""Messages the emulated autopilot sends, built from its state (no I/O here).

Frames: everything goes out in NED/FRD, as real autopilots report it. The plant's position is
(x, y, z) with z up (eq. 4); LOCAL_POSITION_NED reports north = x, east = −y, down = −z (a
right-handed z-up frame with x north has y west). Its Euler angles and rates are the paper's;
ATTITUDE reports (φ, −θ, −ψ), wrapped to ±π, and FRD body rates (p, −q, −r)
(:func:`offboard.link.frames.ned_from_paper`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from offboard.control.kinematics import body_rates_from_euler_rates
from offboard.control.model import Vec3
from offboard.link.frames import (
    euler_from_quat,
    ned_from_paper,
    q_ned_frd_from_paper_euler,
    quat_from_euler,
    wrap_euler,
)
from offboard.link.mavlink import MAVLinkMessage, mavlink
from sim_bridge.autopilot import Autopilot

__all__ = ["BUILDERS", "STREAMABLE", "autopilot_version", "heartbeat", "statustext"]

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)


def _ms(t_s: float) -> int:
    """time_boot_ms; rounded, since the plant clock is a float sum of steps (0.003 may be 0.00299…)."""
    return round(t_s * 1000.0) & 0xFFFFFFFF


def heartbeat(ap: Autopilot) -> MAVLinkMessage:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        ap.flavour.autopilot,
        ap.flavour.base_mode(ap.mode, ap.armed),
        ap.mode.custom_mode,
        ap.system_status,
        3,
    )


def sys_status(ap: Autopilot) -> MAVLinkMessage:
    return mavlink.MAVLink_sys_status_message(_SENSORS, _SENSORS, _SENSORS, 100, 16800, -1, 100, 0, 0, 0, 0, 0, 0)


def _finite(x: float) -> float:
    return x if math.isfinite(x) else 0.0


def _measured_ned(ap: Autopilot) -> tuple[Vec3, Vec3]:
    e, body = ap.measured()
    return wrap_euler(ned_from_paper(e)), ned_from_paper(body)


def time_boot_ms(ap: Autopilot) -> int:
    """The plant's time as ATTITUDE reports it."""
    return _ms(ap.plant.t_s)


def attitude(ap: Autopilot) -> MAVLinkMessage:
    e, (p, q, r) = _measured_ned(ap)
    return mavlink.MAVLink_attitude_message(_ms(ap.plant.t_s), e[0], e[1], e[2], p, q, r)


def attitude_quaternion(ap: Autopilot) -> MAVLinkMessage:
    e, (p, q, r) = _measured_ned(ap)
    w, x, y, z = quat_from_euler(*e)
    return mavlink.MAVLink_attitude_quaternion_message(_ms(ap.plant.t_s), w, x, y, z, p, q, r, (0.0, 0.0, 0.0, 0.0))


def hil_state_quaternion(ap: Autopilot) -> MAVLinkMessage:
    """The plant's *true* attitude and body rates, no sensor noise or delay: what PX4 SITL streams as
    HIL_STATE_QUATERNION from its simulator's ground truth (PX4 SIH: vehicle_attitude_groundtruth)."""
    e = ap.euler
    body = ned_from_paper(body_rates_from_euler_rates(e, ap.euler_rate))
    s = ap.plant.state
    return mavlink.MAVLink_hil_state_quaternion_message(
        round(ap.plant.t_s * 1e6), quat_from_euler(*wrap_euler(ned_from_paper(e))), body[0], body[1], body[2],
        473977420, 85455940, round(1000 * (488.0 + s[2])), round(100 * s[3]), round(-100 * s[4]), round(-100 * s[5]),
        0, 0, 0, 0, 0,
    )


def attitude_target(ap: Autopilot) -> MAVLinkMessage:
    rates = ned_from_paper(ap.rate_sp)
    return mavlink.MAVLink_attitude_target_message(
        _ms(ap.plant.t_s),
        0,
        q_ned_frd_from_paper_euler(euler_from_quat(ap.att_sp)),
        _finite(rates[0]),
        _finite(rates[1]),
        _finite(rates[2]),
        max(0.0, min(1.0, ap.thrust_sp)),
    )


def local_position_ned(ap: Autopilot) -> MAVLinkMessage:
    s = ap.plant.state
    return mavlink.MAVLink_local_position_ned_message(_ms(ap.plant.t_s), s[0], -s[1], -s[2], s[3], -s[4], -s[5])


def home_position(ap: Autopilot) -> MAVLinkMessage:
    return mavlink.MAVLink_home_position_message(
        473977420, 85455940, 488000, 0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, int(ap.plant.t_s * 1e6)
    )


def extended_sys_state(ap: Autopilot) -> MAVLinkMessage:
    landed = mavlink.MAV_LANDED_STATE_IN_AIR if ap.armed and not ap.landed else mavlink.MAV_LANDED_STATE_ON_GROUND
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)


def autopilot_version(ap: Autopilot) -> MAVLinkMessage:
    caps = (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    )
    if ap.flavour.name == "px4":
        caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # 1.15.0 official
    else:
        caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255  # 4.5.0 official
    return mavlink.MAVLink_autopilot_version_message(
        caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0001, 0x5349_4D00_0000_0001, [0] * 18
    )


def statustext(severity: int, text: str) -> MAVLinkMessage:
    return mavlink.MAVLink_statustext_message(severity, text[:50].encode("ascii", errors="replace"), 0, 0)


BUILDERS: dict[int, Callable[[Autopilot], MAVLinkMessage]] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: hil_state_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
# Messages a client may stream with SET_MESSAGE_INTERVAL (AUTOPILOT_VERSION only on request).
STREAMABLE = frozenset(BUILDERS) - {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION}

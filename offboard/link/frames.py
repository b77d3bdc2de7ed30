"""Frame conversions, in one place. MAVLink conventions (common.xml):

* quaternions are (w, x, y, z) and rotate local NED into body FRD (``q_ned_frd``);
* Euler angles are ZYX (yaw ψ, then pitch θ, then roll φ), as ATTITUDE (#30) reports them;
* body rates (p, q, r) are about body FRD, rad/s.

The paper (and the bundled plant, sim_bridge) writes eqs. (2)–(7) in a z-up world (x north,
y west) with a body frame x forward, y left, z up. Its Euler angles (φ, θ, ψ) are NED/FRD's
(φ, −θ, −ψ): positive θ accelerates the paper's vehicle north, while a positive NED pitch (nose
up) moves a vehicle south. Body rates, Euler rates, angular accelerations and moments flip
the same way: :func:`ned_from_paper` converts any per-axis (roll, pitch, yaw) triple, both ways.
"""

from __future__ import annotations

import math

from offboard.control.model import Vec3

__all__ = [
    "Quat",
    "euler_from_quat",
    "ned_from_paper",
    "paper_euler_from_q_ned_frd",
    "q_ned_frd_from_paper_euler",
    "quat_from_euler",
    "quat_is_unit",
    "quat_mul",
    "quat_normalized",
    "wrap_euler",
]

Quat = tuple[float, float, float, float]


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX Euler angles → unit quaternion (w, x, y, z)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quat) -> Vec3:
    """Unit quaternion (w, x, y, z) → ZYX Euler angles (roll, pitch, yaw), rad."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    pitch = math.copysign(math.pi / 2, s) if abs(s) >= 1 else math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_is_unit(q: Quat, tol: float = 1e-3) -> bool:
    return all(math.isfinite(c) for c in q) and abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= tol


def quat_normalized(q: Quat) -> Quat:
    n = math.sqrt(sum(c * c for c in q))
    if not (math.isfinite(n) and n > 1e-9):
        raise ValueError(f"cannot normalize quaternion {q!r}")
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def ned_from_paper(v: Vec3) -> Vec3:
    """A per-axis (roll, pitch, yaw) triple between the paper's z-up frames and NED/FRD (its own inverse)."""
    return (v[0], -v[1], -v[2])


def wrap_euler(e: Vec3) -> Vec3:
    """Angles wrapped to [−π, π] (ATTITUDE reports them so)."""
    tau = 2.0 * math.pi
    return (math.remainder(e[0], tau), math.remainder(e[1], tau), math.remainder(e[2], tau))


def q_ned_frd_from_paper_euler(euler_paper_rad: Vec3) -> Quat:
    """The MAVLink quaternion (w, x, y, z), NED → FRD, of the paper's Euler angles."""
    return quat_from_euler(*ned_from_paper(euler_paper_rad))


def paper_euler_from_q_ned_frd(q: Quat) -> Vec3:
    """The paper's Euler angles of a MAVLink quaternion (w, x, y, z), NED → FRD."""
    return ned_from_paper(euler_from_quat(q))

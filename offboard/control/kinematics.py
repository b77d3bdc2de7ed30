"""Attitude kinematics: eq. (1) between Euler-angle rates and body rates, and angle wrapping.

Euler angles are ZYX (yaw ψ, pitch θ, roll φ), as MAVLink's ATTITUDE message reports them.
Body rates (p, q, r) are about the body axes.
"""

from __future__ import annotations

import math

from offboard.control.model import Vec3

__all__ = ["body_rates_from_euler_rates", "euler_rates_from_body_rates", "wrap_pi"]


def body_rates_from_euler_rates(euler_rad: Vec3, euler_rate_rad_s: Vec3) -> Vec3:
    """Eq. (1): [p q r]ᵀ = T(φ, θ)·[φ̇ θ̇ ψ̇]ᵀ."""
    phi, theta, _ = euler_rad
    dphi, dtheta, dpsi = euler_rate_rad_s
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (
        dphi - sth * dpsi,
        cphi * dtheta + sphi * cth * dpsi,
        -sphi * dtheta + cphi * cth * dpsi,
    )


def euler_rates_from_body_rates(euler_rad: Vec3, body_rate_rad_s: Vec3) -> Vec3:
    """Inverse of eq. (1); singular at θ = ±π/2 (the paper restricts θ to (−π/2, π/2))."""
    phi, theta, _ = euler_rad
    p, q, r = body_rate_rad_s
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth = math.cos(theta)
    if abs(cth) < 1e-9:
        raise ValueError("Euler rates are undefined at pitch = ±90° (gimbal lock)")
    tth = math.tan(theta)
    return (
        p + (sphi * q + cphi * r) * tth,
        cphi * q - sphi * r,
        (sphi * q + cphi * r) / cth,
    )


def wrap_pi(angle_rad: float) -> float:
    """Angle in [−π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi

"""Attitude kinematics: eq. (1) between Euler-angle rates and body rates, and angle wrapping.

Euler angles are ZYX (yaw ψ, pitch θ, roll φ), as MAVLink's ATTITUDE message reports them.
Body rates (p, q, r) are about the body axes.
"""

from __future__ import annotations

import math

from offboard.control.model import Vec3

__all__ = [
    "body_rate_coupling",
    "body_rates_from_euler_rates",
    "euler_accel_from_body_accel",
    "euler_rates_from_body_rates",
    "largest_angle_rad",
    "wrap_pi",
]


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


def body_rate_coupling(euler: Vec3, euler_rate: Vec3) -> Vec3:
    """Ṫ(φ, θ)·Ξ̇: the part of ω̇ = T Ξ̈ + Ṫ Ξ̇ that the Euler rates alone produce (eq. 1 differentiated)."""
    phi, theta, _ = euler
    dphi, dtheta, dpsi = euler_rate
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (
        -cth * dtheta * dpsi,
        -sphi * dphi * dtheta + (cphi * cth * dphi - sphi * sth * dtheta) * dpsi,
        -cphi * dphi * dtheta + (-sphi * cth * dphi - cphi * sth * dtheta) * dpsi,
    )


def euler_accel_from_body_accel(euler_rad: Vec3, euler_rate_rad_s: Vec3, body_accel: Vec3) -> Vec3:
    """Ξ̈ = T⁻¹(ω̇ − Ṫ Ξ̇): the Euler-angle acceleration that gives the body acceleration ω̇ (eq. 1, d/dt)."""
    c = body_rate_coupling(euler_rad, euler_rate_rad_s)
    return euler_rates_from_body_rates(euler_rad, (body_accel[0] - c[0], body_accel[1] - c[1], body_accel[2] - c[2]))


def largest_angle_rad(euler_rad: Vec3) -> float:
    """max(|φ|, |θ|, |ψ| wrapped to ±π): how far the attitude is from level, for divergence checks."""
    return max(abs(euler_rad[0]), abs(euler_rad[1]), abs(math.remainder(euler_rad[2], 2.0 * math.pi)))


def wrap_pi(angle_rad: float) -> float:
    """Angle in [−π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi

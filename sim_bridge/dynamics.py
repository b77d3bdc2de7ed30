"""The nonlinear quadrotor of Sec. II: eqs. (2)–(7), rotor model and mixing, integrated with RK4.

State (12 floats): position x, y, z (m, z up as in eq. 4), velocity, Euler angles φ, θ, ψ (rad)
and Euler-angle rates (rad/s). Eqs. (5)–(7) are written in Euler rates and are integrated as
written (errata fixed, docs/paper-decisions.md E1–E4).

Inputs per control sample (zero-order hold): u1 (collective thrust, N), u2, u3 (N) and u4
(N·m). Each moment channel is saturated at ``u_limit`` (the paper's 24 N); rotor forces
follow from the mixing F → u of Sec. II, and the rotor speeds Ω_j = sqrt(F_j/b) give the
residual rotor speed Ω_r = −Ω1 + Ω2 − Ω3 + Ω4 of the gyroscopic term (E3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.control.model import Vec3
from offboard.control.vehicle import VehicleParams
from sim_bridge.disturbance import DisturbanceUnit, Profile, to_angular_acceleration, zero_profile

__all__ = ["PlantState", "QuadrotorPlant", "rotor_forces", "rotor_speeds"]

_INF3: Vec3 = (math.inf, math.inf, math.inf)


def rotor_forces(u1: float, u2: float, u3: float, u4: float, d_over_b: float) -> tuple[float, float, float, float]:
    """Invert the mixing of Sec. II: u1 = ΣF, u2 = F4 − F2, u3 = F3 − F1, u4 = (d/b)(F2 + F4 − F1 − F3).

    (Sec. II prints u2 = F4 − F3; with u3 = F3 − F1 that would not be invertible. E3.)
    """
    s24 = 0.5 * (u1 + u4 / d_over_b)
    s13 = 0.5 * (u1 - u4 / d_over_b)
    return (0.5 * (s13 - u3), 0.5 * (s24 - u2), 0.5 * (s13 + u3), 0.5 * (s24 + u2))


def rotor_speeds(forces: tuple[float, float, float, float], b: float) -> tuple[float, float, float, float]:
    """Ω_j = sqrt(F_j/b); a rotor cannot push (F_j < 0 is taken as 0 for its speed)."""
    f1, f2, f3, f4 = forces
    return (
        math.sqrt(max(f1, 0.0) / b),
        math.sqrt(max(f2, 0.0) / b),
        math.sqrt(max(f3, 0.0) / b),
        math.sqrt(max(f4, 0.0) / b),
    )


@dataclass(frozen=True, slots=True)
class PlantState:
    """A snapshot of the plant for measurement and logging."""

    t_s: float
    position_m: Vec3
    velocity_m_s: Vec3
    euler_rad: Vec3
    euler_rate_rad_s: Vec3
    omega_r_rad_s: float


class QuadrotorPlant:
    """Continuous dynamics with a fixed-step RK4 between control samples (ZOH on the input)."""

    def __init__(
        self,
        vehicle: VehicleParams,
        *,
        u_limit: Vec3 = _INF3,
        disturbance: Profile = zero_profile,
        disturbance_unit: DisturbanceUnit = "torque",
        euler0_rad: Vec3 = (0.0, 0.0, 0.0),
        euler_rate0_rad_s: Vec3 = (0.0, 0.0, 0.0),
    ) -> None:
        self.vehicle = vehicle
        self.u_limit = u_limit
        self.disturbance = disturbance
        self.disturbance_unit: DisturbanceUnit = disturbance_unit
        self._dist_gain = to_angular_acceleration(disturbance_unit, vehicle)
        v = vehicle
        ix, iy, iz = v.inertia_kg_m2
        self._c = (
            (iy - iz) / ix,
            (iz - ix) / iy,
            (ix - iy) / iz,
            v.jr_kg_m2 / ix,
            v.jr_kg_m2 / iy,
            v.l_m / ix,
            v.l_m / iy,
            1.0 / iz,
            v.k_rot[0] * v.l_m / ix,
            v.k_rot[1] * v.l_m / iy,
            v.k_rot[2] / iz,
        )
        self.t_s = 0.0
        self.state = [0.0] * 6 + list(euler0_rad) + list(euler_rate0_rad_s)
        self.omega_r_rad_s = 0.0
        self.u_applied: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def set_disturbance(self, profile: Profile, unit: DisturbanceUnit | None = None) -> None:
        """Switch the disturbance while running (takes effect at the next integration step)."""
        if unit is not None:
            self._dist_gain = to_angular_acceleration(unit, self.vehicle)
            self.disturbance_unit = unit
        self.disturbance = profile

    def disturbance_accel(self, t_s: float) -> Vec3:
        """The true disturbance at t as angular acceleration (rad/s²), per axis."""
        d = self.disturbance(t_s)
        k = self._dist_gain
        return (d[0] * k[0], d[1] * k[1], d[2] * k[2])

    def snapshot(self) -> PlantState:
        s = self.state
        return PlantState(
            self.t_s,
            (s[0], s[1], s[2]),
            (s[3], s[4], s[5]),
            (s[6], s[7], s[8]),
            (s[9], s[10], s[11]),
            self.omega_r_rad_s,
        )

    def saturate(self, u: Vec3) -> tuple[Vec3, tuple[bool, bool, bool]]:
        lim = self.u_limit
        out = [0.0, 0.0, 0.0]
        sat = [False, False, False]
        for a in range(3):
            x = u[a]
            if math.isnan(x):  # the actuator does nothing
                x = 0.0
                sat[a] = True
            if x > lim[a]:
                x, sat[a] = lim[a], True
            elif x < -lim[a]:
                x, sat[a] = -lim[a], True
            out[a] = x
        return (out[0], out[1], out[2]), (sat[0], sat[1], sat[2])

    def advance(self, dt_s: float, u1: float, u_moment: Vec3, substeps: int = 4) -> None:
        """Integrate over one control sample of length ``dt_s`` with u held constant."""
        (u2, u3, u4), _ = self.saturate(u_moment)
        if not math.isfinite(u1) or u1 < 0.0:
            u1 = 0.0
        v = self.vehicle
        om = rotor_speeds(rotor_forces(u1, u2, u3, u4, v.d_drag / v.b_lift), v.b_lift)
        omega_r = -om[0] + om[1] - om[2] + om[3]
        self.omega_r_rad_s = omega_r
        self.u_applied = (u1, u2, u3, u4)
        h = dt_s / substeps
        s = self.state
        t = self.t_s
        deriv = self._deriv
        for _ in range(substeps):
            k1 = deriv(t, s, u1, u2, u3, u4, omega_r)
            s2 = [a + 0.5 * h * b for a, b in zip(s, k1, strict=True)]
            k2 = deriv(t + 0.5 * h, s2, u1, u2, u3, u4, omega_r)
            s3 = [a + 0.5 * h * b for a, b in zip(s, k2, strict=True)]
            k3 = deriv(t + 0.5 * h, s3, u1, u2, u3, u4, omega_r)
            s4 = [a + h * b for a, b in zip(s, k3, strict=True)]
            k4 = deriv(t + h, s4, u1, u2, u3, u4, omega_r)
            s = [
                a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
            ]
            t += h
        self.state = s
        self.t_s = self.t_s + dt_s

    def _deriv(
        self, t: float, s: list[float], u1: float, u2: float, u3: float, u4: float, omega_r: float
    ) -> tuple[float, ...]:
        """Eqs. (2)–(7) with errata E1, E2 fixed."""
        v = self.vehicle
        m = v.m_kg
        k1, k2, k3 = v.k_trans_n_s_m
        cr, cp, cy, gr, gp, lr, lp, iyaw, dr, dp, dy = self._c
        phi, theta, psi = s[6], s[7], s[8]
        dphi, dtheta, dpsi = s[9], s[10], s[11]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        dist = self.disturbance(t)
        kd = self._dist_gain
        ax = ((cphi * sth * cpsi + sphi * spsi) * u1 - k1 * s[3]) / m  # eq. (2)
        ay = ((cphi * sth * spsi - sphi * cpsi) * u1 - k2 * s[4]) / m  # eq. (3)
        az = (cphi * cth * u1 - k3 * s[5]) / m - v.g_m_s2  # eq. (4)
        ddphi = dtheta * dpsi * cr + gr * dtheta * omega_r + lr * u2 - dr * dphi + kd[0] * dist[0]  # (5)
        ddtheta = dphi * dpsi * cp - gp * dphi * omega_r + lp * u3 - dp * dtheta + kd[1] * dist[1]  # (6)
        ddpsi = dphi * dtheta * cy + iyaw * u4 - dy * dpsi + kd[2] * dist[2]  # eq. (7)
        return (s[3], s[4], s[5], ax, ay, az, dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi)

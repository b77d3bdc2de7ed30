"""The autopilot's own loops below an attitude or rate setpoint, like PX4's mc_att/mc_rate_control.

Attitude: P on the quaternion error → body-rate setpoint (clamped to SIM_RATE_MAX).
Rate: PID on body rates → body angular-acceleration demand α_b → the Euler-angle acceleration
that produces it, Ξ̈ = T⁻¹(α_b − Ṫ·Ξ̇) (eq. 1 differentiated; the plant, eqs. 5–7, is written in
Euler angles) → channel moments through the plant's own inertia and lever arm (u2, u3 = I Ξ̈ / l;
u4 = I_z Ξ̈), saturated; the integrator stops in the direction of saturation and is reset on
disarm or mode change. Without the conversion the loop gain would be T(φ, θ), cross-coupled
away from level, which a real rate loop acting on body torques does not have.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from offboard.control.kinematics import body_rates_from_euler_rates, euler_accel_from_body_accel
from offboard.control.model import Vec3
from offboard.link.frames import Quat, quat_from_euler, quat_mul

__all__ = ["Gains", "InnerLoops", "delayed"]


def delayed(line: deque[float], value: float, dt: float, lag_s: float) -> float:
    """``value`` as it was ``lag_s`` ago on a line fed every ``dt`` (whole steps; the oldest held until the
    line fills; no lag: the value itself, and the line emptied)."""
    if lag_s <= 0.0 or dt <= 0.0:
        line.clear()
        return value
    line.append(value)
    keep = max(1, round(lag_s / dt)) + 1
    while len(line) > keep:
        line.popleft()
    return line[0]


@dataclass(frozen=True, slots=True)
class Gains:
    att_p: float = 6.0
    rate_p: float = 20.0
    rate_i: float = 10.0
    rate_d: float = 0.0
    rate_max: float = 3.5
    u_max: float = 24.0
    yaw_att_p: float | None = None  # None: att_p (PX4 tunes yaw apart: MC_YAW_P, MC_YAWRATE_P)
    yaw_rate_p: float | None = None  # None: rate_p
    yaw_rate_i: float | None = None  # None: rate_i
    yaw_lag_s: float = 0.0  # the yaw rate setpoint reaches the loop this late (a real yaw answers late)

    @property
    def att_p_axes(self) -> Vec3:
        y = self.att_p if self.yaw_att_p is None else self.yaw_att_p
        return (self.att_p, self.att_p, y)

    @property
    def rate_p_axes(self) -> Vec3:
        y = self.rate_p if self.yaw_rate_p is None else self.yaw_rate_p
        return (self.rate_p, self.rate_p, y)

    @property
    def rate_i_axes(self) -> Vec3:
        y = self.rate_i if self.yaw_rate_i is None else self.yaw_rate_i
        return (self.rate_i, self.rate_i, y)


class InnerLoops:
    def __init__(self) -> None:
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate: Vec3 | None = None
        self._yaw_line: deque[float] = deque()

    def reset(self) -> None:
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate = None
        self._yaw_line.clear()

    @staticmethod
    def attitude_to_rates(q_sp: Quat, euler: Vec3, gains: Gains, yaw_rate_ff: float = 0.0) -> Vec3:
        """Body-rate setpoint from the attitude error q_err = q⁻¹ ⊗ q_sp (shortest rotation)."""
        q = quat_from_euler(*euler)
        q_inv = (q[0], -q[1], -q[2], -q[3])
        e = quat_mul(q_inv, q_sp)
        sign = 1.0 if e[0] >= 0 else -1.0
        kp = gains.att_p_axes
        lim = gains.rate_max
        rates = (2.0 * kp[0] * sign * e[1], 2.0 * kp[1] * sign * e[2], 2.0 * kp[2] * sign * e[3] + yaw_rate_ff)
        return (max(-lim, min(lim, rates[0])), max(-lim, min(lim, rates[1])), max(-lim, min(lim, rates[2])))

    def rates_to_moments(
        self,
        rate_sp: Vec3,
        euler: Vec3,
        euler_rate: Vec3,
        dt: float,
        gains: Gains,
        inertia: Vec3,
        arm: Vec3,
    ) -> Vec3:
        """Channel moments (u2, u3 in N; u4 in N·m) from the body-rate error."""
        omega = body_rates_from_euler_rates(euler, euler_rate)
        prev = self._prev_rate if self._prev_rate is not None else omega
        self._prev_rate = omega
        out = [0.0, 0.0, 0.0]
        errs = [0.0, 0.0, 0.0]
        alpha_b = [0.0, 0.0, 0.0]
        kp = gains.rate_p_axes
        ki = gains.rate_i_axes
        sps = (rate_sp[0], rate_sp[1], delayed(self._yaw_line, rate_sp[2], dt, gains.yaw_lag_s))
        for a in range(3):
            sp = sps[a] if math.isfinite(sps[a]) else 0.0
            errs[a] = sp - omega[a]
            d_omega = (omega[a] - prev[a]) / dt if dt > 0 else 0.0
            alpha_b[a] = kp[a] * errs[a] + ki[a] * self._integ[a] - gains.rate_d * d_omega
        try:
            accel = euler_accel_from_body_accel(euler, euler_rate, (alpha_b[0], alpha_b[1], alpha_b[2]))
        except ValueError:  # gimbal lock: fall back to the body demand
            accel = (alpha_b[0], alpha_b[1], alpha_b[2])
        lim = gains.u_max
        for a in range(3):
            u = accel[a] * inertia[a] / arm[a]
            err = errs[a]
            if not ((u > lim and err > 0) or (u < -lim and err < 0)):
                self._integ[a] += err * dt
            out[a] = max(-lim, min(lim, u)) if math.isfinite(u) else 0.0
        return (out[0], out[1], out[2])


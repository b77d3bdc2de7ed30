"""The vertical loop: the paper controls attitude only, but a vehicle must not climb away or sink.

From LOCAL_POSITION_NED (z down, m; vz down, m/s) an altitude-hold PID asks for a vertical
acceleration, and the collective follows from the hover thrust, tilt-compensated:

    v_ref = sat(k_h (h_ref − h)),   a_up = k_v (v_ref − v_up) + k_i ∫(h_ref − h) dt
    thrust = hover · (1 + a_up / g) / (cos φ cos θ)

The integrator absorbs a wrong hover thrust (ArduCopter SITL hovers at 0.364 while
MOT_THST_HOVER reads 0.39; PX4 SIH below MPC_THR_HOVER = 0.5: notes.md §2). With ArduPilot's
default convention (GUID_OPTIONS bit 3 clear) the field is a climb rate, 0.5 = hold:
``thrust = 0.5 + v_cmd / (2 v_max)``. Without a position estimate (GUIDED_NOGPS indoors) the
loop holds the hover thrust (or 0.5 in the climb-rate convention) and :attr:`has_position` says so.

Whatever comes in, what comes out is finite and inside [``min_thrust``, ``max_thrust``].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from offboard.control.model import Vec3

__all__ = ["ThrustConvention", "VerticalGains", "VerticalLoop"]

ThrustConvention = Literal["thrust", "climb_rate"]
G_M_S2 = 9.80665


@dataclass(frozen=True, slots=True)
class VerticalGains:
    pos_p: float = 1.0  # altitude error → climb-rate setpoint, (m/s)/m
    vel_p: float = 2.5  # climb-rate error → acceleration, (m/s²)/(m/s)
    ki: float = 0.4  # ∫ altitude error → acceleration, (m/s²)/(m·s): absorbs a wrong hover thrust
    climb_p: float = 1.0  # climb-rate convention: (m/s)/m
    max_climb_m_s: float = 1.0  # |v_ref| during a take-off or a large altitude error
    max_accel_m_s2: float = 4.0
    position_timeout_s: float = 0.5  # an older LOCAL_POSITION_NED is no estimate


class VerticalLoop:
    def __init__(
        self,
        hover_thrust: float,
        convention: ThrustConvention = "thrust",
        *,
        gains: VerticalGains | None = None,
        min_thrust: float = 0.05,
        max_thrust: float = 0.9,
        climb_full_scale_m_s: float = 2.5,
    ) -> None:
        if not (math.isfinite(hover_thrust) and 0.05 < hover_thrust < 0.95):
            raise ValueError(f"hover thrust must be in (0.05, 0.95), got {hover_thrust!r}")
        self.hover_thrust = hover_thrust
        self.convention: ThrustConvention = convention
        self.gains = gains or VerticalGains()
        self.min_thrust = min_thrust
        self.max_thrust = max_thrust
        self.climb_full_scale_m_s = climb_full_scale_m_s
        self.altitude_ref_m: float | None = None
        self._integral = 0.0
        self._alt_m = math.nan
        self._v_up_m_s = math.nan
        self._pos_time_s = -math.inf
        self._last_t_s: float | None = None

    # -- inputs --------------------------------------------------------------------------------
    def on_position(self, z_down_m: float, vz_down_m_s: float, now_s: float) -> None:
        if math.isfinite(z_down_m) and math.isfinite(vz_down_m_s):
            self._alt_m = -z_down_m
            self._v_up_m_s = -vz_down_m_s
            self._pos_time_s = now_s

    def has_position(self, now_s: float) -> bool:
        return now_s - self._pos_time_s <= self.gains.position_timeout_s

    @property
    def altitude_m(self) -> float:
        return self._alt_m

    def hold_here(self, now_s: float) -> None:
        """Hold the altitude of now (engage); no estimate yet: hold whatever comes first."""
        self.altitude_ref_m = self._alt_m if self.has_position(now_s) else None
        self._integral = 0.0
        self._last_t_s = None

    def climb_to(self, altitude_m: float) -> None:
        self.altitude_ref_m = altitude_m

    # -- output --------------------------------------------------------------------------------
    def thrust(self, euler_rad: Vec3, now_s: float) -> float:
        """The thrust field of the setpoint (normalized thrust, or ArduPilot's climb-rate code)."""
        g = self.gains
        dt = 0.0 if self._last_t_s is None else max(0.0, min(0.1, now_s - self._last_t_s))
        self._last_t_s = now_s
        positioned = self.has_position(now_s)
        if positioned and self.altitude_ref_m is None:
            self.altitude_ref_m = self._alt_m
        if self.convention == "climb_rate":
            if not positioned or self.altitude_ref_m is None:
                return 0.5
            v = max(-g.max_climb_m_s, min(g.max_climb_m_s, g.climb_p * (self.altitude_ref_m - self._alt_m)))
            return max(0.0, min(1.0, 0.5 + v / (2.0 * self.climb_full_scale_m_s)))
        a_up = 0.0
        if positioned and self.altitude_ref_m is not None:
            err = self.altitude_ref_m - self._alt_m
            v_ref = max(-g.max_climb_m_s, min(g.max_climb_m_s, g.pos_p * err))
            self._integral = max(-6.0, min(6.0, self._integral + err * dt))  # ±2.4 m/s²: a hover 25 % off
            a_up = g.vel_p * (v_ref - self._v_up_m_s) + g.ki * self._integral
            a_up = max(-g.max_accel_m_s2, min(g.max_accel_m_s2, a_up))
        r, p = euler_rad[0], euler_rad[1]
        tilt = math.cos(r) * math.cos(p) if math.isfinite(r) and math.isfinite(p) else 1.0
        tilt = max(0.5, tilt)
        t = self.hover_thrust * (1.0 + a_up / G_M_S2) / tilt
        if not math.isfinite(t):
            t = self.hover_thrust
        return max(self.min_thrust, min(self.max_thrust, t))

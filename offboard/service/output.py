"""Output encoders: the controller's channel commands as the MAVLink message the vehicle takes.

``actuator`` (the paper's torque-level loop, bundled plant only): SET_ACTUATOR_CONTROL_TARGET
group 0, controls[0..2] = u2, u3, u4 normalized by the plant's per-channel limit (SIM_U_MAX),
controls[3] = collective thrust, PX4-normalized (hover at ``hover_thrust``), tilt-compensated
so the vehicle holds altitude while it leans (u1 = m·g / (cos φ cos θ), as the offline run).

``rates`` (PX4 and ArduPilot): SET_ATTITUDE_TARGET with type_mask 128 (attitude ignored; body
rates + thrust — the lowest level both autopilots accept over MAVLink). The controller's u is an
Euler-rate setpoint; eq. (1) turns it into body rates at the current attitude, clamped to
``rate_limit_rad_s``.

``attitude`` (PX4 and ArduPilot): SET_ATTITUDE_TARGET with type_mask 7 (quaternion + thrust); the
controller's u is a ZYX Euler-angle setpoint, tilt-limited at ``tilt_limit_rad``.

Whatever the controller returns, what goes on the wire is finite and inside its limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from offboard.control.kinematics import body_rates_from_euler_rates
from offboard.control.model import Vec3
from offboard.link.frames import quat_from_euler
from offboard.link.mavlink import MAVLinkMessage, mavlink

__all__ = [
    "NO_ROTATION",
    "ZERO_RATES",
    "ActuatorOutput",
    "AttitudeOutput",
    "AttitudeTarget",
    "OutputEncoder",
    "RatesOutput",
    "attitude_target_message",
]

ATTITUDE_IGNORE = 128  # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
RATES_IGNORE = 7  # roll, pitch and yaw rates ignored: quaternion + thrust


class AttitudeTarget(NamedTuple):
    """SET_ATTITUDE_TARGET's content (the rates and attitude outputs), before the link packs it."""

    type_mask: int
    q: tuple[float, float, float, float]
    rates: Vec3
    thrust: float


NO_ROTATION = (1.0, 0.0, 0.0, 0.0)  # the quaternion of a setpoint whose attitude is ignored
ZERO_RATES = (0.0, 0.0, 0.0)  # the body rates of a setpoint whose rates are ignored, or of a hold


class OutputEncoder(Protocol):
    def message(
        self, u: Vec3, euler_rad: Vec3, time_usec: int, target: tuple[int, int], thrust: float | None = None
    ) -> MAVLinkMessage:
        """The setpoint for command ``u`` at attitude ``euler_rad``; ``thrust`` (the thrust field, 0..1) defaults
        to the hover thrust, tilt-compensated."""
        ...


def _thrust_field(thrust: float | None, hover: float, euler_rad: Vec3, max_factor: float) -> float:
    if thrust is None or not math.isfinite(thrust):
        return tilt_compensated_thrust(hover, euler_rad, max_factor)
    return max(0.0, min(1.0, thrust))


def tilt_compensated_thrust(hover_thrust: float, euler_rad: Vec3, max_factor: float = 2.0) -> float:
    """Collective that holds altitude while leaning: hover / (cos φ cos θ), at most ``max_factor`` × hover."""
    finite = math.isfinite(euler_rad[0]) and math.isfinite(euler_rad[1])
    tilt = math.cos(euler_rad[0]) * math.cos(euler_rad[1]) if finite else 1.0
    factor = max_factor if tilt < 1.0 / max_factor else 1.0 / tilt
    return max(0.0, min(1.0, hover_thrust * factor))


@dataclass(frozen=True, slots=True)
class ActuatorOutput:
    u_scale: float  # channel command that maps to ±1 (SIM_U_MAX on the bundled plant)
    hover_thrust: float = 0.5
    max_thrust_factor: float = 2.0  # never ask for more than this multiple of hover thrust

    def __post_init__(self) -> None:
        if not (math.isfinite(self.u_scale) and self.u_scale > 0):
            raise ValueError(f"u_scale must be a finite number > 0, got {self.u_scale!r}")
        if not 0 < self.hover_thrust < 1:
            raise ValueError(f"hover thrust must be in (0, 1), got {self.hover_thrust!r}")

    def controls(
        self, u: Vec3, euler_rad: Vec3, thrust: float | None = None
    ) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw moment in [−1, 1], thrust in [0, 1]); non-finite inputs give 0 moments."""
        out = []
        for x in u:
            c = x / self.u_scale
            out.append(0.0 if not math.isfinite(c) else max(-1.0, min(1.0, c)))
        return (out[0], out[1], out[2], _thrust_field(thrust, self.hover_thrust, euler_rad, self.max_thrust_factor))

    def message(
        self, u: Vec3, euler_rad: Vec3, time_usec: int, target: tuple[int, int], thrust: float | None = None
    ) -> MAVLinkMessage:
        c = self.controls(u, euler_rad, thrust)
        return mavlink.MAVLink_set_actuator_control_target_message(
            time_usec, 0, target[0], target[1], [c[0], c[1], c[2], c[3], 0.0, 0.0, 0.0, 0.0]
        )


@dataclass(frozen=True, slots=True)
class RatesOutput:
    rate_limit_rad_s: float  # the autopilot's own clamp (MC_*RATE_MAX, ATC_RATE_*_MAX; SIM_RATE_MAX here)
    hover_thrust: float = 0.5
    max_thrust_factor: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_limit_rad_s) and self.rate_limit_rad_s > 0):
            raise ValueError(f"rate limit must be a finite number > 0, got {self.rate_limit_rad_s!r}")
        if not 0 < self.hover_thrust < 1:
            raise ValueError(f"hover thrust must be in (0, 1), got {self.hover_thrust!r}")

    def body_rates(self, u: Vec3, euler_rad: Vec3) -> Vec3:
        """Euler-rate setpoint → body rates (eq. 1), clamped; anything non-finite gives 0."""
        if not math.isfinite(u[0] + u[1] + u[2] + euler_rad[0] + euler_rad[1] + euler_rad[2]):
            return (0.0, 0.0, 0.0)  # something non-finite (or a sum so large it overflowed: also refused)
        p, q, r = body_rates_from_euler_rates(euler_rad, u)
        lim = self.rate_limit_rad_s
        return (max(-lim, min(lim, p)), max(-lim, min(lim, q)), max(-lim, min(lim, r)))

    def setpoint(self, u: Vec3, euler_rad: Vec3, thrust: float | None = None) -> AttitudeTarget:
        """Body rates (eq. 1, clamped) + thrust; the attitude ignored."""
        return AttitudeTarget(
            ATTITUDE_IGNORE, NO_ROTATION, self.body_rates(u, euler_rad),
            _thrust_field(thrust, self.hover_thrust, euler_rad, self.max_thrust_factor),
        )

    def message(
        self, u: Vec3, euler_rad: Vec3, time_usec: int, target: tuple[int, int], thrust: float | None = None
    ) -> MAVLinkMessage:
        return attitude_target_message(self.setpoint(u, euler_rad, thrust), time_usec, target)


@dataclass(frozen=True, slots=True)
class AttitudeOutput:
    tilt_limit_rad: float = math.radians(45.0)
    hover_thrust: float = 0.5
    max_thrust_factor: float = 2.0

    def __post_init__(self) -> None:
        if not 0 < self.tilt_limit_rad < math.pi / 2:
            raise ValueError(f"tilt limit must be in (0, 90°), got {self.tilt_limit_rad!r} rad")
        if not 0 < self.hover_thrust < 1:
            raise ValueError(f"hover thrust must be in (0, 1), got {self.hover_thrust!r}")

    def angles(self, u: Vec3) -> Vec3:
        """Roll and pitch clamped to the tilt limit, yaw wrapped; non-finite values give level (0)."""
        lim = self.tilt_limit_rad
        r, p, y = (x if math.isfinite(x) else 0.0 for x in u)
        return (max(-lim, min(lim, r)), max(-lim, min(lim, p)), math.remainder(y, 2.0 * math.pi))

    def setpoint(self, u: Vec3, euler_rad: Vec3, thrust: float | None = None) -> AttitudeTarget:
        """Quaternion (tilt-limited) + thrust; the rates ignored."""
        return AttitudeTarget(
            RATES_IGNORE, quat_from_euler(*self.angles(u)), ZERO_RATES,
            _thrust_field(thrust, self.hover_thrust, euler_rad, self.max_thrust_factor),
        )

    def message(
        self, u: Vec3, euler_rad: Vec3, time_usec: int, target: tuple[int, int], thrust: float | None = None
    ) -> MAVLinkMessage:
        return attitude_target_message(self.setpoint(u, euler_rad, thrust), time_usec, target)


def attitude_target_message(sp: AttitudeTarget, time_usec: int, target: tuple[int, int]) -> MAVLinkMessage:
    """``sp`` as a pymavlink message (what a codec packs without one: :meth:`Codec.attitude_target`)."""
    return mavlink.MAVLink_set_attitude_target_message(
        (time_usec // 1000) & 0xFFFFFFFF, target[0], target[1], sp.type_mask, list(sp.q), *sp.rates, sp.thrust
    )

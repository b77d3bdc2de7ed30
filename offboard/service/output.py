"""Output encoders: the controller's channel commands as the MAVLink message the vehicle takes.

``actuator`` (the paper's torque-level loop, bundled plant only): SET_ACTUATOR_CONTROL_TARGET
group 0, controls[0..2] = u2, u3, u4 normalized by the plant's per-channel limit (SIM_U_MAX),
controls[3] = collective thrust, PX4-normalized (hover at ``hover_thrust``), tilt-compensated
so the vehicle holds altitude while it leans (u1 = m·g / (cos φ cos θ), as the offline run).

Whatever the controller returns, what goes on the wire is finite and inside [−1, 1] / [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.control.model import Vec3
from offboard.link.mavlink import MAVLinkMessage, mavlink

__all__ = ["ActuatorOutput"]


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

    def controls(self, u: Vec3, euler_rad: Vec3) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw moment in [−1, 1], thrust in [0, 1]); non-finite inputs give 0 moments."""
        out = []
        for x in u:
            c = x / self.u_scale
            out.append(0.0 if not math.isfinite(c) else max(-1.0, min(1.0, c)))
        tilt = math.cos(euler_rad[0]) * math.cos(euler_rad[1]) if all(map(math.isfinite, euler_rad[:2])) else 1.0
        factor = self.max_thrust_factor if tilt < 1.0 / self.max_thrust_factor else 1.0 / tilt
        thrust = max(0.0, min(1.0, self.hover_thrust * factor))
        return (out[0], out[1], out[2], thrust)

    def message(self, u: Vec3, euler_rad: Vec3, time_usec: int, target: tuple[int, int]) -> MAVLinkMessage:
        c = self.controls(u, euler_rad)
        return mavlink.MAVLink_set_actuator_control_target_message(
            time_usec, 0, target[0], target[1], [c[0], c[1], c[2], c[3], 0.0, 0.0, 0.0, 0.0]
        )

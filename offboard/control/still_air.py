"""Is the observer worse than none in still air? identify's check on the vehicle itself (pure, no I/O).

identify's margin checks (:mod:`.autodesign`) run on the first-order (or second-order) fit of the autopilot's
loop; what the fit does not hold, they cannot see. ArduCopter SITL showed it (2026-12-22, docs/disturbance.md):
with its 20 Hz gyro low-pass, NDO −80 rad/s on a −10 rad/s loop passed every check and hovered in a 16 Hz
oscillation (tilt RMS 0.0255° against 0.0035° without the NDO); the same design with the filter at 40 Hz held
0.0032°. So identify flies the design it chose, in still air, with the NDO and then without it, and compares.

The verdict, per axis group (roll and pitch as the tilt √(φ² + θ²); yaw apart, D16): the observer is **worse**
when its RMS error exceeds :data:`WORSE_RATIO` × the RMS without it **and** by more than :data:`WORSE_FLOOR_RAD`.
The ratio leaves room for run-to-run spread (PX4 SIH's still-air tilt differs ~10 % between runs of the same
design; the shipped PX4 observer costs 1.2–1.3×, ArduCopter's 1.1×), the floor for errors at the estimator's
resolution. A group found worse gets its observer slowed by :data:`BACKOFF` and is flown again, at most
:data:`MAX_TRIES` designs in all (from the ratio cap 10 down to 1.3 in five); worse every time, identify writes
nothing (D19).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from offboard.control.model import Vec3

__all__ = ["BACKOFF", "MAX_TRIES", "WORSE_FLOOR_RAD", "WORSE_RATIO", "Hold", "StillAirTry", "hold_of"]

WORSE_RATIO = 1.5
WORSE_FLOOR_RAD = math.radians(0.005)
BACKOFF = 0.6
MAX_TRIES = 5


@dataclass(frozen=True, slots=True)
class Hold:
    """One still-air window: the RMS error of the tilt and of yaw, rad, over ``samples`` samples."""

    tilt_rms_rad: float
    yaw_rms_rad: float
    samples: int


def hold_of(errors: Sequence[Vec3]) -> Hold:
    """The :class:`Hold` of a window's attitude errors (reference − angle per sample, rad)."""
    n = len(errors)
    if n == 0:
        raise ValueError("no samples in the still-air window")
    tilt = math.sqrt(sum(e[0] * e[0] + e[1] * e[1] for e in errors) / n)
    yaw = math.sqrt(sum(e[2] * e[2] for e in errors) / n)
    return Hold(tilt, yaw, n)


def _worse(with_ndo: float, without: float) -> bool:
    return with_ndo > WORSE_RATIO * without and with_ndo - without > WORSE_FLOOR_RAD


@dataclass(frozen=True, slots=True)
class StillAirTry:
    """One design flown in still air: the NDO poles (rad/s, roll/pitch and yaw), with and without the NDO."""

    ndo_pole_rad_s: float
    yaw_ndo_pole_rad_s: float
    with_ndo: Hold
    without: Hold

    @property
    def tilt_worse(self) -> bool:
        """Roll and pitch's observer makes the tilt worse than none (module docstring)."""
        return _worse(self.with_ndo.tilt_rms_rad, self.without.tilt_rms_rad)

    @property
    def yaw_worse(self) -> bool:
        return _worse(self.with_ndo.yaw_rms_rad, self.without.yaw_rms_rad)

    def record(self) -> dict[str, Any]:
        deg = math.degrees
        return {
            "ndo_pole_rad_s": round(self.ndo_pole_rad_s, 6),
            "yaw_ndo_pole_rad_s": round(self.yaw_ndo_pole_rad_s, 6),
            "tilt_rms_deg": round(deg(self.with_ndo.tilt_rms_rad), 5),
            "tilt_rms_no_ndo_deg": round(deg(self.without.tilt_rms_rad), 5),
            "yaw_rms_deg": round(deg(self.with_ndo.yaw_rms_rad), 5),
            "yaw_rms_no_ndo_deg": round(deg(self.without.yaw_rms_rad), 5),
            "samples": min(self.with_ndo.samples, self.without.samples),
            "verdict": ", ".join(
                [g for g, bad in (("tilt observer worse than none", self.tilt_worse),
                                  ("yaw observer worse than none", self.yaw_worse)) if bad]
            ) or "kept",
        }

"""Disturbance profiles d̄_i(t) of Sec. VI and how they enter the plant.

A profile returns one value per axis (roll, pitch, yaw) at time t, in the profile's unit:

* ``torque``       N·m about the body axis; the plant adds d/I to the angular acceleration.
                   The paper labels d in Nm: this is the shipped reading (docs, D5).
* ``acceleration`` rad/s², added to Ξ̈ exactly as eqs. (5)–(7) are printed.
* ``channel``      N on the u2/u3 channel (N·m on u4), i.e. a force the actuator must cancel.
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from offboard.control.errors import ParameterError
from offboard.control.model import Vec3
from offboard.control.vehicle import VehicleParams

__all__ = [
    "DisturbanceUnit",
    "Profile",
    "constant_profile",
    "eq30",
    "file_profile",
    "paper_profile",
    "to_angular_acceleration",
    "zero_profile",
]

DisturbanceUnit = Literal["torque", "acceleration", "channel"]
Profile = Callable[[float], Vec3]


def eq30(t: float) -> float:
    """The time-varying disturbance of eq. (30)."""
    pi = math.pi
    return (
        10.0
        + 5.0 * math.sin(0.5 * pi * t - 3.0)
        + 7.5 * math.sin(pi * t + 7.0)
        + 5.0 * math.sin(0.2 * pi * t)
        + 10.0 * math.sin(0.4 * pi * t - 9.0)
        + 2.5 * math.sin(0.08 * pi * t + 1.0)
        + 5.0 * math.sin(0.07 * pi * t + 1.5)
        + 2.5 * math.sin(0.05 * pi * t + 2.0)
    )


def zero_profile(t: float) -> Vec3:
    return (0.0, 0.0, 0.0)


def constant_profile(value: float | Vec3, start_s: float = 0.0) -> Profile:
    """A constant disturbance from ``start_s`` on."""
    vals = (value, value, value) if isinstance(value, int | float) else tuple(value)
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ParameterError(f"constant disturbance needs 3 finite values, got {value!r}")
    v3: Vec3 = (float(vals[0]), float(vals[1]), float(vals[2]))

    def profile(t: float) -> Vec3:
        return v3 if t >= start_s else (0.0, 0.0, 0.0)

    return profile


def paper_profile(scale: float = 1.0, step_s: float = 5.0, eq30_s: float = 8.0, level: float = 10.0) -> Profile:
    """Sec. VI schedule: 0 on [0, 5) s, 10 on [5, 8) s, eq. (30) on [8, 20] s; all axes alike."""
    if not math.isfinite(scale):
        raise ParameterError(f"disturbance scale must be finite, got {scale!r}")

    def profile(t: float) -> Vec3:
        if t < step_s:
            return (0.0, 0.0, 0.0)
        d = scale * (level if t < eq30_s else eq30(t))
        return (d, d, d)

    return profile


def file_profile(path: str | Path, scale: float = 1.0) -> Profile:
    """A user-defined profile from a CSV file with columns ``t_s, roll, pitch, yaw``.

    Values are linearly interpolated and held constant outside the file's time span. Lines
    starting with ``#`` and a header row are skipped.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ParameterError(f"disturbance file {p}: not a UTF-8 text file") from None
    except OSError as exc:
        raise ParameterError(f"cannot read disturbance file {p}: {exc.strerror}") from None
    ts: list[float] = []
    rows: list[Vec3] = []
    for lineno, row in enumerate(csv.reader(line for line in text.splitlines() if not line.startswith("#")), 1):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            vals = [float(c) for c in row]
        except ValueError:
            if lineno == 1:
                continue  # header
            raise ParameterError(f"{p}: line {lineno}: not numbers: {row!r}") from None
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise ParameterError(f"{p}: line {lineno}: need 4 finite values t_s, roll, pitch, yaw")
        if ts and vals[0] <= ts[-1]:
            raise ParameterError(f"{p}: line {lineno}: time must increase")
        ts.append(vals[0])
        rows.append((vals[1] * scale, vals[2] * scale, vals[3] * scale))
    if not ts:
        raise ParameterError(f"{p}: no data rows")

    def profile(t: float) -> Vec3:
        i = bisect.bisect_right(ts, t)
        if i == 0:
            return rows[0]
        if i == len(ts):
            return rows[-1]
        t0, t1 = ts[i - 1], ts[i]
        w = (t - t0) / (t1 - t0)
        a, b = rows[i - 1], rows[i]
        return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]))

    return profile


def to_angular_acceleration(unit: DisturbanceUnit, vehicle: VehicleParams) -> Vec3:
    """Per-axis factor turning a profile value into rad/s² on the given (true) vehicle."""
    ix, iy, iz = vehicle.inertia_kg_m2
    if unit == "torque":
        return (1.0 / ix, 1.0 / iy, 1.0 / iz)
    if unit == "acceleration":
        return (1.0, 1.0, 1.0)
    if unit == "channel":
        arm = vehicle.moment_arm_m
        return (arm[0] / ix, arm[1] / iy, arm[2] / iz)
    raise ParameterError(f"disturbance unit must be torque, acceleration or channel, got {unit!r}")

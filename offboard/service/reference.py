"""Reference attitudes for `offboard run`: fixed, steps, sines — as functions of time since engaging.

Roll and pitch are absolute (NED/FRD, rad); yaw is an *offset from the heading held when the
service engages*, so the default reference (all zero) is "level at the current heading", never
a swing to north. Every reference is limited to the tilt envelope it is given.

File format (``--ref-file``): CSV lines ``t_s,roll_deg,pitch_deg,yaw_deg``, times increasing
from 0, held until the next line (steps); ``#`` starts a comment.
Sines (``--ref-sine AXIS:AMP_DEG:FREQ_HZ``, repeatable) are added to the fixed part.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from offboard.control.model import Vec3
from offboard.errors import UsageError

__all__ = ["Reference", "Sine", "load_steps", "parse_sine"]

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True, slots=True)
class Sine:
    axis: int
    amplitude_rad: float
    frequency_hz: float


@dataclass(frozen=True, slots=True)
class Reference:
    """r(t) = steps(t) (or ``fixed``) + Σ sines, roll/pitch clipped to ±``tilt_limit_rad``."""

    fixed_rad: Vec3 = (0.0, 0.0, 0.0)
    step_times_s: tuple[float, ...] = ()
    step_values_rad: tuple[Vec3, ...] = ()
    sines: tuple[Sine, ...] = field(default_factory=tuple)
    tilt_limit_rad: float = math.radians(30.0)

    def at(self, t_s: float, heading_rad: float = 0.0) -> Vec3:
        """The reference at ``t_s`` after engaging, with yaw offset from ``heading_rad``."""
        if self.step_times_s:
            i = bisect.bisect_right(self.step_times_s, t_s) - 1
            base = self.step_values_rad[max(0, i)]
        else:
            base = self.fixed_rad
        r = [base[0], base[1], base[2]]
        for s in self.sines:
            r[s.axis] += s.amplitude_rad * math.sin(2.0 * math.pi * s.frequency_hz * t_s)
        lim = self.tilt_limit_rad
        return (
            max(-lim, min(lim, r[0])),
            max(-lim, min(lim, r[1])),
            math.remainder(heading_rad + r[2], 2.0 * math.pi),
        )

    def check(self) -> None:
        for v in (self.fixed_rad, *self.step_values_rad):
            if any(abs(x) > self.tilt_limit_rad + 1e-12 for x in v[:2]):
                raise UsageError(
                    f"reference tilt {math.degrees(max(abs(v[0]), abs(v[1]))):.1f}° exceeds the envelope "
                    f"({math.degrees(self.tilt_limit_rad):.1f}°, --max-tilt-deg)"
                )


def parse_sine(text: str) -> Sine:
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        axis = AXES.index(parts[0].strip().lower())
        amp, freq = float(parts[1]), float(parts[2])
    except ValueError:
        raise UsageError(f"--ref-sine {text!r}: expected AXIS:AMP_DEG:FREQ_HZ, AXIS one of roll, pitch, yaw") from None
    if not (math.isfinite(amp) and math.isfinite(freq) and freq > 0):
        raise UsageError(f"--ref-sine {text!r}: amplitude must be finite and frequency > 0")
    return Sine(axis, math.radians(amp), freq)


def load_steps(path: Path) -> tuple[tuple[float, ...], tuple[Vec3, ...]]:
    """Read a step schedule (see the module docstring)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read: {exc.strerror}") from None
    times: list[float] = []
    values: list[Vec3] = []
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line or line.lower().startswith("t_s"):
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            if len(cells) != 4:
                raise ValueError
            t, r, p, y = (float(c) for c in cells)
        except ValueError:
            raise UsageError(f"{path}:{n}: expected t_s,roll_deg,pitch_deg,yaw_deg, got {line!r}") from None
        if not all(math.isfinite(x) for x in (t, r, p, y)) or t < 0 or (times and t <= times[-1]):
            raise UsageError(f"{path}:{n}: times must be finite, >= 0 and increasing; angles finite")
        times.append(t)
        values.append((math.radians(r), math.radians(p), math.radians(y)))
    if not times:
        raise UsageError(f"{path}: no reference lines")
    if times[0] > 0:
        times.insert(0, 0.0)
        values.insert(0, (0.0, 0.0, 0.0))
    return tuple(times), tuple(values)


def build_reference(
    fixed_deg: Sequence[float] | None, steps_file: Path | None, sines: Sequence[str], tilt_limit_rad: float
) -> Reference:
    times: tuple[float, ...] = ()
    values: tuple[Vec3, ...] = ()
    if steps_file is not None:
        times, values = load_steps(steps_file)
    fixed = tuple(math.radians(x) for x in fixed_deg) if fixed_deg else (0.0, 0.0, 0.0)
    ref = Reference(
        fixed_rad=(fixed[0], fixed[1], fixed[2]),
        step_times_s=times,
        step_values_rad=values,
        sines=tuple(parse_sine(s) for s in sines),
        tilt_limit_rad=tilt_limit_rad,
    )
    ref.check()
    return ref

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

The check also looks for the mode itself (:func:`mode_of`): the frequency of the largest tilt-error power above
:data:`MODE_MIN_HZ` with the observer, and how much of the window's power lies within ±20 % of it, with the observer
and without. On ArduCopter SITL that is its gyro filter's mode at 16–18 Hz (D19–D21); identify reports it, with
where a notch on d̂ would go (``ndo_notch_hz``, D21), and does not place one itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.control.model import Vec3

__all__ = [
    "BACKOFF",
    "MAX_TRIES",
    "MODE_EXCESS",
    "MODE_FLOOR_RAD",
    "MODE_MIN_HZ",
    "MODE_SHARE",
    "WORSE_FLOOR_RAD",
    "WORSE_RATIO",
    "Hold",
    "Mode",
    "StillAirTry",
    "hold_of",
    "mode_of",
    "tilt_spectrum",
]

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


MODE_MIN_HZ = 4.0  # above the hold's slow wander and the loop's own bandwidth (a few Hz on both SITLs)
MODE_BAND = 0.2  # ± this fraction of the peak's frequency
MODE_SHARE = 0.3  # of the window's tilt power, with the observer
MODE_EXCESS = 4.0  # that band's power with the observer over without it
MODE_FLOOR_RAD = math.radians(0.0005)  # that band's RMS with the observer: below it, resolution, not a mode


@dataclass(frozen=True, slots=True)
class Mode:
    """The largest tilt-error peak above :data:`MODE_MIN_HZ` with the observer: its frequency, the share of the
    window's tilt power within ±20 % of it, and that band's power with the observer over without it."""

    freq_hz: float
    share: float
    excess: float
    band_rms_rad: float

    @property
    def excited(self) -> bool:
        """The observer excites a mode of the loop below (most of its still-air error, far more than without it,
        and above the attitude's resolution)."""
        return self.share >= MODE_SHARE and self.excess >= MODE_EXCESS and self.band_rms_rad >= MODE_FLOOR_RAD


def tilt_spectrum(errors: Sequence[Vec3], rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies Hz, power per bin) of the roll and pitch errors summed: Hann-windowed, each mean removed,
    scaled so that the bins add up to the tilt's variance (windows of different lengths compare)."""
    e = np.asarray(errors, dtype=float)[:, :2]
    e = e - e.mean(axis=0)
    w = np.hanning(len(e))
    spec = np.abs(np.fft.rfft(e * w[:, None], axis=0)) ** 2
    power = 2.0 * spec.sum(axis=1) / (len(e) * float(np.sum(w * w)))
    return np.fft.rfftfreq(len(e), d=1.0 / rate_hz), power


def mode_of(with_ndo: Sequence[Vec3], without: Sequence[Vec3], rate_hz: float) -> Mode | None:
    """:class:`Mode` of two still-air windows sampled at ``rate_hz``; None when the windows are too short or the
    rate too slow to look above :data:`MODE_MIN_HZ`."""
    if len(with_ndo) < 64 or len(without) < 64 or not 0.45 * rate_hz > MODE_MIN_HZ:
        return None
    f, p = tilt_spectrum(with_ndo, rate_hz)
    look = (f >= MODE_MIN_HZ) & (f <= 0.45 * rate_hz)
    if not look.any() or p.sum() <= 0.0:
        return None
    peak = float(f[look][np.argmax(p[look])])
    f0, p0 = tilt_spectrum(without, rate_hz)
    lo, hi = (1.0 - MODE_BAND) * peak, (1.0 + MODE_BAND) * peak
    band = float(p[(f >= lo) & (f <= hi)].sum())
    band0 = float(p0[(f0 >= lo) & (f0 <= hi)].sum())
    return Mode(peak, band / float(p.sum()), band / band0 if band0 > 0.0 else math.inf, math.sqrt(band))


def _worse(with_ndo: float, without: float) -> bool:
    return with_ndo > WORSE_RATIO * without and with_ndo - without > WORSE_FLOOR_RAD


@dataclass(frozen=True, slots=True)
class StillAirTry:
    """One design flown in still air: the NDO poles (rad/s, roll/pitch and yaw), with and without the NDO."""

    ndo_pole_rad_s: float
    yaw_ndo_pole_rad_s: float
    with_ndo: Hold
    without: Hold
    mode: Mode | None = None  # what the tilt error's spectrum shows (:func:`mode_of`)

    @property
    def tilt_worse(self) -> bool:
        """Roll and pitch's observer makes the tilt worse than none (module docstring)."""
        return _worse(self.with_ndo.tilt_rms_rad, self.without.tilt_rms_rad)

    @property
    def yaw_worse(self) -> bool:
        return _worse(self.with_ndo.yaw_rms_rad, self.without.yaw_rms_rad)

    def record(self) -> dict[str, Any]:
        deg = math.degrees
        mode = {} if self.mode is None else {
            "mode_hz": round(self.mode.freq_hz, 2), "mode_share": round(self.mode.share, 3),
            "mode_excess": round(self.mode.excess, 2) if math.isfinite(self.mode.excess) else 1e9,
        }
        return mode | {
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

"""Telling a sustained oscillation from noise, on every axis (pure, no I/O).

PX4 SIH flew the shipped design with yaw in a ±17–23° limit cycle at ~0.8 Hz for a whole hover while every
check looked at tilt (notes.md §2). The watch counts **swings** of the attitude error per axis: a swing is
the error crossing from beyond +band to beyond −band (or back) — a hysteresis of 2·band, so noise, which
stays inside the band, never makes one, and a step's overshoot makes one or two. ``swings`` swings within
``window_s`` are a sustained oscillation: at 0.8 Hz six swings take 3.75 s; a loop ringing down from a step
makes fewer before its error stays inside the band. Bands: 1.5° on roll and pitch (PX4 SIH hovered with a
tilt RMS of 0.02–0.25°, ArduCopter SITL 0.1°: six sigma and more), 3° on yaw (its loop is slower and its
error larger after a step).

Also kept per axis: the RMS and peak of the error since the last :meth:`OscillationWatch.report` (the status line).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from offboard.control.model import Vec3

__all__ = ["AXIS_NAMES", "Oscillation", "OscillationWatch"]

AXIS_NAMES = ("roll", "pitch", "yaw")
DEFAULT_BANDS_RAD: Vec3 = (math.radians(1.5), math.radians(1.5), math.radians(3.0))


@dataclass(frozen=True, slots=True)
class Oscillation:
    axis: int
    swings: int
    frequency_hz: float
    amplitude_rad: float

    def describe(self) -> str:
        return (f"sustained oscillation on {AXIS_NAMES[self.axis]}: ±{math.degrees(self.amplitude_rad):.1f}° "
                f"at {self.frequency_hz:.2f} Hz ({self.swings} swings)")


class OscillationWatch:
    """Feed it the attitude error each controlled sample; :meth:`update` returns an :class:`Oscillation` once one
    is sustained on some axis (None otherwise)."""

    __slots__ = (
        "_bands",
        "_max",
        "_n",
        "_need",
        "_peak",
        "_side",
        "_sq",
        "_swing_peaks",
        "_swings",
        "_window_s",
    )

    def __init__(self, bands_rad: Vec3 = DEFAULT_BANDS_RAD, *, swings: int = 6, window_s: float = 6.0) -> None:
        if swings < 3 or not window_s > 0 or not all(b > 0 for b in bands_rad):
            raise ValueError("oscillation watch: swings >= 3, window > 0, bands > 0")
        self._bands = bands_rad
        self._need = swings
        self._window_s = window_s
        self._side = [0, 0, 0]  # +1 beyond +band, −1 beyond −band, 0 not yet either
        self._peak = [0.0, 0.0, 0.0]  # the largest |error| of the swing under way
        self._swings: list[deque[float]] = [deque(), deque(), deque()]  # times of the swings in the window
        self._swing_peaks: list[deque[float]] = [deque(), deque(), deque()]
        self._sq = [0.0, 0.0, 0.0]
        self._max = [0.0, 0.0, 0.0]
        self._n = 0

    def reset(self) -> None:
        """Forget everything (a new engagement)."""
        for a in range(3):
            self._side[a] = 0
            self._peak[a] = 0.0
            self._swings[a].clear()
            self._swing_peaks[a].clear()
        self.report()

    def update(self, t_s: float, error_rad: Vec3) -> Oscillation | None:
        found: Oscillation | None = None
        self._n += 1
        for a in range(3):
            e = error_rad[a]
            if not math.isfinite(e):
                continue
            self._sq[a] += e * e
            self._max[a] = max(self._max[a], abs(e))
            self._peak[a] = max(self._peak[a], abs(e))
            band = self._bands[a]
            side = 1 if e > band else -1 if e < -band else 0
            if side == 0 or side == self._side[a]:
                continue
            times, peaks = self._swings[a], self._swing_peaks[a]
            if self._side[a] != 0:  # a swing from one side to the other
                times.append(t_s)
                peaks.append(self._peak[a])
                self._peak[a] = abs(e)
            self._side[a] = side
            while times and t_s - times[0] > self._window_s:
                times.popleft()
                peaks.popleft()
            if found is None and len(times) >= self._need:
                span = times[-1] - times[0]
                freq = (len(times) - 1) / (2.0 * span) if span > 0 else math.inf
                found = Oscillation(a, len(times), freq, sorted(peaks)[len(peaks) // 2])
        return found

    def report(self) -> tuple[Vec3, Vec3]:
        """(RMS, peak |error|) per axis since the last report, rad; then starts a new period."""
        n = max(self._n, 1)
        rms = (math.sqrt(self._sq[0] / n), math.sqrt(self._sq[1] / n), math.sqrt(self._sq[2] / n))
        peak = (self._max[0], self._max[1], self._max[2])
        self._sq = [0.0, 0.0, 0.0]
        self._max = [0.0, 0.0, 0.0]
        self._n = 0
        return rms, peak

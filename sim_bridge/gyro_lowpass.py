"""The autopilot's gyro low-pass: a second-order Butterworth filter on the body rates its rate loop reads and its
ATTITUDE reports (ArduPilot INS_GYRO_FILTER, 20 Hz by default on Copter; PX4 IMU_GYRO_CUTOFF, 40 Hz).

Off by default (SIM_GYRO_LPF_HZ = 0), so the bundled plant is the paper's. ArduCopter SITL showed why it
matters (docs/disturbance.md): its 20 Hz filter is a mode near 17 Hz that a first-order fit of the rate loop
folds into τ and the delay, and an observer fast enough for it oscillates. The coefficients are scipy's
(``signal.butter``); the per-step recursion (direct form II transposed) is written out because it runs once
per plant step and axis.
"""

from __future__ import annotations

from offboard.control.model import Vec3

__all__ = ["GyroLowPass"]


class GyroLowPass:
    """Three axes of ``butter(2, cutoff_hz, fs=1/dt_s)``; :meth:`step` filters one plant step's rates."""

    __slots__ = ("_a", "_b", "_z")

    def __init__(self, cutoff_hz: float, dt_s: float) -> None:
        fs = 1.0 / dt_s
        if not 0.0 < cutoff_hz < 0.5 * fs:
            raise ValueError(f"gyro low-pass {cutoff_hz:g} Hz must be in (0, {0.5 * fs:g}) Hz at a {dt_s:g} s step")
        from scipy import signal  # here, not at the top: importing scipy.signal costs every bridge ~1 s at start

        b, a = signal.butter(2, cutoff_hz, fs=fs)
        self._b = (float(b[0]), float(b[1]), float(b[2]))
        self._a = (float(a[1]), float(a[2]))
        self._z: list[list[float]] | None = None

    def step(self, x: Vec3) -> Vec3:
        b0, b1, b2 = self._b
        a1, a2 = self._a
        if self._z is None:  # start at rest on the first value (its DC gain is 1)
            self._z = [[(b1 + b2 - a1 - a2) * v, (b2 - a2) * v] for v in x]
        out = []
        for i, v in enumerate(x):
            z = self._z[i]
            y = b0 * v + z[0]
            z[0] = b1 * v - a1 * y + z[1]
            z[1] = b2 * v - a2 * y
            out.append(y)
        return (out[0], out[1], out[2])

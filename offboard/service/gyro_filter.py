"""The autopilot's gyro low-pass: what a design was identified with, and whether the vehicle still has it.

Both autopilots filter the gyro their rate loop and the ATTITUDE rates use (ArduPilot ``INS_GYRO_FILTER``,
default 20 Hz; PX4 ``IMU_GYRO_CUTOFF``). `identify` fits a first-order loop with a delay, which folds that filter's
low-frequency lag into τ and the delay but not what it does near its cutoff — and that is where ArduCopter SITL's
17 Hz mode is: with its 20 Hz filter an observer at −80 rad/s oscillated at 16 Hz in still air, with 40 Hz it did
not (2026-12-22, docs/disturbance.md), while identify's margin checks, on the fit, kept it either way. So
identify records the cutoff it flew with (``[identification] gyro_lowpass_hz``), and `run` warns when the vehicle's
differs from the file's: the design was chosen for the other filter.
"""

from __future__ import annotations

from offboard.errors import LinkTimeoutError
from offboard.link.session import AutopilotSession

__all__ = ["GYRO_LOWPASS_PARAM", "lowpass_mismatch", "read_gyro_lowpass"]

GYRO_LOWPASS_PARAM = {"ardupilot": "INS_GYRO_FILTER", "px4": "IMU_GYRO_CUTOFF"}
TOLERANCE_HZ = 0.5


async def read_gyro_lowpass(s: AutopilotSession, flavour: str) -> float | None:
    """The autopilot's gyro low-pass cutoff, Hz; None where it has no such parameter or does not answer (the
    bundled bridge)."""
    name = GYRO_LOWPASS_PARAM.get(flavour)
    if name is None:
        return None
    try:
        return await s.get_param(name, timeout=0.5, retries=2)
    except LinkTimeoutError:
        return None


def lowpass_mismatch(recorded_hz: object, vehicle_hz: float | None, flavour: str) -> str | None:
    """The warning `run` logs when the file was identified with another gyro low-pass than the vehicle has now;
    None when they agree or either is unknown."""
    if not isinstance(recorded_hz, int | float) or isinstance(recorded_hz, bool) or vehicle_hz is None:
        return None
    if abs(float(recorded_hz) - vehicle_hz) <= TOLERANCE_HZ:
        return None
    name = GYRO_LOWPASS_PARAM.get(flavour, "the gyro low-pass")
    return (f"{name} is {vehicle_hz:g} Hz, but this design was identified with {float(recorded_hz):g} Hz: its "
            "observer was chosen for the other filter (a faster one can oscillate near the cutoff); run "
            "offboard identify again")

"""Which shipped parameter set `offboard run` flies without ``--params``: the one for the output mode, the
autopilot and the rate.

The flavour presets (``rates_px4``, ``rates_ardupilot``, …) are what `offboard identify` chose on a real PX4
SIH and ArduCopter SITL (each file says when and with which fits): their loops differ by a factor of four in
roll and two in yaw, and one design for both cannot be good on both (notes.md §2). They are stated in
continuous time and carried to the rate measured. Where no flavour preset exists (the bundled bridge, another
output mode), the generic preset nearest the asked rate (its NDO chosen per rate, D14).
"""

from __future__ import annotations

from offboard.control.params import shipped_sets

__all__ = ["preset_name"]

_GENERIC = {"rates": "rates", "attitude": "attitude", "actuator": "flyable"}
_PRESET_RATES_HZ = {50: "_50hz", 100: "", 250: "_250hz"}


def preset_name(output: str, rate_hz: float | None, flavour: str | None = None) -> str:
    """The shipped set for ``output`` on autopilot ``flavour`` (px4, ardupilot; None: not known yet)."""
    base = _GENERIC[output]
    if output == "actuator":
        return base
    if flavour is not None and f"{base}_{flavour}" in shipped_sets():
        return f"{base}_{flavour}"
    nearest = min(_PRESET_RATES_HZ, key=lambda hz: abs(hz - (rate_hz or 100.0)))
    return base + _PRESET_RATES_HZ[nearest]

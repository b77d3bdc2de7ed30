"""Which shipped parameter set `offboard run` flies without ``--params``: the one for the output mode, the
autopilot and the rate.

The flavour presets (``rates_px4``, ``rates_ardupilot``, …) are what `offboard identify` chose on a real PX4
SIH and ArduCopter SITL (each file says when and with which fits): their loops differ by a factor of four in
roll and two in yaw, and one design for both cannot be good on both (notes.md §2). They are stated in
continuous time and carried to the rate measured. Where no flavour preset exists (the bundled bridge, another
output mode), the generic preset nearest the asked rate (its NDO chosen per rate, D14).

A flavour may ship its preset at more than one rate (``rates_ardupilot`` at 100 Hz, ``rates_ardupilot_250hz``):
``--rate`` picks the one stated nearest it; without ``--rate`` the flavour's own default rate is flown
(ArduCopter: 250 Hz, where its loop holds best, D20). Each is checked at its own rate; the service refuses to
carry one to a much slower stream when a preset for that rate is shipped (offboard.service.rate).
"""

from __future__ import annotations

import functools

from offboard.control.params import load_param_set, shipped_sets

__all__ = ["flavour_presets", "preset_name"]

_GENERIC = {"rates": "rates", "attitude": "attitude", "actuator": "flyable"}
_PRESET_RATES_HZ = {50: "_50hz", 100: "", 250: "_250hz"}
_FLAVOUR_DEFAULT_RATE_HZ = {("rates", "ardupilot"): 250.0}  # D20; elsewhere the flavour preset's own rate


def flavour_presets(output: str, flavour: str) -> dict[float, str]:
    """The shipped sets for ``output`` on ``flavour``, by the rate each is stated at (Hz)."""
    return dict(_flavour_presets(output, flavour))


@functools.cache
def _flavour_presets(output: str, flavour: str) -> tuple[tuple[float, str], ...]:
    """Loaded (and so checked) once per process: start-up and a live rate change both ask."""
    base = f"{_GENERIC[output]}_{flavour}"
    names = [n for n in shipped_sets()
             if n == base or (n.startswith(base + "_") and n.endswith("hz") and n[len(base) + 1:-2].isdigit())]
    return tuple((round(1.0 / load_param_set(n).ts_s, 3), n) for n in names)


def preset_name(output: str, rate_hz: float | None, flavour: str | None = None) -> str:
    """The shipped set for ``output`` on autopilot ``flavour`` (px4, ardupilot; None: not known yet)."""
    base = _GENERIC[output]
    if output == "actuator":
        return base
    if flavour is not None:
        presets = flavour_presets(output, flavour)
        if presets:
            wanted = rate_hz or _FLAVOUR_DEFAULT_RATE_HZ.get((output, flavour), 100.0)
            return presets[min(presets, key=lambda hz: abs(hz - wanted))]
    nearest = min(_PRESET_RATES_HZ, key=lambda hz: abs(hz - (rate_hz or 100.0)))
    return base + _PRESET_RATES_HZ[nearest]

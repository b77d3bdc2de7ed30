"""`sim-bridge --calibrated`: the flavour's inner loops, delays and stream timing set to what its real SITL showed.

The values below make `offboard identify` on the bridge find the loops `offboard identify` found on the real
SITLs (the records in params/rates_px4.toml and params/rates_ardupilot.toml, 2026-12-21), per axis, yaw apart:

| flavour | roll/pitch rates loop | yaw rates loop |
|---|---|---|
| PX4 SIH (main 0d4ae424d3fa) | τ 58 ms, gain 1.10, delay 35 ms | τ 415 ms, gain 1.20, delay 106 ms |
| ArduCopter SITL (master 90700977c553) | τ 15 ms, gain 1.02, delay 25 ms | τ 215 ms, gain 1.51, delay 134 ms |

How they were found: the bridge's rate loop is a PI on body rates, ω/ω_sp = (P s + I)/(s² + P s + I); its P sets
the fitted τ and its I the fitted gain (a first-order fit of a PI loop's doublet answer reads the integrator's
overshoot as a gain above 1, which is what both autopilots' integrating rate loops show), searched with
identify's own fit on identify's own doublets (Nelder–Mead on log P, log I), then checked end to end. The
delay is SIM_DELAY_S (the estimator's report, every axis) plus, on yaw, PX4's SIM_YAW_LAG_S (inside its rate loop:
PX4's yaw torque is rotor speed, slower than a moment) or ArduPilot's SIM_YAW_SP_LAG_S (on the guided yaw-rate
target only: Copter shapes it; inside the loop the bridge's yaw attitude loop rang at ζ 0.06), less the ~3 ms the
bridge and the service add by themselves. SIM_U_MAX is 100: at these gains Table I's 24 N saturates during a
10 °/s doublet and reads as a slower loop (PX4 roll 63 ms instead of 58). The attitude P gains are PX4's defaults
(MC_ROLL_P 6.5, MC_YAW_P 2.8) and ArduCopter's (ATC_ANG_RLL_P 4.5, ATC_ANG_YAW_P 4.5). docs/sim-bridge.md has
the table of what identify finds on the calibrated bridge against each real SITL, rates and attitude, and where
it does not follow. tests/sim_bridge/test_calibrated.py holds each flavour to its recording.
"""

from __future__ import annotations

__all__ = ["CALIBRATIONS", "calibration"]

CALIBRATIONS: dict[str, dict[str, float]] = {
    "px4": {
        "SIM_RATE_P": 17.6,
        "SIM_RATE_I": 32.5,
        "SIM_YAW_RATE_P": 2.85,
        "SIM_YAW_RATE_I": 1.44,
        "SIM_ATT_P": 6.5,
        "SIM_YAW_ATT_P": 2.8,
        "SIM_DELAY_S": 0.032,
        "SIM_YAW_LAG_S": 0.072,
        "SIM_U_MAX": 100.0,
        "SIM_PX4_GRID": 1,
    },
    "ardupilot": {
        "SIM_RATE_P": 68.6,
        "SIM_RATE_I": 63.3,
        "SIM_YAW_RATE_P": 5.27,
        "SIM_YAW_RATE_I": 16.7,
        "SIM_ATT_P": 4.5,
        "SIM_YAW_ATT_P": 4.5,
        "SIM_DELAY_S": 0.022,
        "SIM_YAW_SP_LAG_S": 0.1,
        "SIM_U_MAX": 100.0,
    },
}


def calibration(flavour: str) -> dict[str, float]:
    """The SIM_* defaults of ``flavour``'s calibration (a copy)."""
    return dict(CALIBRATIONS[flavour])

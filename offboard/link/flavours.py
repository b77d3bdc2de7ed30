"""Autopilot facts, in one place: mode numbers, what each mode does, thrust semantics, parameters.

PX4 (autopilot id 12): custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h);
OFFBOARD = 0x00060000, Hold = AUTO_LOITER (main 4, sub 3). ArduPilot Copter (autopilot id 3):
custom_mode = the mode number (GUIDED = 4, BRAKE = 17, GUIDED_NOGPS = 20). The offboard service
(the client) and sim_bridge (the emulation) both read them from here. Every mode of the bundled
plant is one of three behaviours: follow external setpoints, hold level attitude at constant
altitude, or descend level.

Thrust in SET_ATTITUDE_TARGET: PX4 takes normalized collective thrust (0..1, hover ≈
MPC_THR_HOVER); ArduPilot Copter a climb rate (0.5 = hold) unless GUID_OPTIONS bit 3 is set.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

from offboard.link.mavlink import mavlink

__all__ = [
    "AP_GUID_OPTIONS_THRUST",
    "PX4_LOSS_ACTIONS_WITHOUT_PILOT",
    "PX4_OFFBOARD_LOSS_ACTIONS",
    "PX4_RCL_ACTIONS",
    "PX4_RCL_EXCEPT_OFFBOARD",
    "STICK_MODES",
    "Behaviour",
    "FlavourSpec",
    "Mode",
    "flavour_for_autopilot",
    "flavour_spec",
]

FlavourName = Literal["px4", "ardupilot"]


class Behaviour(enum.Enum):
    EXTERNAL = "external"  # OFFBOARD / GUIDED: follow the setpoint stream
    LEVEL_HOLD = "level_hold"  # attitude level, climb rate 0
    LAND = "land"  # attitude level, descend


@dataclass(frozen=True, slots=True)
class Mode:
    name: str  # as pymavlink's mavutil spells it
    custom_mode: int
    behaviour: Behaviour


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_PX4_MODES = (
    Mode("MANUAL", _px4(1), Behaviour.LEVEL_HOLD),
    Mode("ALTCTL", _px4(2), Behaviour.LEVEL_HOLD),
    Mode("POSCTL", _px4(3), Behaviour.LEVEL_HOLD),
    Mode("TAKEOFF", _px4(4, 2), Behaviour.LEVEL_HOLD),
    Mode("LOITER", _px4(4, 3), Behaviour.LEVEL_HOLD),
    Mode("RTL", _px4(4, 5), Behaviour.LEVEL_HOLD),
    Mode("LAND", _px4(4, 6), Behaviour.LAND),
    Mode("OFFBOARD", _px4(6), Behaviour.EXTERNAL),
    Mode("STABILIZED", _px4(7), Behaviour.LEVEL_HOLD),
)
_AP_MODES = (
    Mode("STABILIZE", 0, Behaviour.LEVEL_HOLD),
    Mode("ALT_HOLD", 2, Behaviour.LEVEL_HOLD),
    Mode("GUIDED", 4, Behaviour.EXTERNAL),
    Mode("LOITER", 5, Behaviour.LEVEL_HOLD),
    Mode("RTL", 6, Behaviour.LEVEL_HOLD),
    Mode("LAND", 9, Behaviour.LAND),
    Mode("BRAKE", 17, Behaviour.LEVEL_HOLD),
    Mode("GUIDED_NOGPS", 20, Behaviour.EXTERNAL),
)

# COM_OBL_RC_ACT (PX4 failsafe.cpp, fromOffboardLossActParam): the mode entered when the
# offboard stream is lost. 0-2 are stick modes: without RC they hold nothing by themselves.
PX4_OFFBOARD_LOSS_ACTIONS = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "STABILIZED",
    3: "RTL",
    4: "LAND",
    5: "LOITER",
    6: "DISARM",  # Terminate
    7: "DISARM",
}
PX4_LOSS_ACTIONS_WITHOUT_PILOT = (3, 4, 5)  # RTL, Land, Hold: fly on without sticks
# A stick-mode action (0-2) with no manual control: PX4 takes NAV_RCL_ACT's action instead (failsafe.cpp,
# manualControlLossFallbackAction; gcs_connection_loss_failsafe_mode), and where that is none (0) the last
# check, "the intended mode cannot run", gives Return. Seen on PX4 SITL with every default (NAV_RCL_ACT 2):
# AUTO.RTL 1.05 s after the last setpoint.
PX4_RCL_ACTIONS = {0: "RTL", 1: "LOITER", 2: "RTL", 3: "LAND", 4: "RTL", 5: "DISARM", 6: "DISARM"}
PX4_RCL_EXCEPT_OFFBOARD = 4  # COM_RCL_EXCEPT bit 2: RC loss ignored in Offboard
AP_GUID_OPTIONS_THRUST = 8  # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not climb rate
STICK_MODES = {"px4": ("POSCTL", "ALTCTL", "STABILIZED"), "ardupilot": ("LOITER", "ALT_HOLD", "STABILIZE")}


@dataclass(frozen=True, slots=True)
class FlavourSpec:
    name: FlavourName
    autopilot: int
    modes: tuple[Mode, ...]
    boot_mode: str
    level_mode: str  # the level-hold fallback mode
    external_mode: str  # where attitude setpoints are flown: OFFBOARD / GUIDED_NOGPS
    hold_modes: tuple[str, ...]  # hand-back, in order of preference: need no pilot input
    hover_param: str  # the autopilot's hover-thrust parameter
    loss_timeout_param: str  # how long the autopilot waits for a setpoint before its own failsafe

    def set_mode_params(self, mode: Mode) -> tuple[float, float, float]:
        """param1..3 of MAV_CMD_DO_SET_MODE that select ``mode``."""
        custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.name == "px4":
            return custom, float((mode.custom_mode >> 16) & 0xFF), float((mode.custom_mode >> 24) & 0xFF)
        return custom, float(mode.custom_mode), 0.0

    def mode_by_name(self, name: str) -> Mode | None:
        return next((m for m in self.modes if m.name == name), None)

    def mode_by_custom(self, custom_mode: int) -> Mode | None:
        if self.name == "px4":
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            for m in self.modes:
                if (m.custom_mode >> 16) & 0xFF == main and (main != 4 or (m.custom_mode >> 24) & 0xFF == sub):
                    return m
            return None
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)

    def base_mode(self, mode: Mode, armed: bool) -> int:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode.behaviour is Behaviour.EXTERNAL:
            flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            if self.name == "px4":
                flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return int(flags)

    def classify_setpoint(self, type_mask: int) -> Literal["attitude", "rates", "thrust"] | None:
        """What a SET_ATTITUDE_TARGET with this type_mask commands, or None if the autopilot drops it.

        ArduPilot Copter follows only 0, 7 (quaternion + thrust), 128 (body rates + thrust) and 135;
        throttle-ignore, partial rate masks and thrust_body make it drop the target. PX4 follows
        the quaternion when bit 7 is clear, otherwise body rates if roll and pitch rates are used;
        it accepts thrust_body (bit 5) in place of the scalar thrust. "thrust" (ArduPilot's 135):
        only the thrust is updated, the attitude target is kept.
        """
        ignore_att = bool(type_mask & 128)
        if self.name == "ardupilot":
            if type_mask not in (0, 7, 128, 135):
                return None
            return {0: "attitude", 7: "attitude", 128: "rates", 135: "thrust"}[type_mask]  # type: ignore[return-value]
        if type_mask & ~0b11100111:
            return None  # bits 3 and 4 are reserved
        if not ignore_att:
            return "attitude"
        if type_mask & 0b011:
            return None  # rates mode needs roll and pitch rates
        return "rates"

    def proof_of_life(self, type_mask: int) -> bool:
        """PX4 (2026): a setpoint with throttle ignored and no thrust_body does not keep offboard alive."""
        return not (self.name == "px4" and type_mask & 64 and not type_mask & 32)


def flavour_spec(name: str) -> FlavourSpec:
    if name == "px4":
        return FlavourSpec(
            "px4",
            mavlink.MAV_AUTOPILOT_PX4,
            _PX4_MODES,
            boot_mode="POSCTL",
            level_mode="ALTCTL",
            external_mode="OFFBOARD",
            hold_modes=("LOITER",),
            hover_param="MPC_THR_HOVER",
            loss_timeout_param="COM_OF_LOSS_T",
        )
    if name == "ardupilot":
        return FlavourSpec(
            "ardupilot",
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            _AP_MODES,
            boot_mode="STABILIZE",
            level_mode="ALT_HOLD",
            external_mode="GUIDED_NOGPS",
            hold_modes=("BRAKE", "GUIDED"),
            hover_param="MOT_THST_HOVER",
            loss_timeout_param="GUID_TIMEOUT",
        )
    raise ValueError(f"unknown flavour {name!r}: use px4 or ardupilot")


def flavour_for_autopilot(autopilot: int) -> FlavourSpec:
    """The flavour a HEARTBEAT's ``autopilot`` field names (PX4, else ArduPilot's conventions)."""
    return flavour_spec("px4" if autopilot == mavlink.MAV_AUTOPILOT_PX4 else "ardupilot")

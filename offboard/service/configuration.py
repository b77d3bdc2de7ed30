"""Step 2 of the flight service: check the vehicle's configuration before flying it, refused unless
``configure`` sets what is wrong (printing old -> new).

PX4: the offboard-loss failsafe must fire without a pilot (COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_RCL_EXCEPT).
ArduPilot: GUID_TIMEOUT ≤ 1 s. Copter keeps flying the last attitude target that long after our stream stops
before it levels (staying in the guided mode): real ArduCopter SITL at the default 3 s yawed 166° and rolled
to 24° on the last body-rate target before levelling (tests/data/sitl/ap_failsafe_guided).
"""

from __future__ import annotations

import logging

from offboard.errors import ConfigurationError, LinkTimeoutError, ParamRefusedError
from offboard.link.flavours import PX4_LOSS_ACTIONS_WITHOUT_PILOT, PX4_RCL_EXCEPT_OFFBOARD, FlavourSpec
from offboard.link.session import AutopilotSession
from offboard.service.handshake import read_param

__all__ = ["check_configuration"]

log = logging.getLogger("offboard.service.supervisor")  # the supervisor's steps log as it, as before the split


_NAMES = {"px4": "PX4", "ardupilot": "ArduPilot"}
AP_GUID_TIMEOUT_MAX_S = 1.0  # the longest ArduPilot may fly our last target after the stream stops
AP_GUID_TIMEOUT_SET_S = 0.5  # what --configure sets: 50 samples at 100 Hz, far above the link's jitter


async def check_configuration(s: AutopilotSession, spec: FlavourSpec, *, configure: bool) -> None:
    if spec.name == "px4":
        wanted = await _px4_wanted(s)
    else:
        timeout = await read_param(s, "GUID_TIMEOUT")
        log.info("ArduPilot GUID_TIMEOUT = %.1f s: without our setpoints it flies the last one that long, then "
                 "levels and holds", timeout)
        wanted = []
        if not 0.0 < timeout <= AP_GUID_TIMEOUT_MAX_S:
            wanted.append(("GUID_TIMEOUT", timeout, AP_GUID_TIMEOUT_SET_S,
                           f"ArduPilot flies our last target for GUID_TIMEOUT after the stream stops: at most "
                           f"{AP_GUID_TIMEOUT_MAX_S:g} s"))
    if not wanted:
        return
    if not configure:
        lines = "; ".join(f"{n} = {old:g} (set {new:g}: {why})" for n, old, new, why in wanted)
        raise ConfigurationError(
            f"unsafe {_NAMES.get(spec.name, spec.name)} configuration: {lines}. "
            "Run with --configure to set them."
        )
    for name, old, new, _ in wanted:
        try:
            # a set is idempotent and happens once, on the ground: 5 tries, not the per-request 3 — over a link
            # losing 5 % each way (tests/service/test_faults.py) 3 tries once missed COM_RCL_EXCEPT (2026-12-22)
            got = await s.set_param(name, new, retries=5)
        except (ParamRefusedError, LinkTimeoutError) as exc:
            raise ConfigurationError(f"could not set {name} to {new:g}: {exc}") from None
        print(f"configured {name}: {old:g} -> {got:g}", flush=True)


async def _px4_wanted(s: AutopilotSession) -> list[tuple[str, float, float, str]]:
    loss_t = await read_param(s, "COM_OF_LOSS_T")
    action = int(await read_param(s, "COM_OBL_RC_ACT"))
    rcl = int(await read_param(s, "COM_RCL_EXCEPT"))
    wanted: list[tuple[str, float, float, str]] = []
    if not 0.0 < loss_t <= 2.0:
        wanted.append(("COM_OF_LOSS_T", loss_t, 1.0, "the offboard-loss failsafe must fire within 2 s"))
    if action not in PX4_LOSS_ACTIONS_WITHOUT_PILOT:
        wanted.append(
            ("COM_OBL_RC_ACT", action, 5, "the offboard-loss action must hold where the vehicle is without a "
             "pilot: 5 Hold (3 Return, 4 Land also fly alone); 0-2 are stick modes — with RC they hand the "
             "sticks to the pilot, without RC PX4 takes NAV_RCL_ACT's action (default Return); 6-7 stop the "
             "motors")
        )
    if not rcl & PX4_RCL_EXCEPT_OFFBOARD:
        wanted.append(
            ("COM_RCL_EXCEPT", rcl, rcl | PX4_RCL_EXCEPT_OFFBOARD,
             "bit 2 (Offboard) must be set, or losing RC takes the vehicle out of OFFBOARD to NAV_RCL_ACT's "
             "action: the offboard-loss failsafe is the one that watches this service")
        )
    if not wanted:
        log.info(
            "PX4 failsafe: COM_OF_LOSS_T %.2f s, COM_OBL_RC_ACT %d, COM_RCL_EXCEPT %d: ok", loss_t, action, rcl
        )
    return wanted

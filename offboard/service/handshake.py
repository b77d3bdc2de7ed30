"""Step 1 of the flight service, the handshake: meet the vehicle (its HEARTBEAT, flavour, hover thrust and
thrust convention) and ask it for the streams the loop flies on (SET_MESSAGE_INTERVAL, checked; ArduPilot
sends nothing until asked). Also the parameter read and the command-result name the later steps share."""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Any

from offboard.control.params import ParamSet
from offboard.errors import ConfigurationError, LinkError, LinkTimeoutError
from offboard.link.flavours import AP_GUID_OPTIONS_THRUST, FlavourSpec, flavour_for_autopilot
from offboard.link.mavlink import mavlink
from offboard.link.session import AutopilotSession
from offboard.service.run_config import RunConfig
from offboard.service.vertical import ThrustConvention, VerticalLoop

__all__ = ["POSITION_RATE_HZ", "meet_vehicle", "read_param", "request_stream", "result_name"]

log = logging.getLogger("offboard.service.supervisor")  # the supervisor's steps log as it, as before the split
M = mavlink

POSITION_RATE_HZ = 20.0


def result_name(result: int) -> str:
    """DENIED, TEMPORARILY_REJECTED, … (or "no answer")."""
    names = M.enums["MAV_RESULT"]
    return names[result].name.removeprefix("MAV_RESULT_") if result in names else "no answer"


async def meet_vehicle(s: AutopilotSession, config: RunConfig, pset: ParamSet) -> tuple[FlavourSpec, VerticalLoop]:
    """Wait for the autopilot's HEARTBEAT (adopting its system id) and learn what the loop needs of it: the
    flavour, whether it takes ``--output actuator``, its hover thrust and what the thrust field means."""
    hb = await s.wait_heartbeat(config.wait_s)
    spec = flavour_for_autopilot(int(hb.autopilot))
    log.info(
        "vehicle: %s, system %d, mode %s, %s", spec.name.upper(), s.target[0], s.mode,
        "armed" if s.armed else "disarmed",
    )
    if config.output == "actuator" and not await _takes_actuator_targets(s):
        raise ConfigurationError(
            "--output actuator needs an autopilot that takes SET_ACTUATOR_CONTROL_TARGET (the bundled "
            "sim-bridge); PX4 removed it in v1.14 and ArduPilot never had it: use --output rates or attitude"
        )
    hover = await _hover_thrust(s, spec)
    convention: ThrustConvention = "thrust"
    if spec.name == "ardupilot":
        opts = int(await read_param(s, "GUID_OPTIONS"))
        convention = "thrust" if opts & AP_GUID_OPTIONS_THRUST else "climb_rate"
        log.info("ArduPilot GUID_OPTIONS = %d: the thrust field is %s", opts, convention.replace("_", " "))
    return spec, VerticalLoop(hover, convention)


async def _takes_actuator_targets(s: AutopilotSession) -> bool:
    try:
        await s.get_param("SIM_U_MAX", timeout=0.5, retries=2)
    except LinkTimeoutError:
        return False
    return True


async def read_param(s: AutopilotSession, name: str) -> float:
    try:
        return await s.get_param(name, timeout=1.0, retries=4)
    except LinkTimeoutError:
        raise LinkError(f"the autopilot did not answer a read of {name}") from None


async def _hover_thrust(s: AutopilotSession, spec: FlavourSpec) -> float:
    name = spec.hover_param
    try:
        hover = await s.get_param(name, timeout=1.0, retries=3)
    except LinkTimeoutError:
        log.warning("no %s from the autopilot: hover thrust 0.5 until the vertical loop finds it", name)
        return 0.5
    if not (math.isfinite(hover) and 0.1 <= hover <= 0.9):
        log.warning("%s = %g is not a usable hover thrust: 0.5 instead", name, hover)
        return 0.5
    log.info("hover thrust %s = %.3f (the vertical loop's integrator corrects it)", name, hover)
    return hover


BRIDGE_UID_PREFIX = 0x53494D  # "SIM": the bundled sim-bridge's AUTOPILOT_VERSION.uid (sim_bridge/telemetry.py)


async def is_bundled_bridge(s: AutopilotSession, timeout_s: float = 1.0) -> bool:
    """True if the autopilot's AUTOPILOT_VERSION says it is our sim-bridge (asked with MAV_CMD_REQUEST_MESSAGE);
    False for anything else, a real PX4 or ArduPilot, or no answer within ``timeout_s``."""
    got: asyncio.Future[int] = asyncio.get_running_loop().create_future()

    def on_version(msg: Any) -> None:
        if not got.done():
            got.set_result(int(msg.uid))

    unsubscribe = s.subscribe("AUTOPILOT_VERSION", on_version)
    try:
        s.send_to_autopilot(M.MAVLink_command_long_message(
            *s.target, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
        uid = await asyncio.wait_for(got, timeout_s)
    except TimeoutError:
        return False
    finally:
        unsubscribe()
    return uid >> 40 == BRIDGE_UID_PREFIX


async def request_stream(
    s: AutopilotSession, spec: FlavourSpec | None, msgid: int, rate_hz: float, *, required: bool
) -> None:
    name = M.mavlink_map[msgid].msgname if hasattr(M, "mavlink_map") else str(msgid)
    try:
        result = await s.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / rate_hz, timeout=1.0, retries=3)
    except LinkTimeoutError:
        result = -1
    if result == M.MAV_RESULT_ACCEPTED:
        log.info("asked for %s at %g Hz", name, rate_hz)
        return
    result_text = result_name(result)
    if spec is not None and spec.name == "ardupilot":  # older firmware: the data-stream groups
        stream = M.MAV_DATA_STREAM_EXTRA1 if msgid == M.MAVLINK_MSG_ID_ATTITUDE else M.MAV_DATA_STREAM_POSITION
        s.send_to_autopilot(M.MAVLink_request_data_stream_message(*s.target, stream, round(rate_hz), 1))
        log.info("SET_MESSAGE_INTERVAL for %s answered %s: asked with REQUEST_DATA_STREAM", name, result_text)
        return
    (log.warning if required else log.info)("SET_MESSAGE_INTERVAL for %s answered %s", name, result_text)

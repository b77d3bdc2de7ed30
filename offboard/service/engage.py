"""Step 4 of the flight service with ``engage``: keep a setpoint stream through the switch, switch the
vehicle to its external mode (OFFBOARD / GUIDED_NOGPS) confirmed from HEARTBEAT, optionally arm — retried
until the autopilot is ready — and take off (PX4 climbs in OFFBOARD; ArduPilot takes off in GUIDED first).
Also the mode switch the hand-back uses."""

from __future__ import annotations

import asyncio
import contextlib
import math
import time

from offboard.errors import ArmError, CommandRejectedError, EngageError, LinkTimeoutError, TakeoffError, UsageError
from offboard.link.flavours import FlavourSpec
from offboard.link.mavlink import mavlink
from offboard.link.session import AutopilotSession
from offboard.service.flight import FlightLoop
from offboard.service.handshake import result_name
from offboard.service.run_config import RunConfig

__all__ = ["arm", "engage", "set_mode"]

M = mavlink
AIRBORNE_M = 1.0  # armed and this far above the estimator's origin: flying already, no take-off
POSITION_WAIT_S = 10.0  # how long a take-off waits for the first altitude estimate after arming


async def set_mode(s: AutopilotSession, spec: FlavourSpec, name: str, timeout_s: float) -> None:
    """Ask for mode ``name`` until HEARTBEAT shows it (never trust the ACK alone)."""
    mode = spec.mode_by_name(name)
    if mode is None:
        raise UsageError(f"{spec.name} has no mode {name}")
    deadline = time.monotonic() + timeout_s
    last = "no answer"
    while s.mode != name:
        if time.monotonic() > deadline:
            raise EngageError(f"the vehicle did not enter {name} (still {s.mode}; last answer: {last})")
        try:
            result = await s.command(M.MAV_CMD_DO_SET_MODE, *spec.set_mode_params(mode), timeout=0.5, retries=1)
            last = result_name(result)
        except LinkTimeoutError:
            pass
        s.send_to_autopilot(
            M.MAVLink_command_long_message(*s.target, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        )
        with contextlib.suppress(LinkTimeoutError):
            await s.wait_until(lambda: s.mode == name, min(0.6, max(0.05, deadline - time.monotonic())), name)


async def arm(s: AutopilotSession, timeout_s: float) -> None:
    t0 = time.monotonic()
    last = ""
    next_report = 0.0
    while not s.armed:
        waited = time.monotonic() - t0
        if waited > timeout_s:
            raise ArmError(f"the vehicle refused to arm for {timeout_s:g} s (last: {last})")
        seen = s.statustext_count
        try:
            result = await s.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0, retries=2)
        except LinkTimeoutError:
            result = -1
        if result == M.MAV_RESULT_ACCEPTED:
            with contextlib.suppress(LinkTimeoutError):
                await s.wait_until(lambda: s.armed, 3.0, "armed")
            continue
        await asyncio.sleep(0.2)  # the autopilot says why in a STATUSTEXT around its ACK
        why = s.statustexts[-1] if s.statustext_count > seen else ""
        last = f"{result_name(result)}{': ' + why if why else ''}"
        if waited >= next_report:
            print(f"arming: {last}; retrying until the vehicle is ready ({waited:.0f} s)", flush=True)
            next_report = waited + 5.0
        await asyncio.sleep(0.8)
    print(f"armed after {time.monotonic() - t0:.1f} s", flush=True)


async def engage(
    s: AutopilotSession, spec: FlavourSpec, loop: FlightLoop, cfg: RunConfig, stop: asyncio.Event
) -> float | None:
    """Switch, arm, take off; the altitude to climb to in control (PX4 ``takeoff``), else None. The caller
    takes control then."""
    if spec.name == "ardupilot" and cfg.takeoff_m is not None:
        await _ardupilot_takeoff(s, spec, loop, cfg, cfg.takeoff_m, stop)  # no attitude targets meanwhile: they end it
    loop.standby_enabled = True  # keep a setpoint stream through the switch, whatever the flavour
    await asyncio.sleep(max(0.0, 1.0 - loop.clock.window_s))  # ≥ 1 s of setpoints before the switch
    await set_mode(s, spec, spec.external_mode, cfg.mode_timeout_s)
    print(f"in {spec.external_mode}", flush=True)
    if cfg.arm:
        await arm(s, cfg.arm_timeout_s)
    if not s.armed:
        raise ArmError("the vehicle is disarmed: add --arm, or arm it first")
    climb = None
    if spec.name == "px4" and cfg.takeoff_m is not None:
        alt = loop.vertical.altitude_m
        if not math.isfinite(alt):
            raise TakeoffError("no LOCAL_POSITION_NED: cannot climb without an altitude estimate")
        climb = alt + cfg.takeoff_m
        print(f"taking off to {cfg.takeoff_m:g} m in {spec.external_mode}", flush=True)
    return climb


async def _ardupilot_takeoff(
    s: AutopilotSession, spec: FlavourSpec, loop: FlightLoop, cfg: RunConfig, alt_m: float, stop: asyncio.Event
) -> None:
    alt = loop.vertical.altitude_m
    if s.armed and math.isfinite(alt) and alt > AIRBORNE_M:
        # ArduCopter refuses NAV_TAKEOFF in the air (MAV_RESULT_FAILED: seen on SITL after `offboard identify`
        # handed back to BRAKE at 10 m); the vehicle is where a take-off would have left it
        print(f"already airborne at {alt:.1f} m: no GUIDED take-off", flush=True)
        return
    await set_mode(s, spec, "GUIDED", cfg.mode_timeout_s)
    await arm(s, cfg.arm_timeout_s)
    deadline = time.monotonic() + POSITION_WAIT_S  # its EKF may set the origin only now
    while not math.isfinite(loop.vertical.altitude_m) and time.monotonic() < deadline:
        await asyncio.sleep(0.1)
    ground = loop.vertical.altitude_m
    if not math.isfinite(ground):
        raise TakeoffError(
            f"no LOCAL_POSITION_NED within {POSITION_WAIT_S:g} s of arming: ArduPilot's GUIDED take-off needs a "
            "position estimate"
        )
    try:
        await s.command_ok(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m, timeout=1.0)
    except (CommandRejectedError, LinkTimeoutError) as exc:
        raise TakeoffError(f"GUIDED take-off refused: {exc}") from None
    print(f"taking off to {alt_m:g} m in GUIDED", flush=True)
    deadline = time.monotonic() + 20.0 + 2.0 * alt_m
    while loop.vertical.altitude_m < ground + alt_m - 0.5:
        if time.monotonic() > deadline or stop.is_set():
            raise TakeoffError(f"take-off stopped at {loop.vertical.altitude_m - ground:.1f} m of {alt_m:g}")
        await asyncio.sleep(0.1)

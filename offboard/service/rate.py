"""The rate flown: step 3 of the flight service measures the ATTITUDE rate actually delivered (from
time_boot_ms) and carries the design to it, or refuses; a live CTL_RATE_HZ change (while not in control)
asks for a new rate, measures it and carries the design there, or goes back to the old one."""

from __future__ import annotations

import asyncio
import logging
import time

from offboard.control.params import ParamSet
from offboard.errors import EngageError, LinkError
from offboard.link.flavours import FlavourSpec
from offboard.link.mavlink import mavlink
from offboard.link.params import ParamError
from offboard.link.session import AutopilotSession
from offboard.service.flight import FlightLoop
from offboard.service.handshake import request_stream
from offboard.service.live import LiveParams
from offboard.service.modes import flight_controller
from offboard.service.presets import flavour_presets
from offboard.service.run_config import RunConfig

__all__ = ["MAX_RATE_HZ", "MIN_RATE_HZ", "change_rate", "measure_rate_and_carry_design"]

log = logging.getLogger("offboard.service.supervisor")  # the supervisor's steps log as it, as before the split
M = mavlink

MIN_RATE_HZ = 20.0
MAX_RATE_HZ = 1000.0
RATE_TOLERANCE = 0.05  # re-discretize when the measured rate is this far from the design's


async def measure_rate_and_carry_design(loop: FlightLoop, pset: ParamSet, config: RunConfig,
                                        flavour: str) -> float:
    """The rate measured over ≥ 1 s of ATTITUDE; the loop's design carried to it if it is not the design's."""
    deadline = time.monotonic() + 5.0
    while loop.clock.window_s < 1.0:
        if time.monotonic() > deadline:
            raise LinkError(
                f"ATTITUDE stream: {loop.stats.samples} samples in 5 s "
                "(the autopilot does not stream ATTITUDE; is this its offboard/companion link?)"
            )
        await asyncio.sleep(0.05)
    rate = loop.clock.rate_hz
    assert rate is not None
    asked = config.rate_hz or 1.0 / pset.ts_s
    log.info("ATTITUDE at %.1f Hz (asked %.0f Hz), from time_boot_ms", rate, asked)
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise EngageError(
            f"ATTITUDE arrives at {rate:.1f} Hz: this service flies {MIN_RATE_HZ:g}-{MAX_RATE_HZ:g} Hz"
        )
    slower_preset = _preset_for_slower_stream(pset, config, rate, flavour)
    if slower_preset is not None:
        raise EngageError(
            f"ATTITUDE arrives at {rate:.1f} Hz, and {pset.name} is designed and checked at {1.0 / pset.ts_s:.0f} Hz: "
            f"this link flies --rate {slower_preset[0]:g} ({slower_preset[1]}) or a file identified at its rate"
        )
    if abs(rate * loop.controller.ts_s - 1.0) > RATE_TOLERANCE:
        setup, ctl = flight_controller(pset, config.output, 1.0 / rate, loop.vertical.hover_thrust,
                                       law=config.law, p_gain=loop.controller.p_gain,
                                       ndo=loop.controller.disturbance == "ndo")
        loop.replace_controller(setup, ctl)
    if not loop.vertical.has_position((loop.clock.last_ms or 0) / 1000.0):  # the watch says when one arrives
        print("no LOCAL_POSITION_NED yet: hover thrust, tilt-compensated, until one arrives", flush=True)
    ts, stated = loop.controller.ts_s, pset.design_spec.ts_s
    name = pset.name
    if abs(ts / stated - 1.0) > 1e-9:
        log.info(
            "design carried to the rate flown: T = %.2f ms (%s, stated at %.2f ms)",
            1000.0 * ts, name, 1000.0 * stated,
        )
    else:
        log.info("design flown at its own T = %.2f ms (%s)", 1000.0 * ts, name)
    return rate


def _preset_for_slower_stream(pset: ParamSet, config: RunConfig, rate: float,
                              flavour: str | None) -> tuple[float, str] | None:
    """Without --params, a flavour preset is not carried to a stream much slower than the rate its margins were
    checked at when a preset for a slower rate is shipped (D20): that one, (its rate, its name); else None."""
    if not config.flavour_preset or flavour is None or rate * pset.ts_s > 1.0 - RATE_TOLERANCE:
        return None
    presets = flavour_presets(config.output, flavour)
    slower = [hz for hz in presets if hz <= rate * (1.0 + RATE_TOLERANCE)]
    if pset.name not in presets.values() or not slower:
        return None
    return max(slower), presets[max(slower)]


async def change_rate(
    s: AutopilotSession, spec: FlavourSpec | None, loop: FlightLoop, live: LiveParams, hz: float,
    current_hz: float | None, pset: ParamSet, config: RunConfig,
) -> float | None:
    """CTL_RATE_HZ set while not in control: ask the stream for ``hz``, measure what comes, carry the
    design there (continuous poles kept, as at start-up) and serve the carried table. The rate now flown,
    or None if refused (the stream and the table back at ``current_hz``); a flavour preset is refused a much
    slower rate as at start-up (D20)."""
    await request_stream(s, spec, M.MAVLINK_MSG_ID_ATTITUDE, hz, required=False)
    loop.clock.restart_window()
    await asyncio.sleep(1.3)
    rate = loop.clock.rate_hz
    why = None
    if rate is None or not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        why = f"ATTITUDE came at {rate or 0:.1f} Hz"
    elif loop.in_control:
        why = "engaged meanwhile"
    elif (slower := _preset_for_slower_stream(pset, config, rate, spec.name if spec else None)) is not None:
        why = (f"{pset.name} is designed and checked at {1.0 / pset.ts_s:.0f} Hz; at {slower[0]:g} Hz restart "
               f"with --rate {slower[0]:g} ({slower[1]})")
    if why is None:
        assert rate is not None
        try:
            tuner = live.tuner.carried_to(rate)
            applied = tuner.build(tuner.flown)
        except ParamError as exc:
            why = str(exc)
    if why is not None or rate is None:
        old = current_hz or hz
        await request_stream(s, spec, M.MAVLINK_MSG_ID_ATTITUDE, old, required=False)
        live.tuner.table.store("CTL_RATE_HZ", old)
        live.tuner.flown_store("CTL_RATE_HZ", old)
        live.server.announce("CTL_RATE_HZ")
        live.server.statustext(f"CTL_RATE_HZ {hz:g} refused: {why}; back to {old:.0f} Hz")
        print(f"rate change to {hz:g} Hz refused: {why}", flush=True)
        return None
    loop.replace_controller(applied.setup, applied.fresh())
    live.replace_tuner(tuner)
    msg = f"rate changed: ATTITUDE at {rate:.1f} Hz, design carried to T = {1000.0 / rate:.2f} ms"
    print(msg, flush=True)
    log.info(msg)
    return rate

"""Step 5 of the flight service, what the watch does besides watching (the loop itself is the supervisor's):
hand the vehicle back to a hold mode that needs no pilot (PX4 Hold; ArduPilot BRAKE, else GUIDED), confirmed
from HEARTBEAT — it never disarms — and the periodic status line."""

from __future__ import annotations

import logging
import math

from offboard.errors import EngageError
from offboard.link.flavours import FlavourSpec
from offboard.link.session import AutopilotSession
from offboard.service.engage import set_mode
from offboard.service.flight import FlightLoop

__all__ = ["hand_back", "log_status"]

log = logging.getLogger("offboard.service.supervisor")  # the supervisor's steps log as it, as before the split


async def hand_back(
    s: AutopilotSession, spec: FlavourSpec, loop: FlightLoop, reason: str, hold_mode: str | None
) -> bool:
    """Level setpoints while switching to a hold mode (``hold_mode``, else the flavour's); True once
    HEARTBEAT confirms one."""
    print(f"handing back: {reason}", flush=True)
    loop.release()
    loop.standby_enabled = True
    modes = (hold_mode,) if hold_mode else spec.hold_modes
    budget = 4.0 / len(modes)
    confirmed = None
    for name in modes:
        try:
            await set_mode(s, spec, name, budget)
            confirmed = name
            break
        except EngageError as exc:
            log.warning("hand-back: %s", exc)
    loop.standby_enabled = spec.name == "px4"
    if confirmed is None:
        print("hand-back: no hold mode confirmed; the autopilot's offboard-loss failsafe takes over", flush=True)
        return False
    print(f"handed back: the vehicle is in {confirmed}{', armed' if s.armed else ''}", flush=True)
    return True


def _dropped(n: int | None) -> str:
    """The status line's note of datagrams the kernel dropped at our socket (none where it does not say)."""
    return "" if n is None else f"; {n} dropped unread by the kernel"


def log_status(loop: FlightLoop, session: AutopilotSession) -> None:
    st = loop.stats
    link = session.link
    rms, peak = loop.oscillation.report()  # since the last status line, every axis
    rate = loop.clock.rate_hz
    log.info(
        "%s; %s; ATTITUDE %.1f Hz; %d samples (%d in control, %d standby, %d invalid, %d gaps, "
        "%d early, %d late or doubled); step ≤ %.2f ms; error RMS/peak roll %.2f/%.2f°, pitch %.2f/%.2f°, "
        "yaw %.2f/%.2f°; frames refused: %d malformed, %d signing, %d sysid, %d second address%s",
        "in control" if loop.in_control else "standby",
        session.mode,
        rate or 0.0,
        st.samples,
        st.controlled,
        st.standby,
        st.invalid,
        st.gaps,
        st.early,
        st.ignored,
        st.max_latency_s * 1000.0,
        *(math.degrees(x) for pair in zip(rms, peak, strict=True) for x in pair),
        link.parse_errors,
        link.signing_refused,
        link.sysid_refused,
        link.route_conflicts,
        _dropped(link.socket_drops),
    )

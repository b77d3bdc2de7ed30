"""What `offboard run` (and `offboard identify`, which flies through it) was asked to do: the supervisor's
configuration, validated by the CLI."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from offboard.control.controller import Law
from offboard.control.model import Vec3
from offboard.link.security import LinkSecurity
from offboard.service.flight import Envelope
from offboard.service.reference import Reference

__all__ = ["RunConfig"]


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything `offboard run` was asked to do (validated by the CLI)."""

    connect: str = "udpin:127.0.0.1:14540"
    output: str = "rates"
    rate_hz: float | None = None  # None: the design's own sample rate
    engage: bool = False
    arm: bool = False
    takeoff_m: float | None = None
    configure: bool = False
    axes: tuple[bool, bool, bool] = (True, True, True)
    reference: Reference = field(default_factory=Reference)
    hold_mode: str | None = None  # None: the flavour's hold modes (no pilot input needed)
    envelope: Envelope = field(default_factory=Envelope)
    stale_s: float = 0.5
    wait_s: float = 30.0
    arm_timeout_s: float = 120.0
    mode_timeout_s: float = 5.0
    status_interval_s: float = 5.0
    telemetry_hz: float = 10.0  # controller internals on the wire (NAMED_VALUE_FLOAT, DEBUG_FLOAT_ARRAY)
    telemetry_names: tuple[str, ...] = ("DHAT", "ERR")  # which also go out as NAMED_VALUE_FLOAT
    tune_state: Path | None = None  # where tuned values go for a shipped preset (None: the default)
    resume_params: bool = False  # apply the tuned values stored at the last run
    persist: bool = True  # write accepted changes (live tuning) to the parameter or state file
    tlog: Path | None = None  # flight record of every frame sent and received
    mqtt: str | None = None  # mqtt://HOST:PORT: JSON telemetry per vehicle sysid
    mqtt_reference: bool = False  # take reference offsets from offboard/SYSID/reference
    security: LinkSecurity = field(default_factory=LinkSecurity)  # signing key, sysid allowlist
    law: Law = "paper"  # the paper's controller, or a baseline flown the same way (offboard.control.baseline)
    p_gain: Vec3 | None = None  # the P law's gain per axis, 1/s (None: the rule, on the loop of the set flown)
    ndo: bool = True  # False: the law with d̂ = 0 from the start (NDO_ON = 0), "ours without the observer"
    flavour_preset: bool = False  # no --params: fly the autopilot's own preset once it is known
    attitude_filter_s: float | None = None  # --attitude-filter-s, over the set's (kept for a preset chosen later)


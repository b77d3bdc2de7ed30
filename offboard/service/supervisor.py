"""The flight service around the per-sample loop: handshake, configuration check, engage or attach,
mode and arm watch, deadman, hand-back — for real PX4 and ArduPilot (shared/design/notes.md §2).

A careful pilot's order of things:

1. **Handshake.** Wait for the autopilot's HEARTBEAT, adopt its system id (the service is component
   191 of the vehicle), ask for ATTITUDE at the control rate (SET_MESSAGE_INTERVAL, checked;
   ArduPilot sends nothing until asked) and LOCAL_POSITION_NED for the vertical loop, and answer
   the stream at once (PX4: standby setpoints from the first sample, since PX4 refuses OFFBOARD
   without a stream).
2. **Check the vehicle.** PX4: the offboard-loss failsafe must fire without a pilot
   (COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_RCL_EXCEPT); ArduPilot: GUID_OPTIONS decides whether the
   thrust field is thrust or a climb rate (both are flown). ``configure`` sets what is needed.
3. **Measure the rate** actually delivered (from time_boot_ms) and carry the design to it, or refuse.
4. **Engage** (``engage``: stream, switch mode, confirm from HEARTBEAT, optionally arm — retried
   until the autopilot is ready — and take off) or **attach** (the default: take over bumplessly
   whenever a pilot puts the vehicle in OFFBOARD / GUIDED_NOGPS, armed; release when it leaves).
5. **Watch**: a stale ATTITUDE stream, a trip from the loop (envelope, divergence, exception) or a
   stop request hands the vehicle back to a hold mode that needs no pilot (PX4 Hold; ArduPilot
   BRAKE, else GUIDED), confirmed from HEARTBEAT. It never disarms. After an automatic hand-back it
   does not take control again until the vehicle has left the external mode and come back.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path

from offboard.control.controller import AttitudeController
from offboard.control.params import ParamSet
from offboard.errors import (
    ArmError,
    CommandRejectedError,
    ConfigurationError,
    EngageError,
    HandBackError,
    IdentificationError,
    LinkError,
    LinkTimeoutError,
    ParamRefusedError,
    TakeoffError,
    UsageError,
)
from offboard.link.flavours import (
    AP_GUID_OPTIONS_THRUST,
    PX4_LOSS_ACTIONS_WITHOUT_PILOT,
    PX4_RCL_EXCEPT_OFFBOARD,
    FlavourSpec,
    flavour_for_autopilot,
)
from offboard.link.mavlink import mavlink
from offboard.link.params import ParamError
from offboard.link.security import LinkSecurity
from offboard.link.session import AutopilotSession
from offboard.link.tlog import TlogWriter
from offboard.service.flight import Envelope, FlightLoop
from offboard.service.live import LiveParams
from offboard.service.modes import OutputSetup, flight_controller
from offboard.service.mqtt import MqttLink
from offboard.service.param_store import TuneStore
from offboard.service.reference import Reference
from offboard.service.telemetry import Telemetry
from offboard.service.tuning import Applied, Tuner
from offboard.service.vertical import ThrustConvention, VerticalLoop

__all__ = ["RunConfig", "Supervisor"]

log = logging.getLogger(__name__)
M = mavlink

MIN_RATE_HZ = 20.0
MAX_RATE_HZ = 1000.0
RATE_TOLERANCE = 0.05  # re-discretize when the measured rate is this far from the design's
POSITION_RATE_HZ = 20.0


POSITION_WAIT_S = 10.0  # how long a take-off waits for the first altitude estimate after arming


def _result_name(result: int) -> str:
    """DENIED, TEMPORARILY_REJECTED, … (or "no answer")."""
    names = M.enums["MAV_RESULT"]
    return names[result].name.removeprefix("MAV_RESULT_") if result in names else "no answer"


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


Mission = Callable[["Supervisor"], Awaitable[None]]


def _dropped(n: int | None) -> str:
    """The status line's note of datagrams the kernel dropped at our socket (none where it does not say)."""
    return "" if n is None else f"; {n} dropped unread by the kernel"


class Supervisor:
    def __init__(self, pset: ParamSet, config: RunConfig, mission: Mission | None = None) -> None:
        """``mission``: instead of flying until stopped, run it once in control, then hand back."""
        self.pset = pset
        self.config = config
        self.mission = mission
        self.session = AutopilotSession(config.connect, security=config.security)
        self.spec: FlavourSpec | None = None
        self.loop: FlightLoop | None = None
        self.measured_rate_hz: float | None = None
        self._positioned = False  # the vertical loop had an altitude estimate at the last look
        self._trip_event = asyncio.Event()
        self._trip_reason: str | None = None
        self._blocked = False  # after an automatic hand-back: wait for the pilot's next switch
        self._stop = asyncio.Event()
        self.watching = False  # in the watch phase: a stop request hands back instead of cancelling
        self.stale_s = config.stale_s  # live-tunable (STALE_S)
        self.live: LiveParams | None = None
        self.telemetry: Telemetry | None = None
        self.mqtt: MqttLink | None = None
        self._rate_task: asyncio.Task[None] | None = None

    # -- public ---------------------------------------------------------------------------
    def request_stop(self) -> None:
        self._stop.set()

    async def run(self) -> int:
        """Fly until :meth:`request_stop`; 0 after a clean hand-back or when never in control.

        One task group per vehicle: our heartbeat and the supervisor. The reader, the control loop
        and the sender are one path, the datagram callback (each ATTITUDE answered from the receive
        path, no timer between the two); a crash of either task ends the group, and the vehicle's
        own failsafe takes over from a silent companion.
        """
        tlog = TlogWriter(self.config.tlog) if self.config.tlog is not None else None
        if tlog is not None:
            self.session.link.recorder = tlog.record
        await self.session.open(heartbeats=False)
        try:
            async with asyncio.TaskGroup() as group:
                beat = group.create_task(self.session.heartbeat_loop(), name="heartbeat")
                fly = group.create_task(self._fly(), name="supervisor")
                fly.add_done_callback(lambda _t: beat.cancel())
            return fly.result()
        except BaseExceptionGroup as eg:  # one task failed: raise its error, not the group
            raise eg.exceptions[0] from None
        finally:
            await self.session.close()
            lk = self.session.link
            if lk.parse_errors or lk.signing_refused or lk.sysid_refused or lk.route_conflicts:
                print(f"frames refused: {lk.parse_errors} malformed, {lk.signing_refused} unsigned or wrongly signed, "
                      f"{lk.sysid_refused} from systems not allowed, {lk.route_conflicts} from a second address",
                      flush=True)
            if lk.socket_drops:
                print(f"socket: {lk.socket_drops} datagrams dropped by the kernel, unread (the machine or the service "
                      "did not keep up)", flush=True)
            if tlog is not None:
                tlog.close()
                print(f"flight record: {tlog.sent} frames sent, {tlog.received} received -> {tlog.path}", flush=True)

    async def _fly(self) -> int:
        unsub: list[object] = []
        try:
            await self._handshake(unsub)
            await self._check_configuration()
            await self._measure_rate_and_carry_design()
            self._start_live()
            persist = asyncio.create_task(self.live.persist_forever()) if self.live is not None else None
            mqtt_task = asyncio.create_task(self.mqtt.run(), name="mqtt") if self.mqtt is not None else None
            try:
                if self.config.engage:
                    await self._engage()
                if self.mission is None:
                    return await self._watch()
                return await self._run_mission(self.mission)
            finally:
                if mqtt_task is not None and self.mqtt is not None:
                    await self.mqtt.close(mqtt_task)
                if persist is not None:
                    persist.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await persist
                if self.live is not None:
                    await self.live.flush()
                    self.live.close()
        finally:
            for u in unsub:
                u()  # type: ignore[operator]

    async def _run_mission(self, mission: Mission) -> int:
        loop, s = self.loop, self.session
        assert loop is not None and self.spec is not None
        self.watching = True  # a stop request now ends the mission and hands back
        if not loop.in_control:
            print(f"waiting for the pilot to switch to {self.spec.external_mode}, armed", flush=True)
            while not (s.mode == self.spec.external_mode and s.armed):
                if self._stop.is_set():
                    return 0
                await asyncio.sleep(0.05)
            self._take_control()
        try:
            await mission(self)
        finally:
            if loop.in_control:
                await self._hand_back("done" if not self._stop.is_set() else "stop requested", automatic=False)
        return 0

    def mission_check(self) -> None:
        """For a mission's waits: raise if the vehicle was handed back, left the mode, or a stop was asked."""
        loop, s = self.loop, self.session
        assert loop is not None and self.spec is not None
        if self._stop.is_set():
            raise IdentificationError("stopped before the end")
        if self._trip_reason is not None:
            raise IdentificationError(f"cut short: {self._trip_reason}")
        if time.monotonic() - loop.last_sample_monotonic > self.config.stale_s:
            raise IdentificationError("cut short: ATTITUDE stream stale")
        if not (s.mode == self.spec.external_mode and s.armed):
            raise IdentificationError(f"cut short: the vehicle is in {s.mode}")

    # -- 1. handshake -----------------------------------------------------------------------
    async def _handshake(self, unsub: list[object]) -> None:
        s = self.session
        hb = await s.wait_heartbeat(self.config.wait_s)
        self.spec = spec = flavour_for_autopilot(int(hb.autopilot))
        log.info(
            "vehicle: %s, system %d, mode %s, %s", spec.name.upper(), s.target[0], s.mode,
            "armed" if s.armed else "disarmed",
        )
        if self.config.output == "actuator" and not await self._takes_actuator_targets():
            raise ConfigurationError(
                "--output actuator needs an autopilot that takes SET_ACTUATOR_CONTROL_TARGET (the bundled "
                "sim-bridge); PX4 removed it in v1.14 and ArduPilot never had it: use --output rates or attitude"
            )
        rate = self.config.rate_hz or 1.0 / self.pset.ts_s
        hover = await self._hover_thrust()
        convention: ThrustConvention = "thrust"
        if spec.name == "ardupilot":
            opts = int(await self._param("GUID_OPTIONS"))
            convention = "thrust" if opts & AP_GUID_OPTIONS_THRUST else "climb_rate"
            log.info("ArduPilot GUID_OPTIONS = %d: the thrust field is %s", opts, convention.replace("_", " "))
        self.loop = self._build_loop(1.0 / rate, VerticalLoop(hover, convention))
        unsub.append(s.subscribe_attitude(self.loop.on_sample))
        vertical = self.loop.vertical
        unsub.append(
            s.subscribe("LOCAL_POSITION_NED", lambda m: vertical.on_position(m.z, m.vz, m.time_boot_ms / 1000.0))
        )
        await self._request_stream(M.MAVLINK_MSG_ID_ATTITUDE, rate, required=True)
        await self._request_stream(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, POSITION_RATE_HZ, required=False)

    async def _takes_actuator_targets(self) -> bool:
        try:
            await self.session.get_param("SIM_U_MAX", timeout=0.5, retries=2)
        except LinkTimeoutError:
            return False
        return True

    async def _param(self, name: str) -> float:
        try:
            return await self.session.get_param(name, timeout=1.0, retries=4)
        except LinkTimeoutError:
            raise LinkError(f"the autopilot did not answer a read of {name}") from None

    async def _hover_thrust(self) -> float:
        assert self.spec is not None
        name = self.spec.hover_param
        try:
            hover = await self.session.get_param(name, timeout=1.0, retries=3)
        except LinkTimeoutError:
            log.warning("no %s from the autopilot: hover thrust 0.5 until the vertical loop finds it", name)
            return 0.5
        if not (math.isfinite(hover) and 0.1 <= hover <= 0.9):
            log.warning("%s = %g is not a usable hover thrust: 0.5 instead", name, hover)
            return 0.5
        log.info("hover thrust %s = %.3f (the vertical loop's integrator corrects it)", name, hover)
        return hover

    async def _request_stream(self, msgid: int, rate_hz: float, *, required: bool) -> None:
        s = self.session
        name = M.mavlink_map[msgid].msgname if hasattr(M, "mavlink_map") else str(msgid)
        try:
            result = await s.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / rate_hz, timeout=1.0, retries=3)
        except LinkTimeoutError:
            result = -1
        if result == M.MAV_RESULT_ACCEPTED:
            log.info("asked for %s at %g Hz", name, rate_hz)
            return
        result_text = _result_name(result)
        if self.spec is not None and self.spec.name == "ardupilot":  # older firmware: the data-stream groups
            stream = M.MAV_DATA_STREAM_EXTRA1 if msgid == M.MAVLINK_MSG_ID_ATTITUDE else M.MAV_DATA_STREAM_POSITION
            s.send_to_autopilot(M.MAVLink_request_data_stream_message(*s.target, stream, round(rate_hz), 1))
            log.info("SET_MESSAGE_INTERVAL for %s answered %s: asked with REQUEST_DATA_STREAM", name, result_text)
            return
        (log.warning if required else log.info)("SET_MESSAGE_INTERVAL for %s answered %s", name, result_text)

    # -- 2. configuration -------------------------------------------------------------------
    async def _check_configuration(self) -> None:
        assert self.spec is not None
        if self.spec.name != "px4":
            timeout = await self._param("GUID_TIMEOUT")
            log.info("ArduPilot GUID_TIMEOUT = %.1f s: without our setpoints it levels and holds", timeout)
            return
        loss_t = await self._param("COM_OF_LOSS_T")
        action = int(await self._param("COM_OBL_RC_ACT"))
        rcl = int(await self._param("COM_RCL_EXCEPT"))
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
            return
        if not self.config.configure:
            lines = "; ".join(f"{n} = {old:g} (set {new:g}: {why})" for n, old, new, why in wanted)
            raise ConfigurationError(f"unsafe PX4 configuration: {lines}. Run with --configure to set them.")
        for name, old, new, _ in wanted:
            try:
                got = await self.session.set_param(name, new)
            except (ParamRefusedError, LinkTimeoutError) as exc:
                raise ConfigurationError(f"could not set {name} to {new:g}: {exc}") from None
            print(f"configured {name}: {old:g} -> {got:g}", flush=True)

    # -- 3. rate and design -----------------------------------------------------------------
    def _build_setup(self, ts_s: float, hover: float) -> tuple[OutputSetup, AttitudeController]:
        return flight_controller(self.pset, self.config.output, ts_s, hover)

    def _build_loop(self, ts_s: float, vertical: VerticalLoop) -> FlightLoop:
        setup, ctl = self._build_setup(ts_s, vertical.hover_thrust)
        assert self.spec is not None
        return FlightLoop(
            setup,
            ctl,
            vertical,
            self.config.reference,
            send=self.session.send_to_autopilot,
            target=lambda: self.session.target,
            send_attitude_target=self.session.send_attitude_target,
            axes=self.config.axes,
            envelope=self.config.envelope,
            standby=self.spec.name == "px4",
            on_trip=self._on_trip,
            link_losses=lambda: self.session.target_lost,
        )

    async def _measure_rate_and_carry_design(self) -> None:
        loop = self.loop
        assert loop is not None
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
        self.measured_rate_hz = rate
        asked = self.config.rate_hz or 1.0 / self.pset.ts_s
        log.info("ATTITUDE at %.1f Hz (asked %.0f Hz), from time_boot_ms", rate, asked)
        if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
            raise EngageError(
                f"ATTITUDE arrives at {rate:.1f} Hz: this service flies {MIN_RATE_HZ:g}-{MAX_RATE_HZ:g} Hz"
            )
        if abs(rate * loop.controller.ts_s - 1.0) > RATE_TOLERANCE:
            setup, ctl = self._build_setup(1.0 / rate, loop.vertical.hover_thrust)
            loop.replace_controller(setup, ctl)
        self._positioned = loop.vertical.has_position((loop.clock.last_ms or 0) / 1000.0)
        if not self._positioned:
            print("no LOCAL_POSITION_NED yet: hover thrust, tilt-compensated, until one arrives", flush=True)
        ts, stated = loop.controller.ts_s, self.pset.design_spec.ts_s
        name = self.pset.name
        if abs(ts / stated - 1.0) > 1e-9:
            log.info(
                "design carried to the rate flown: T = %.2f ms (%s, stated at %.2f ms)",
                1000.0 * ts, name, 1000.0 * stated,
            )
        else:
            log.info("design flown at its own T = %.2f ms (%s)", 1000.0 * ts, name)

    # -- live tuning and telemetry ------------------------------------------------------------
    def _start_live(self) -> None:
        """The parameter server (live tuning, stability-gated), persistence and the internals on the wire."""
        loop, spec, cfg = self.loop, self.spec, self.config
        assert loop is not None and spec is not None
        self.telemetry = Telemetry(self.session.send, cfg.telemetry_hz, named_groups=cfg.telemetry_names)
        loop.telemetry = self.telemetry
        tuner = Tuner(
            self.pset,
            loop.controller.design,
            ts_s=loop.controller.ts_s,
            output=cfg.output,
            flavour=spec.name,
            hover_thrust=loop.vertical.hover_thrust,
            envelope=cfg.envelope,
            stale_s=cfg.stale_s,
            rate_hz=self.measured_rate_hz or 1.0 / loop.controller.ts_s,
            in_control=lambda: loop.in_control,
            telemetry_hz=cfg.telemetry_hz,
        )
        store = TuneStore(self.pset, cfg.tune_state) if cfg.persist else None
        self.live = live = LiveParams(
            self.session, loop, tuner, compid=self.session.link.codec.mav.srcComponent, telemetry=self.telemetry,
            store=store, on_applied=self._applied,
        )
        if cfg.mqtt is not None:
            self.mqtt = MqttLink(
                cfg.mqtt, lambda: self.session.link.codec.sysid,
                reference=self._mqtt_reference if cfg.mqtt_reference else None,
                status=lambda: {"in_control": loop.in_control, "mode": self.session.mode,
                                "samples": loop.stats.samples},
            )
            self.telemetry.also = self.mqtt.publish_step
        log.info("parameter server: %d parameters at component %d", len(tuner.table),
                 self.session.link.codec.mav.srcComponent)
        if store is None:
            return
        stored = store.load()
        if stored and cfg.resume_params:
            try:
                for line in live.resume(stored, store.rate_hz()):
                    print(line, flush=True)
            except ParamError as exc:
                raise ConfigurationError(f"tuned values in {store.path} refused: {exc}") from None
            # what the file holds stays the base: the resumed values are still "tuned"
        elif stored:
            print(f"{len(stored)} tuned value(s) in {store.path} not applied (--resume-params applies them)",
                  flush=True)

    def _applied(self, applied: Applied) -> None:
        self.stale_s = applied.stale_s
        current = self.measured_rate_hz or 0.0
        if abs(applied.rate_hz - current) > 0.005 * current and self._rate_task is None:
            self._rate_task = asyncio.get_running_loop().create_task(self._change_rate(applied.rate_hz))

    async def _change_rate(self, hz: float) -> None:
        """CTL_RATE_HZ set while not in control: ask the stream for ``hz``, measure what comes, carry the
        design there (continuous poles kept, as at start-up) and serve the carried table."""
        loop, live = self.loop, self.live
        assert loop is not None and live is not None
        try:
            await self._request_stream(M.MAVLINK_MSG_ID_ATTITUDE, hz, required=False)
            loop.clock.restart_window()
            await asyncio.sleep(1.3)
            rate = loop.clock.rate_hz
            why = None
            if rate is None or not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
                why = f"ATTITUDE came at {rate or 0:.1f} Hz"
            elif loop.in_control:
                why = "engaged meanwhile"
            if why is None:
                assert rate is not None
                try:
                    tuner = live.tuner.carried_to(rate)
                    applied = tuner.build(tuner.flown)
                except ParamError as exc:
                    why = str(exc)
            if why is not None or rate is None:
                old = self.measured_rate_hz or hz
                await self._request_stream(M.MAVLINK_MSG_ID_ATTITUDE, old, required=False)
                live.tuner.table.store("CTL_RATE_HZ", old)
                live.tuner.flown_store("CTL_RATE_HZ", old)
                live.server.announce("CTL_RATE_HZ")
                live.server.statustext(f"CTL_RATE_HZ {hz:g} refused: {why}; back to {old:.0f} Hz")
                print(f"rate change to {hz:g} Hz refused: {why}", flush=True)
                return
            loop.replace_controller(applied.setup, applied.fresh())
            live.replace_tuner(tuner)
            self.measured_rate_hz = rate
            msg = f"rate changed: ATTITUDE at {rate:.1f} Hz, design carried to T = {1000.0 / rate:.2f} ms"
            print(msg, flush=True)
            log.info(msg)
        finally:
            self._rate_task = None

    def _mqtt_reference(self, roll_deg: float, pitch_deg: float, yaw_deg: float) -> str | None:
        """A reference offset from MQTT, bounded like REF_* (80 % of the tilt envelope); None if applied."""
        live = self.live
        assert live is not None
        table = live.tuner.table
        limit = 0.8 * table["ENV_TILT_DEG"]
        if max(abs(roll_deg), abs(pitch_deg)) > limit or abs(yaw_deg) > 180.0:
            return f"reference ({roll_deg:g}, {pitch_deg:g}, {yaw_deg:g}) deg beyond the envelope (tilt {limit:g} deg)"
        try:
            for name, value in (("REF_ROLL", roll_deg), ("REF_PITCH", pitch_deg), ("REF_YAW", yaw_deg)):
                table.set(name, value)
                live.server.announce(name)
        except ParamError as exc:
            return str(exc)
        return None

    # -- 4. engage --------------------------------------------------------------------------
    async def _set_mode(self, name: str, timeout_s: float | None = None) -> None:
        """Ask for mode ``name`` until HEARTBEAT shows it (never trust the ACK alone)."""
        spec, s = self.spec, self.session
        assert spec is not None
        mode = spec.mode_by_name(name)
        if mode is None:
            raise UsageError(f"{spec.name} has no mode {name}")
        deadline = time.monotonic() + (timeout_s or self.config.mode_timeout_s)
        last = "no answer"
        while s.mode != name:
            if time.monotonic() > deadline:
                raise EngageError(f"the vehicle did not enter {name} (still {s.mode}; last answer: {last})")
            try:
                result = await s.command(M.MAV_CMD_DO_SET_MODE, *spec.set_mode_params(mode), timeout=0.5, retries=1)
                last = _result_name(result)
            except LinkTimeoutError:
                pass
            s.send_to_autopilot(
                M.MAVLink_command_long_message(*s.target, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
            )
            with contextlib.suppress(LinkTimeoutError):
                await s.wait_until(lambda: s.mode == name, min(0.6, max(0.05, deadline - time.monotonic())), name)

    async def _arm(self) -> None:
        s = self.session
        t0 = time.monotonic()
        last = ""
        next_report = 0.0
        while not self.session.armed:
            waited = time.monotonic() - t0
            if waited > self.config.arm_timeout_s:
                raise ArmError(f"the vehicle refused to arm for {self.config.arm_timeout_s:g} s (last: {last})")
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
            last = f"{_result_name(result)}{': ' + why if why else ''}"
            if waited >= next_report:
                print(f"arming: {last}; retrying until the vehicle is ready ({waited:.0f} s)", flush=True)
                next_report = waited + 5.0
            await asyncio.sleep(0.8)
        print(f"armed after {time.monotonic() - t0:.1f} s", flush=True)

    async def _engage(self) -> None:
        spec, loop, s, cfg = self.spec, self.loop, self.session, self.config
        assert spec is not None and loop is not None
        if spec.name == "ardupilot" and cfg.takeoff_m is not None:
            await self._ardupilot_takeoff(cfg.takeoff_m)  # no attitude targets meanwhile: they end it
        loop.standby_enabled = True  # keep a setpoint stream through the switch, whatever the flavour
        await asyncio.sleep(max(0.0, 1.0 - loop.clock.window_s))  # ≥ 1 s of setpoints before the switch
        await self._set_mode(spec.external_mode)
        print(f"in {spec.external_mode}", flush=True)
        if cfg.arm:
            await self._arm()
        if not s.armed:
            raise ArmError("the vehicle is disarmed: add --arm, or arm it first")
        climb = None
        if spec.name == "px4" and cfg.takeoff_m is not None:
            alt = loop.vertical.altitude_m
            if not math.isfinite(alt):
                raise TakeoffError("no LOCAL_POSITION_NED: cannot climb without an altitude estimate")
            climb = alt + cfg.takeoff_m
            print(f"taking off to {cfg.takeoff_m:g} m in {spec.external_mode}", flush=True)
        self._take_control(climb)

    async def _ardupilot_takeoff(self, alt_m: float) -> None:
        s, loop = self.session, self.loop
        assert loop is not None
        await self._set_mode("GUIDED")
        await self._arm()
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
            if time.monotonic() > deadline or self._stop.is_set():
                raise TakeoffError(f"take-off stopped at {loop.vertical.altitude_m - ground:.1f} m of {alt_m:g}")
            await asyncio.sleep(0.1)

    def _take_control(self, climb_to_m: float | None = None) -> None:
        assert self.loop is not None
        self.loop.take_control(climb_to_m)
        self._blocked = False
        self._trip_reason = None
        self._trip_event.clear()
        log.info("in control (%s output, %.1f Hz)", self.loop.setup.name, 1.0 / self.loop.controller.ts_s)
        print(f"in control: {self.loop.setup.name} output at {1.0 / self.loop.controller.ts_s:.1f} Hz", flush=True)

    # -- 5. watch and hand back -------------------------------------------------------------
    def _on_trip(self, why: str) -> None:
        self._trip_reason = why
        self._trip_event.set()

    async def _watch(self) -> int:
        spec, loop, s, cfg = self.spec, self.loop, self.session, self.config
        assert spec is not None and loop is not None
        self.watching = True
        if not cfg.engage:
            loop.standby_enabled = spec.name == "px4"
        next_status = time.monotonic() + cfg.status_interval_s
        while not self._stop.is_set():
            in_external = s.mode == spec.external_mode and s.armed
            if not in_external:
                self._blocked = False
                if loop.in_control:
                    loop.release()
                    print(f"released: the vehicle is in {s.mode}{'' if s.armed else ', disarmed'}", flush=True)
            elif not loop.in_control and not self._blocked:
                self._take_control()
            if loop.in_control:
                reason = self._trip_reason
                age = time.monotonic() - loop.last_sample_monotonic
                if reason is None and age > self.stale_s:
                    reason = f"ATTITUDE stream stale for {age:.2f} s"
                if reason is not None:
                    await self._hand_back(reason, automatic=True)
            self._watch_position()
            if time.monotonic() >= next_status:
                next_status += cfg.status_interval_s
                self._status()
            await asyncio.sleep(0.05)  # (a wait_for on the stop event would build a task 20 times a second)
        if loop.in_control:
            ok = await self._hand_back("stop requested", automatic=False)
            if not ok:
                raise HandBackError("no hold mode confirmed within the time left; the autopilot's own failsafe flies")
        return 0

    def _watch_position(self) -> None:
        """Say when the altitude estimate starts or stops: the vertical loop uses LOCAL_POSITION_NED whenever it
        is there (ArduPilot sends none until its EKF has an origin, which may come after arming)."""
        loop = self.loop
        assert loop is not None
        now = (loop.clock.last_ms or 0) / 1000.0
        positioned = loop.vertical.has_position(now)
        if positioned == self._positioned:
            return
        self._positioned = positioned
        if positioned:
            print(f"LOCAL_POSITION_NED arrived: altitude hold from {loop.vertical.altitude_m:.1f} m", flush=True)
        else:
            print("LOCAL_POSITION_NED stopped: hover thrust, tilt-compensated, until it is back", flush=True)

    async def _hand_back(self, reason: str, *, automatic: bool) -> bool:
        """Level setpoints while switching to a hold mode; True once HEARTBEAT confirms one."""
        spec, loop, s = self.spec, self.loop, self.session
        assert spec is not None and loop is not None
        print(f"handing back: {reason}", flush=True)
        loop.release()
        loop.standby_enabled = True
        modes = (self.config.hold_mode,) if self.config.hold_mode else spec.hold_modes
        budget = 4.0 / len(modes)
        confirmed = None
        for name in modes:
            try:
                await self._set_mode(name, budget)
                confirmed = name
                break
            except EngageError as exc:
                log.warning("hand-back: %s", exc)
        loop.standby_enabled = spec.name == "px4"
        self._blocked = automatic
        if confirmed is None:
            print("hand-back: no hold mode confirmed; the autopilot's offboard-loss failsafe takes over", flush=True)
            return False
        print(f"handed back: the vehicle is in {confirmed}{', armed' if s.armed else ''}", flush=True)
        return True

    def _status(self) -> None:
        loop = self.loop
        assert loop is not None
        st = loop.stats
        link = self.session.link
        rate = loop.clock.rate_hz
        log.info(
            "%s; %s; ATTITUDE %.1f Hz; %d samples (%d in control, %d standby, %d invalid, %d gaps, "
            "%d early, %d late or doubled); step ≤ %.2f ms; frames refused: %d malformed, %d signing, %d sysid, "
            "%d second address%s",
            "in control" if loop.in_control else "standby",
            self.session.mode,
            rate or 0.0,
            st.samples,
            st.controlled,
            st.standby,
            st.invalid,
            st.gaps,
            st.early,
            st.ignored,
            st.max_latency_s * 1000.0,
            link.parse_errors,
            link.signing_refused,
            link.sysid_refused,
            link.route_conflicts,
            _dropped(link.socket_drops),
        )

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

This module is the orchestrator: the order above, the state the steps share (the session, the loop,
a trip, a stop request, live tuning) and taking control. Each step's own work is a module of its own —
``handshake``, ``configuration``, ``rate`` (3, and a live rate change), ``engage``, ``watch`` (hand-back,
status line) — and what `offboard run` asks of it is ``run_config.RunConfig``.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import time
from collections.abc import Awaitable, Callable

from offboard.control.baseline import p_gains
from offboard.control.controller import AttitudeController
from offboard.control.design import AxisDesigns, ControllerDesign
from offboard.control.model import Vec3
from offboard.control.params import ParamSet, load_param_set
from offboard.errors import ConfigurationError, HandBackError, IdentificationError
from offboard.link.flavours import FlavourSpec
from offboard.link.mavlink import mavlink
from offboard.link.params import ParamError
from offboard.link.session import AutopilotSession
from offboard.link.tlog import TlogWriter
from offboard.service.configuration import check_configuration
from offboard.service.engage import engage
from offboard.service.flight import FlightLoop
from offboard.service.gyro_filter import lowpass_mismatch, read_gyro_lowpass
from offboard.service.handshake import POSITION_RATE_HZ, is_bundled_bridge, meet_vehicle, request_stream
from offboard.service.live import LiveParams
from offboard.service.modes import OutputSetup, flight_controller
from offboard.service.mqtt import MqttLink
from offboard.service.param_store import TuneStore
from offboard.service.presets import preset_name
from offboard.service.rate import change_rate, measure_rate_and_carry_design
from offboard.service.run_config import RunConfig
from offboard.service.telemetry import Telemetry
from offboard.service.tuning import Applied, Tuner
from offboard.service.vertical import VerticalLoop
from offboard.service.watch import hand_back, log_status

__all__ = ["RunConfig", "Supervisor"]

log = logging.getLogger(__name__)
M = mavlink

Mission = Callable[["Supervisor"], Awaitable[None]]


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
            assert self.spec is not None and self.loop is not None
            await check_configuration(self.session, self.spec, configure=self.config.configure)
            self.measured_rate_hz = await measure_rate_and_carry_design(self.loop, self.pset, self.config,
                                                                        self.spec.name)
            self._positioned = self.loop.vertical.has_position((self.loop.clock.last_ms or 0) / 1000.0)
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

    # -- 1. handshake (handshake.py), 2. configuration (configuration.py), 3. rate (rate.py) ----------------
    async def _handshake(self, unsub: list[object]) -> None:
        """Meet the vehicle, build the loop on its answers, subscribe it and ask for its streams."""
        s = self.session
        self.spec, vertical = await meet_vehicle(s, self.config, self.pset)
        if self.config.flavour_preset:
            # the bundled bridge speaks PX4/ArduPilot but flies the paper's plant: the generic presets are its own
            self._use_preset(None if await is_bundled_bridge(s) else self.spec.name)
        recorded = self.pset.identification.get("gyro_lowpass_hz")
        if recorded is not None:  # the file says which gyro filter it was identified with: the vehicle's now?
            warning = lowpass_mismatch(recorded, await read_gyro_lowpass(s, self.spec.name), self.spec.name)
            if warning:
                log.warning(warning)
        rate = self.config.rate_hz or 1.0 / self.pset.ts_s
        self.loop = self._build_loop(1.0 / rate, vertical)
        unsub.append(s.subscribe_attitude(self.loop.on_sample))
        unsub.append(
            s.subscribe("LOCAL_POSITION_NED", lambda m: vertical.on_position(m.z, m.vz, m.time_boot_ms / 1000.0))
        )
        await request_stream(s, self.spec, M.MAVLINK_MSG_ID_ATTITUDE, rate, required=True)
        await request_stream(s, self.spec, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, POSITION_RATE_HZ, required=False)

    def _use_preset(self, flavour: str | None) -> None:
        """No --params: the autopilot's own shipped set, where there is one (offboard.service.presets);
        ``flavour`` None: sim-bridge, the generic presets."""
        cfg = self.config
        name = preset_name(cfg.output, cfg.rate_hz, flavour)
        if name != self.pset.name:
            pset = load_param_set(name)
            if cfg.attitude_filter_s is not None:
                pset = dataclasses.replace(pset, attitude_filter_s=cfg.attitude_filter_s)
            self.pset = pset
        log.info("parameter set %s (no --params: the preset for %s on %s)", self.pset.name, cfg.output,
                 flavour or "sim-bridge")

    @property
    def p_gain(self) -> Vec3:
        """The P law's gains: --p-gain, else the 60° phase-margin rule on the set's loop and identified gains."""
        if self.config.p_gain is not None:
            return self.config.p_gain
        if self.config.law != "p":
            return (0.0, 0.0, 0.0)
        ident = self.pset.identification
        k = [float(ident.get(a, {}).get("gain", 1.0)) for a in ("roll", "pitch", "yaw")]
        return p_gains(self.pset.inner_loop, (k[0], k[1], k[2]))

    def _build_setup(self, ts_s: float, hover: float) -> tuple[OutputSetup, AttitudeController]:
        cfg = self.config
        if cfg.law == "p":
            log.info("law p: K_p = %.2f, %.2f, %.2f 1/s (roll, pitch, yaw)", *self.p_gain)
        return flight_controller(self.pset, cfg.output, ts_s, hover, law=cfg.law, p_gain=self.p_gain, ndo=cfg.ndo)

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

    # -- live tuning and telemetry ------------------------------------------------------------
    def _start_live(self) -> None:
        """The parameter server (live tuning, stability-gated), persistence and the internals on the wire."""
        loop, spec, cfg = self.loop, self.spec, self.config
        assert loop is not None and spec is not None
        self.telemetry = Telemetry(self.session.send, cfg.telemetry_hz, named_groups=cfg.telemetry_names)
        loop.telemetry = self.telemetry
        tuner = self.tuner_for(self.pset, loop.controller.design)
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

    def tuner_for(self, pset: ParamSet, design: ControllerDesign | AxisDesigns) -> Tuner:
        """The live parameter table for ``pset`` flying ``design`` at the loop's sampling time."""
        loop, spec, cfg = self.loop, self.spec, self.config
        assert loop is not None and spec is not None
        return Tuner(
            pset,
            design,
            ts_s=loop.controller.ts_s,
            output=cfg.output,
            flavour=spec.name,
            hover_thrust=loop.vertical.hover_thrust,
            envelope=cfg.envelope,
            stale_s=cfg.stale_s,
            rate_hz=self.measured_rate_hz or 1.0 / loop.controller.ts_s,
            in_control=lambda: loop.in_control,
            telemetry_hz=cfg.telemetry_hz,
            law=cfg.law,
            p_gain=self.p_gain,
            initial=None if cfg.ndo else {"NDO_ON": 0.0},
        )

    def _applied(self, applied: Applied) -> None:
        self.stale_s = applied.stale_s
        current = self.measured_rate_hz or 0.0
        if abs(applied.rate_hz - current) > 0.005 * current and self._rate_task is None:
            self._rate_task = asyncio.get_running_loop().create_task(self._change_rate(applied.rate_hz))

    async def _change_rate(self, hz: float) -> None:
        loop, live = self.loop, self.live
        assert loop is not None and live is not None
        try:
            rate = await change_rate(self.session, self.spec, loop, live, hz, self.measured_rate_hz, self.pset,
                                     self.config)
            if rate is not None:
                self.measured_rate_hz = rate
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

    # -- 4. engage (engage.py) or attach ---------------------------------------------------------
    async def _engage(self) -> None:
        assert self.spec is not None and self.loop is not None
        self._take_control(await engage(self.session, self.spec, self.loop, self.config, self._stop))

    async def pause(self, reason: str) -> str | None:
        """A mission's pause: hand the vehicle back to its hold mode (the autopilot holds it while the mission
        computes); the mode it was handed back to, None if no hold mode was confirmed."""
        assert self.loop is not None
        confirmed = await self._hand_back(reason, automatic=False)
        self.watching = False  # a stop request now just ends the mission: the autopilot already holds
        return self.session.mode if confirmed else None

    async def resume_control(self, held_mode: str | None) -> str | None:
        """Take control again after :meth:`pause`, the way this flight began (``--engage``: switch to the
        external mode; no arming, no take-off). None when done, else why not: the pilot attached us (we do
        not switch modes for them), the vehicle left the hold mode it was handed to, or it is disarmed."""
        assert self.spec is not None and self.loop is not None
        s = self.session
        if not self.config.engage:
            return "the pilot attached this flight (no --engage): the service does not switch modes itself"
        if held_mode is None or s.mode != held_mode or not s.armed:
            return f"the vehicle left the hold it was handed to ({s.mode}, {'armed' if s.armed else 'disarmed'})"
        cfg = dataclasses.replace(self.config, takeoff_m=None, arm=False)
        self.watching = True
        self._take_control(await engage(s, self.spec, self.loop, cfg, self._stop))
        return None

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def _take_control(self, climb_to_m: float | None = None) -> None:
        assert self.loop is not None
        self.loop.take_control(climb_to_m)
        self._blocked = False
        self._trip_reason = None
        self._trip_event.clear()
        log.info("in control (%s output, %.1f Hz)", self.loop.setup.name, 1.0 / self.loop.controller.ts_s)
        print(f"in control: {self.loop.setup.name} output at {1.0 / self.loop.controller.ts_s:.1f} Hz", flush=True)

    # -- 5. watch and hand back (watch.py) -------------------------------------------------------------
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
                log_status(loop, self.session)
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
        """Level setpoints while switching to a hold mode; True once HEARTBEAT confirms one. After an
        automatic hand-back, no taking control again until the pilot switches away and back."""
        assert self.spec is not None and self.loop is not None
        confirmed = await hand_back(self.session, self.spec, self.loop, reason, self.config.hold_mode)
        self._blocked = automatic
        return confirmed

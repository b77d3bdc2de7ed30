"""The MAVLink side of the bundled plant: links, routing, telemetry streams, commands, parameters, clock.

One :class:`SimBridge` owns the :class:`~sim_bridge.autopilot.Autopilot` (the emulated flight
controller around the nonlinear plant) and every ``--connect`` link. Data flow per plant step:
failsafe supervision → inner loops → RK4 → due telemetry streams. Received messages are routed
like an autopilot does (ArduPilot's MAVLink routing / PX4's MAV_x_FORWARD): anything not
addressed to the plant alone is forwarded, as raw bytes, to the other links — on the PX4 flavour
through PX4's small per-link buffer, one message per 4 ms (:mod:`sim_bridge.forwarding`), so what
PX4's forwarding loses the bridge loses too.

Clocks: in real-time mode the plant steps at SIM_TS against ``loop.time()`` and catches up
after a stall (overruns are counted and reported); in lockstep it advances SIM_LOCKSTEP_DT per
received setpoint (or per MAV_CMD_USER_1 with param1 = samples) and answers each step with
ATTITUDE, so a loopback run is deterministic. HEARTBEAT always follows the wall clock (1 Hz),
so clients stay connected while a lockstep plant waits.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from offboard.control.params import ParamSet
from offboard.link.flavours import Behaviour, FlavourSpec, flavour_spec
from offboard.link.frames import (
    Quat,
    ned_from_paper,
    paper_euler_from_q_ned_frd,
    quat_from_euler,
    quat_is_unit,
    quat_normalized,
)
from offboard.link.mavlink import Codec, MAVLinkMessage, mavlink
from offboard.link.params import ParamError, ParamTable, param_id_str
from offboard.link.security import LinkSecurity
from offboard.link.throttle import Throttle
from offboard.link.transport import Link, parse_url
from sim_bridge import telemetry
from sim_bridge.autopilot import ACCEPTED, DENIED, FORCE_ARM_MAGIC, Autopilot
from sim_bridge.calibration import calibration
from sim_bridge.forwarding import PX4_FORWARD_INTERVAL_S, ForwardBuffer
from sim_bridge.px4_timing import Px4StreamClock
from sim_bridge.sim_params import build_param_table

__all__ = ["BridgeConfig", "SimBridge"]

log = logging.getLogger(__name__)

M = mavlink
_DEFAULT_RATES_HZ: dict[str, dict[int, float]] = {
    "px4": {
        M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
        M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    },
    "ardupilot": {},  # ArduPilot streams nothing but HEARTBEAT until asked
}
# REQUEST_DATA_STREAM groups (ArduPilot) → the messages we have in them.
_DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_ATTITUDE_TARGET,),
}
MAX_RATE_HZ = 1000.0
MAX_CATCHUP_STEPS = 250
LOCKSTEP_IDLE_RESEND_S = 0.2
_WARN_INTERVAL_S = 1.0


@dataclass(frozen=True, kw_only=True, slots=True)
class BridgeConfig:
    pset: ParamSet
    flavour: str = "px4"
    urls: tuple[str, ...] = ("udpout:127.0.0.1:14540",)
    sysid: int = 1
    compid: int = 1
    lockstep: bool = False
    calibrated: bool = False  # the flavour's inner loops, delays and timing as its real SITL showed (calibration)
    security: LinkSecurity = field(default_factory=LinkSecurity)  # signing key, sysid allowlist

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255 or not 1 <= self.compid <= 255:
            raise ValueError("sysid and compid must be in 1..255")
        for u in self.urls:
            parse_url(u)
        flavour_spec(self.flavour)


@dataclass(slots=True)
class _LinkStreams:
    intervals_s: dict[int, float] = field(default_factory=dict)
    next_due_s: dict[int, float] = field(default_factory=dict)


def _paper_quat(q: Quat) -> Quat:
    """A setpoint quaternion (NED → FRD) in the plant's frame; a malformed one is passed on for refusal."""
    if not quat_is_unit(q, 1e-2):
        return q
    return quat_from_euler(*paper_euler_from_q_ned_frd(quat_normalized(q)))


class SimBridge:
    def __init__(self, config: BridgeConfig) -> None:
        self.config = config
        self.flavour: FlavourSpec = flavour_spec(config.flavour)
        defaults = calibration(self.flavour.name) if config.calibrated else None
        self.params: ParamTable = build_param_table(config.pset, self.flavour.name, defaults)
        self.ap = Autopilot(self.flavour, self.params, config.pset.vehicle)
        self.links: list[Link] = [
            Link(parse_url(u), Codec(config.sysid, config.compid), self._on_message, index=i,
                 security=config.security)
            for i, u in enumerate(config.urls)
        ]
        self._streams: dict[int, _LinkStreams] = {}
        for link in self.links:
            rates = _DEFAULT_RATES_HZ[self.flavour.name]
            self._streams[link.index] = _LinkStreams({k: 1.0 / v for k, v in rates.items()})
        self.routes: dict[tuple[int, int], Link] = {}
        self.steps = 0
        self.overruns = 0
        self.overrun_steps = 0
        self.forwarded = 0
        # PX4 forwards through a small buffer per outgoing link, one message per main-loop iteration
        # SIM_PX4_GRID = 1: ATTITUDE on SIH's 4 ms grid, not every slot, as PX4 SITL (sim_bridge.px4_timing); real
        # time only (lockstep answers every step at once). Off by default: benchmarks want the exact rate asked.
        self._px4_clock: Px4StreamClock | None = None
        self._px4_attitude: MAVLinkMessage | None = None
        self._forward_buffers: dict[int, ForwardBuffer] = (
            {lk.index: ForwardBuffer() for lk in self.links} if self.flavour.name == "px4" else {}
        )
        self._warned: dict[str, float] = {}
        self._refusals = Throttle(per_s=2.0)
        self._lockstep_last_step_wall = 0.0
        self.lockstep_resends = 0  # re-sent setpoints answered, not applied (SIM_LOCKSTEP_ACK)
        self._stopping = asyncio.Event()
        self.params.on_change(self._param_changed)

    # -- properties ------------------------------------------------------------------------
    @property
    def sysid(self) -> int:
        return self.config.sysid

    @property
    def compid(self) -> int:
        return self.config.compid

    @property
    def now(self) -> float:
        """Simulation time, s."""
        return self.ap.plant.t_s

    @property
    def ts(self) -> float:
        return self.params["SIM_TS"]

    # -- lifecycle -------------------------------------------------------------------------
    async def open(self) -> None:
        for link in self.links:
            await link.open()
        log.info(
            "sim-bridge %s sysid %d compid %d on %s%s",
            self.flavour.name,
            self.sysid,
            self.compid,
            ", ".join(str(lk.url) for lk in self.links),
            " (lockstep)" if self.config.lockstep else "",
        )

    async def close(self) -> None:
        for link in self.links:
            await link.close()

    def stop(self) -> None:
        self._stopping.set()

    async def run(self) -> None:
        """Run until :meth:`stop`; a crash of the clock or heartbeat task stops the bridge too."""
        await self.open()
        clock = self._lockstep_idle_loop() if self.config.lockstep else self._realtime_loop()
        tasks = [asyncio.create_task(self._heartbeat_loop()), asyncio.create_task(clock)]
        if self._forward_buffers:
            tasks.append(asyncio.create_task(self._forwarding_loop()))

        def died(t: asyncio.Task[None]) -> None:
            if not t.cancelled() and t.exception() is not None:
                log.error("sim-bridge task failed: %r", t.exception())
                self.stop()

        for t in tasks:
            t.add_done_callback(died)
        try:
            await self._stopping.wait()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await self.close()
            st = self.status()
            log.info("stopped after %d steps: %d malformed frames, %d refused for signing, %d from systems not "
                     "allowed, %d from a second address; setpoints %d accepted, %d rejected, %d re-sends answered "
                     "(SIM_LOCKSTEP_ACK)", st["steps"],
                     st["parse_errors"], st["signing_refused"], st["sysid_refused"], st["route_conflicts"],
                     st["setpoints_accepted"], st["setpoints_rejected"], st["lockstep_resends"])

    # -- clocks ----------------------------------------------------------------------------
    async def _heartbeat_loop(self) -> None:
        while True:
            self.broadcast(telemetry.heartbeat(self.ap))
            await asyncio.sleep(1.0)

    async def _realtime_loop(self) -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        sim0 = self.now
        last_report = -math.inf  # the first overrun is reported at once, then at most every 5 s
        while True:
            ts = self.ts
            target = int((loop.time() - t0) / ts)
            done = round((self.now - sim0) / ts)
            behind = target - done
            if behind > MAX_CATCHUP_STEPS:
                skipped = behind - MAX_CATCHUP_STEPS
                self.overruns += 1
                self.overrun_steps += skipped
                t0 += skipped * ts  # drop the time we cannot simulate: the clock stays honest
                behind = MAX_CATCHUP_STEPS
                if loop.time() - last_report > 5.0:
                    last_report = loop.time()
                    log.warning("real-time overrun: %d steps dropped so far", self.overrun_steps)
                    self._statustext(M.MAV_SEVERITY_WARNING, f"SIM: overrun, {self.overrun_steps} steps dropped")
            for _ in range(max(0, behind)):
                self._step_once()
            self._flush_events()
            next_t = t0 + (round((self.now - sim0) / ts) + 1) * ts
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            if ts != self.ts:  # SIM_TS changed: restart the schedule from here
                t0, sim0 = loop.time(), self.now

    async def _forwarding_loop(self) -> None:
        """PX4: each link's main loop passes on one forwarded message per iteration (sim_bridge.forwarding)."""
        while True:
            await asyncio.sleep(PX4_FORWARD_INTERVAL_S)
            for lk in self.links:
                frame = self._forward_buffers[lk.index].pop()
                if frame is not None:
                    lk.send_bytes(frame)
                    self.forwarded += 1

    def _step_once(self) -> None:
        self.ap.step(self.ts, self.now)
        self.steps += 1
        self._service_streams()

    def lockstep_advance(self, samples: int = 1) -> None:
        """Advance ``samples`` control samples of SIM_LOCKSTEP_DT and answer with ATTITUDE."""
        n = max(1, round(self.params["SIM_LOCKSTEP_DT"] / self.ts)) * samples
        for _ in range(n):
            self._step_once()
        self._lockstep_last_step_wall = time.monotonic()
        self.broadcast(telemetry.attitude(self.ap))
        if self._stream_on(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            self.broadcast(telemetry.attitude_quaternion(self.ap))
        self._flush_events()

    async def _lockstep_idle_loop(self) -> None:
        """While no setpoint arrives, repeat the current ATTITUDE so a controller can start."""
        while True:
            await asyncio.sleep(LOCKSTEP_IDLE_RESEND_S)
            self.ap.tick(self.now)
            self._flush_events()
            if time.monotonic() - self._lockstep_last_step_wall >= LOCKSTEP_IDLE_RESEND_S:
                self.broadcast(telemetry.attitude(self.ap))

    # -- sending ---------------------------------------------------------------------------
    def broadcast(self, msg: MAVLinkMessage, exclude: Link | None = None) -> None:
        for link in self.links:
            if link is not exclude:
                link.send(msg)

    def _statustext(self, severity: int, text: str) -> None:
        log.info("STATUSTEXT %s", text)
        self.broadcast(telemetry.statustext(severity, text))

    def _flush_events(self) -> None:
        while self.ap.events:
            ev = self.ap.events.popleft()
            self._statustext(ev.severity, ev.text)

    def _warn_once(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= _WARN_INTERVAL_S:
            self._warned[key] = now
            self._statustext(M.MAV_SEVERITY_WARNING, text)

    def _stream_on(self, msgid: int) -> bool:
        return any(s.intervals_s.get(msgid, 0.0) > 0 for s in self._streams.values())

    def _service_streams(self) -> None:
        now = self.now
        px4 = self._px4_clock
        slot = px4 is not None and px4.tick(now)
        if px4 is not None and px4.fresh and slot:
            self._px4_attitude = telemetry.attitude(self.ap)  # this slot's sample, stamped with its time
        for link in self.links:
            st = self._streams[link.index]
            for msgid, interval in st.intervals_s.items():
                if interval <= 0:
                    continue
                if px4 is not None and msgid == M.MAVLINK_MSG_ID_ATTITUDE:
                    if slot and self._px4_attitude is not None and px4.due(link.index, now, interval):
                        link.send(self._px4_attitude)
                    continue
                due = st.next_due_s.get(msgid, now)
                if now + 1e-9 >= due:
                    link.send(telemetry.BUILDERS[msgid](self.ap))
                    due += interval
                    st.next_due_s[msgid] = due if due > now else now + interval

    # -- receiving -------------------------------------------------------------------------
    def _on_message(self, link: Link, msg: MAVLinkMessage) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.sysid, self.compid):
            return  # our own message looped back
        self.routes[src] = link
        tsys = getattr(msg, "target_system", None)
        tcomp = getattr(msg, "target_component", None)
        for_us = tsys is None or tsys in (0, self.sysid)
        if for_us and tcomp is not None and tcomp not in (0, self.compid):
            for_us = False
        self._forward(link, msg, tsys, tcomp)
        if for_us:
            self._handle(link, msg)

    def _forward(self, origin: Link, msg: MAVLinkMessage, tsys: int | None, tcomp: int | None) -> None:
        if len(self.links) < 2:
            return
        if tsys == self.sysid and tcomp == self.compid:
            return  # for the plant alone
        buf = bytes(msg.get_msgbuf())
        targets: Iterable[Link]
        if tsys is None or tsys == 0:
            targets = self.links
        else:
            known = {lk for (s, c), lk in self.routes.items() if s == tsys and (not tcomp or c == tcomp)}
            targets = known if known else self.links
        for lk in targets:
            if lk is origin:
                continue
            fb = self._forward_buffers.get(lk.index)
            if fb is not None:
                fb.push(buf, int(msg.get_header().mlen))
            else:
                lk.send_bytes(buf)
                self.forwarded += 1

    def _handle(self, link: Link, msg: MAVLinkMessage) -> None:
        mtype = msg.get_type()
        handler = getattr(self, f"_on_{mtype.lower()}", None)
        if handler is not None:
            handler(link, msg)

    # messages ------------------------------------------------------------------------------
    def _on_command_long(self, link: Link, msg: MAVLinkMessage) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(link, msg, int(msg.command), p)

    def _on_command_int(self, link: Link, msg: MAVLinkMessage) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._command(link, msg, int(msg.command), p)

    def _ack(self, link: Link, msg: MAVLinkMessage, command: int, result: int) -> None:
        link.send(M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, link: Link, msg: MAVLinkMessage, cmd: int, p: list[float]) -> None:
        def finite(*idx: int) -> bool:
            return all(math.isfinite(p[i]) for i in idx)

        result = M.MAV_RESULT_UNSUPPORTED
        follow_up: list[MAVLinkMessage] = []
        now = self.now
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if finite(0) and p[0] in (0.0, 1.0):
                force = math.isfinite(p[1]) and int(p[1]) == FORCE_ARM_MAGIC
                result, _ = self.ap.arm(p[0] == 1.0, force, now)
            else:
                result = DENIED
                self._warn_once("arm", "Arm/disarm: param1 must be 0 or 1")
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            if finite(0, 1) and int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                if self.flavour.name == "px4":
                    sub = int(p[2]) if math.isfinite(p[2]) else 0
                    custom = (int(p[1]) & 0xFF) << 16 | (sub & 0xFF) << 24
                else:
                    custom = int(p[1])
                result, _ = self.ap.set_mode(self.flavour.mode_by_custom(custom), now)
            else:
                result = DENIED
        elif cmd == M.MAV_CMD_NAV_LAND:
            result, _ = self.ap.set_mode(self.flavour.mode_by_name("LAND"), now)
        elif cmd == M.MAV_CMD_NAV_TAKEOFF and self.flavour.name == "ardupilot":
            result, _ = self.ap.takeoff(p[6] if finite(6) else math.nan)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p[0], p[1]) if finite(0, 1) else DENIED
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            if finite(0) and int(p[0]) in telemetry.STREAMABLE:
                iv = self._streams[link.index].intervals_s.get(int(p[0]), 0.0)
                follow_up.append(M.MAVLink_message_interval_message(int(p[0]), int(iv * 1e6) if iv > 0 else -1))
                result = ACCEPTED
            else:
                result = DENIED
        elif cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION):
            mid = {
                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION,
            }.get(cmd)
            if mid is None:
                mid = int(p[0]) if finite(0) else -1
            if mid in telemetry.BUILDERS:
                follow_up.append(telemetry.BUILDERS[mid](self.ap))
                result = ACCEPTED
            else:
                result = DENIED
        elif cmd == M.MAV_CMD_USER_1:
            if not self.config.lockstep:
                result = DENIED
            else:
                n = int(p[0]) if finite(0) and 0 <= p[0] <= 100000 else 1
                self._ack(link, msg, cmd, ACCEPTED)
                if n > 0:  # param1 = 0: a probe ("are you in lockstep?"), no step
                    self.lockstep_advance(n)
                return
        self._ack(link, msg, cmd, result)
        for m in follow_up:
            link.send(m)
        self._flush_events()

    def _set_interval(self, link: Link, msgid_f: float, interval_us: float) -> int:
        msgid = int(msgid_f)
        if msgid not in telemetry.STREAMABLE:
            return DENIED
        st = self._streams[link.index]
        if interval_us < 0:
            st.intervals_s[msgid] = 0.0
        elif interval_us == 0:
            default = _DEFAULT_RATES_HZ[self.flavour.name].get(msgid)
            st.intervals_s[msgid] = 1.0 / default if default else 0.0
        else:
            st.intervals_s[msgid] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
        st.next_due_s[msgid] = self.now
        return ACCEPTED

    def _on_request_data_stream(self, link: Link, msg: MAVLinkMessage) -> None:
        ids: tuple[int, ...]
        if msg.req_stream_id == M.MAV_DATA_STREAM_ALL:
            ids = tuple(i for group in _DATA_STREAMS.values() for i in group)
        else:
            ids = _DATA_STREAMS.get(msg.req_stream_id, ())
        rate = float(msg.req_message_rate)
        for i in ids:
            us = (1e6 / rate) if (msg.start_stop and rate > 0) else -1.0
            self._set_interval(link, float(i), us)

    def _on_set_mode(self, link: Link, msg: MAVLinkMessage) -> None:
        result, _ = self.ap.set_mode(self.flavour.mode_by_custom(int(msg.custom_mode)), self.now)
        self._ack(link, msg, M.MAVLINK_MSG_ID_SET_MODE, result)  # ArduPilot acks SET_MODE like a command
        self._flush_events()

    def _is_lockstep_resend(self, stamp_ms: int) -> bool:
        """SIM_LOCKSTEP_ACK: a setpoint stamped with an older state than the plant's is a re-send.

        A client that re-sends its setpoint when the plant repeats its state cannot tell a lost
        setpoint from a late one; applying a late one's re-send would step the plant twice on one
        sample. Such a re-send is answered with the current ATTITUDE and not applied. Only while
        armed: a disarmed plant does not move, and proof-of-life setpoints need no stamp.
        """
        if not (self.config.lockstep and self.ap.armed and int(self.params["SIM_LOCKSTEP_ACK"])):
            return False
        if stamp_ms >= telemetry.time_boot_ms(self.ap):
            return False
        self.lockstep_resends += 1
        self.broadcast(telemetry.attitude(self.ap))
        return True

    def _on_set_attitude_target(self, link: Link, msg: MAVLinkMessage) -> None:
        if self._is_lockstep_resend(int(msg.time_boot_ms)):
            return
        if self.flavour.name == "ardupilot" and self.ap.mode.behaviour is not Behaviour.EXTERNAL:
            self._warn_once("notguided", "Attitude target ignored: not in GUIDED/GUIDED_NOGPS")
        else:
            tb = getattr(msg, "thrust_body", None)
            thrust_body = tuple(tb) if tb is not None else (0.0, 0.0, -float(msg.thrust))
            q_ned_frd = tuple(msg.q)
            why = self.ap.on_attitude_target(
                int(msg.type_mask),
                _paper_quat(q_ned_frd),
                ned_from_paper((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)),
                float(msg.thrust),
                thrust_body,
                self.now,
            )
            if why:
                self._warn_once("att:" + why, f"Attitude target rejected: {why}")
        if self.config.lockstep:
            self.lockstep_advance()

    def _on_set_actuator_control_target(self, link: Link, msg: MAVLinkMessage) -> None:
        if self._is_lockstep_resend(int(msg.time_usec) // 1000):
            return
        # PX4 takes offboard setpoints as proof of life in any mode (OFFBOARD needs them first) and
        # applies them only in OFFBOARD; ArduPilot, like for attitude targets, only in GUIDED.
        if self.flavour.name == "ardupilot" and self.ap.mode.behaviour is not Behaviour.EXTERNAL:
            self._warn_once("act-mode", "Actuator target ignored: not in OFFBOARD/GUIDED")
        else:
            c = list(msg.controls)  # FRD moments: a positive pitch moment raises the nose
            c[1], c[2] = -c[1], -c[2]
            why = self.ap.on_actuator_target(int(msg.group_mlx), c, self.now)
            if why:
                self._warn_once("act:" + why, f"Actuator target rejected: {why}")
        if self.config.lockstep:
            self.lockstep_advance()

    def _on_timesync(self, link: Link, msg: MAVLinkMessage) -> None:
        if msg.tc1 == 0:
            link.send(M.MAVLink_timesync_message(int(self.now * 1e9), msg.ts1))

    # parameters ----------------------------------------------------------------------------
    def _on_param_request_list(self, link: Link, msg: MAVLinkMessage) -> None:
        asyncio.get_running_loop().create_task(self._send_param_list(link))

    async def _send_param_list(self, link: Link) -> None:
        for i, name in enumerate(self.params.names):
            link.send(self.params.param_value_msg(name))
            if i % 16 == 15:
                await asyncio.sleep(0.002)  # pace the burst like an autopilot does

    def _on_param_request_read(self, link: Link, msg: MAVLinkMessage) -> None:
        name = param_id_str(msg.param_id) if msg.param_index < 0 else self.params.name_at(int(msg.param_index))
        if name is None or name not in self.params:
            self._warn_once("pread", f"Param read: unknown {param_id_str(msg.param_id) or msg.param_index}")
            return
        link.send(self.params.param_value_msg(name))

    def _on_param_set(self, link: Link, msg: MAVLinkMessage) -> None:
        name = param_id_str(msg.param_id)
        if name not in self.params:
            self._warn_once("pset", f"Param set: unknown parameter {name}")  # one key: random names stay bounded
            self._param_error(link, msg, name, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        try:
            value = self.params.decode_set(name, float(msg.param_value), int(msg.param_type))
            self.params.set(name, value)
        except ParamError as exc:
            if self._refusals.allow():  # a storm of bad sets must not become a storm of STATUSTEXT and log lines
                more = self._refusals.take_suppressed()
                self._statustext(M.MAV_SEVERITY_WARNING, f"Param rejected: {exc}"[:50])
                log.warning("param set refused: %s%s", exc, f" ({more} more refused since the last)" if more else "")
            self._param_error(link, msg, name, self.params.index_of(name), M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
        # answer every PARAM_SET, also a refused one (unchanged value), on every link
        self.broadcast(self.params.param_value_msg(name))
        self._flush_events()

    def _param_error(self, link: Link, msg: MAVLinkMessage, name: str, index: int, error: int) -> None:
        """ArduPilot (4.6+) also says why a set failed with PARAM_ERROR (#345); PX4 does not."""
        if self.flavour.name == "ardupilot":
            link.send(
                M.MAVLink_param_error_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), name.encode("ascii", "replace"), index, error
                )
            )

    def _param_changed(self, name: str, value: float) -> None:
        if name == "SIM_PX4_GRID":
            self._px4_clock = Px4StreamClock(self.sysid) if value and not self.config.lockstep else None
        log.info("param %s = %g", name, value)

    # -- introspection for tests and status ------------------------------------------------
    def status(self) -> dict[str, Any]:
        return {
            "t_s": self.now,
            "steps": self.steps,
            "armed": self.ap.armed,
            "mode": self.ap.mode.name,
            "failsafe": self.ap.failsafe,
            "overruns": self.overruns,
            "overrun_steps": self.overrun_steps,
            "forwarded": self.forwarded,
            "forward_dropped": sum(fb.dropped for fb in self._forward_buffers.values()),
            "parse_errors": sum(lk.parse_errors for lk in self.links),
            "signing_refused": sum(lk.signing_refused for lk in self.links),
            "sysid_refused": sum(lk.sysid_refused for lk in self.links),
            "route_conflicts": sum(lk.route_conflicts for lk in self.links),
            "setpoints_accepted": self.ap.counters.setpoints_accepted,
            "setpoints_rejected": self.ap.counters.setpoints_rejected,
            "lockstep_resends": self.lockstep_resends,
        }

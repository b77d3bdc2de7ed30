"""The client half of a MAVLink link to one autopilot: heartbeats, commands, parameters, subscriptions.

An :class:`AutopilotSession` is what the offboard service (and the loopback experiment) holds
instead of a bare socket. Behaviour follows what real autopilots need from a companion
(shared/design/notes.md §2):

* it sends its own HEARTBEAT at 1 Hz (a companion: MAV_TYPE_ONBOARD_CONTROLLER, compid 191);
* with no ``target`` given it adopts the first autopilot it hears (a HEARTBEAT whose autopilot
  field is not INVALID, from a vehicle rather than a GCS or companion), and takes that
  autopilot's system id as its own: the service is a component of the vehicle;
* it learns the flavour (PX4 / ArduPilot) from the autopilot's HEARTBEAT, and with it the
  integer parameter encoding;
* commands are retried like MAVSDK does (an ACK may be lost on UDP); a mode change is
  confirmed from HEARTBEAT, never from the ACK alone (PX4 SITL ACKs OFFBOARD it then refuses);
* a parameter set counts only when a PARAM_VALUE with the new value comes back.

Messages from anyone but the target autopilot are ignored here (the routing is the
autopilot's job).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from offboard.errors import CommandRejectedError, LinkTimeoutError, ParamRefusedError
from offboard.link.mavlink import (
    AttitudeFields,
    Codec,
    MAVLinkMessage,
    attitude_fields,
    attitude_message,
    attitude_of,
    mavlink,
)
from offboard.link.params import Flavour, decode_param_value, encode_param_value, param_id_str
from offboard.link.security import LinkSecurity
from offboard.link.sequence import SequenceGaps
from offboard.link.transport import Link, parse_url

__all__ = ["AutopilotSession", "CommandRejectedError", "LinkTimeoutError", "ParamRefusedError", "is_autopilot"]

log = logging.getLogger(__name__)

MAV_COMP_ID_ONBOARD_COMPUTER = 191
Listener = Callable[[MAVLinkMessage], None]
AttitudeListener = Callable[[AttitudeFields], None]
ATTITUDE_ID = mavlink.MAVLINK_MSG_ID_ATTITUDE
_NOT_VEHICLES = (
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_CAMERA,
    mavlink.MAV_TYPE_ADSB,
)


def is_autopilot(hb: MAVLinkMessage) -> bool:
    """A HEARTBEAT from a flight controller (not a GCS, companion, camera or gimbal)."""
    return bool(hb.autopilot != mavlink.MAV_AUTOPILOT_INVALID and hb.type not in _NOT_VEHICLES)


def _rejected(command: int, result: int) -> CommandRejectedError:
    names = mavlink.enums["MAV_RESULT"]
    cmds = mavlink.enums["MAV_CMD"]
    what = cmds[command].name if command in cmds else str(command)
    return CommandRejectedError(
        command, result, f"{what} answered {names[result].name if result in names else result}"
    )


class AutopilotSession:
    def __init__(
        self,
        url: str,
        *,
        sysid: int | None = None,
        compid: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        target: tuple[int, int] | None = None,
        security: LinkSecurity | None = None,
        retries: int = 3,
    ) -> None:
        """``target`` None: adopt the first autopilot heard; ``sysid`` None: take the target's system id;
        ``retries``: tries per command and parameter request (3, as MAVSDK and ground stations do)."""
        if retries < 1:
            raise ValueError(f"retries must be >= 1, got {retries}")
        self.retries = retries
        self._follow_sysid = sysid is None
        own = sysid if sysid is not None else (target[0] if target is not None else 1)
        self.link = Link(parse_url(url), Codec(own, compid), self._on_message, security=security)
        self._discover = target is None
        self.target: tuple[int, int] = target if target is not None else (0, 0)
        self.heartbeat: MAVLinkMessage | None = None
        self.statustexts: list[str] = []  # the last 20
        self.statustext_count = 0
        self._heartbeat_event = asyncio.Event()
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._params: dict[str, list[asyncio.Future[MAVLinkMessage]]] = {}
        self._param_types: dict[str, int] = {}
        self._listeners: dict[str, list[Listener]] = {}
        self._any_listeners: dict[str, list[Listener]] = {}
        self._attitude_listeners: list[AttitudeListener] = []
        self._close_lane: Callable[[], None] | None = None
        self._hb_task: asyncio.Task[None] | None = None
        self._target_seq = SequenceGaps()  # frames of the target system never delivered

    # -- lifecycle ---------------------------------------------------------------------------
    async def open(self, *, heartbeats: bool = True) -> None:
        """Open the link; ``heartbeats=False``: the caller runs :meth:`heartbeat_loop` in its own task group."""
        await self.link.open()
        if heartbeats:
            self._hb_task = asyncio.create_task(self.heartbeat_loop())

    async def close(self) -> None:
        if self._hb_task is not None:
            self._hb_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._hb_task
        await self.link.close()

    async def __aenter__(self) -> AutopilotSession:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def heartbeat_loop(self) -> None:
        """Our HEARTBEAT at 1 Hz, forever (a companion computer: ONBOARD_CONTROLLER, autopilot INVALID)."""
        msg = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
        )
        while True:
            self.link.send(msg)
            await asyncio.sleep(1.0)

    # -- what we know of the autopilot -------------------------------------------------------
    @property
    def flavour(self) -> Flavour | None:
        hb = self.heartbeat
        if hb is None:
            return None
        return "px4" if hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 else "ardupilot"

    @property
    def mode(self) -> str | None:
        """The flight mode as pymavlink's mavutil names it (``OFFBOARD``, ``GUIDED``, …)."""
        return None if self.heartbeat is None else str(mavutil.mode_string_v10(self.heartbeat))

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    async def wait_heartbeat(self, timeout: float = 10.0) -> MAVLinkMessage:
        try:
            await asyncio.wait_for(self._heartbeat_event.wait(), timeout)
        except TimeoutError:
            who = "an autopilot" if self._discover else f"system {self.target[0]} component {self.target[1]}"
            raise LinkTimeoutError(f"no HEARTBEAT from {who} on {self.link.url} within {timeout:g} s") from None
        assert self.heartbeat is not None
        return self.heartbeat

    async def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Wait until ``predicate()`` holds, re-checked on every HEARTBEAT."""
        deadline = asyncio.get_running_loop().time() + timeout
        while not predicate():
            left = deadline - asyncio.get_running_loop().time()
            if left <= 0:
                raise LinkTimeoutError(f"timed out after {timeout:g} s waiting for {what} (mode {self.mode})")
            self._heartbeat_event.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._heartbeat_event.wait(), min(left, 1.5))

    # -- subscriptions -----------------------------------------------------------------------
    def subscribe_any(self, mtype: str, fn: Listener) -> Callable[[], None]:
        """Call ``fn`` for every ``mtype`` received from *any* system (a ground station addressing our
        parameter server), not only from the autopilot; returns the unsubscribe function."""
        self._any_listeners.setdefault(mtype, []).append(fn)
        return lambda: self._any_listeners[mtype].remove(fn)

    def subscribe(self, mtype: str, fn: Listener) -> Callable[[], None]:
        """Call ``fn(msg)`` for every ``mtype`` message from the target; returns the unsubscriber."""
        self._listeners.setdefault(mtype, []).append(fn)
        return lambda: self._listeners.get(mtype, []).remove(fn)

    def subscribe_attitude(self, fn: AttitudeListener) -> Callable[[], None]:
        """Call ``fn(fields)`` for every ATTITUDE of the target, as its fields (:data:`AttitudeFields`): the flight
        loop's per-sample entry. Once the first one has come through the generic path, the link's fast lane
        (:meth:`Link.add_lane`) brings the rest — no message object, no dispatch. Returns the unsubscriber."""
        self._attitude_listeners.append(fn)

        def unsubscribe() -> None:
            self._attitude_listeners.remove(fn)
            if not self._attitude_listeners and self._close_lane is not None:
                self._close_lane()
                self._close_lane = None

        return unsubscribe

    def _attitude_frame(self, frame: bytes) -> bool:
        """The fast lane's handler: one ATTITUDE frame of the target (ids and address checked by the link)."""
        if self._listeners.get("ATTITUDE") or self._any_listeners.get("ATTITUDE"):
            msg = attitude_message(frame)
            if msg is None:
                return False
            self._on_message(self.link, msg)  # somebody wants the message object: the generic dispatch, all of it
            return True
        fields = attitude_fields(frame)
        if fields is None:
            return False
        self._target_seq.feed(frame[4])
        for fn in self._attitude_listeners:
            fn(fields)
        return True

    def send(self, msg: MAVLinkMessage) -> None:
        """To every peer of the link (heartbeats, telemetry, parameter values)."""
        self.link.send(msg)

    def send_to_autopilot(self, msg: MAVLinkMessage) -> None:
        """To the autopilot only (setpoints, commands, parameter requests): the peer it was heard from."""
        self.link.send(msg, to=self.target)

    def send_attitude_target(
        self,
        time_boot_ms: int,
        type_mask: int,
        q: tuple[float, float, float, float],
        rates: tuple[float, float, float],
        thrust: float,
    ) -> None:
        """SET_ATTITUDE_TARGET to the autopilot only, packed straight to bytes by the link's codec (the flight
        loop's every answer: no message object)."""
        target = self.target
        self.link.send_bytes(self.link.codec.attitude_target(time_boot_ms, target, type_mask, q, rates, thrust), target)

    # -- commands ----------------------------------------------------------------------------
    async def command(self, command: int, *params: float, timeout: float = 1.0, retries: int | None = None) -> int:
        """COMMAND_LONG to the target; the MAV_RESULT of its ACK (retried like MAVSDK does: ``retries`` tries,
        default the session's)."""
        retries = self.retries if retries is None else retries
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7 or not all(math.isfinite(x) for x in p):
            raise ValueError(f"command {command}: need up to 7 finite parameters, got {params!r}")
        for attempt in range(retries):
            fut: asyncio.Future[int] = asyncio.get_running_loop().create_future()
            self._acks[command] = fut
            self.send_to_autopilot(mavlink.MAVLink_command_long_message(*self.target, command, attempt, *p))
            try:
                return await asyncio.wait_for(fut, timeout)
            except TimeoutError:
                continue
            finally:
                self._acks.pop(command, None)
        raise LinkTimeoutError(f"no COMMAND_ACK for command {command} after {retries} tries")

    async def command_ok(self, command: int, *params: float, timeout: float = 1.0) -> None:
        result = await self.command(command, *params, timeout=timeout)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise _rejected(command, result)

    # -- parameters --------------------------------------------------------------------------
    async def _param_request(self, name: str, send: Callable[[], None], timeout: float, retries: int | None) -> Any:
        retries = self.retries if retries is None else retries
        for _ in range(retries):
            fut: asyncio.Future[MAVLinkMessage] = asyncio.get_running_loop().create_future()
            self._params.setdefault(name, []).append(fut)
            send()
            try:
                return await asyncio.wait_for(fut, timeout)
            except TimeoutError:
                continue
            finally:
                waiters = self._params.get(name, [])
                if fut in waiters:
                    waiters.remove(fut)
        raise LinkTimeoutError(f"no PARAM_VALUE for {name} after {retries} tries")

    def _decoded(self, pv: MAVLinkMessage) -> float:
        return decode_param_value(self.flavour or "px4", float(pv.param_value), int(pv.param_type))

    async def get_param(self, name: str, timeout: float = 1.0, retries: int | None = None) -> float:
        """Read one parameter by name; integers decoded by the flavour's encoding."""
        pv = await self._param_request(
            name,
            lambda: self.send_to_autopilot(mavlink.MAVLink_param_request_read_message(*self.target, name.encode(), -1)),
            timeout,
            retries,
        )
        return self._decoded(pv)

    async def set_param(self, name: str, value: float, timeout: float = 1.0, retries: int | None = None) -> float:
        """Set a parameter and confirm it from the PARAM_VALUE answer; raise ParamRefusedError if refused."""
        pv = await self._set_and_answer(name, value, timeout, retries)
        got = self._decoded(pv)
        if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
            raise ParamRefusedError(f"{name}: asked for {value:g}, the autopilot kept {got:g}")
        return got

    async def trigger_param(self, name: str, value: float, timeout: float = 1.0, retries: int | None = None) -> None:
        """Set a trigger parameter (one that reads back its rest value, like sim-bridge's SIM_RESET).

        Sent again until the PARAM_VALUE that answers the set arrives — the trigger must be harmless to
        repeat — so a lost PARAM_SET is not mistaken for a done one (a read would answer the rest
        value either way). The value read back is not compared.
        """
        await self._set_and_answer(name, value, timeout, retries)

    async def _set_and_answer(self, name: str, value: float, timeout: float, retries: int | None) -> Any:
        """PARAM_SET ``name`` in the type the autopilot reports it in, re-sent until a PARAM_VALUE answers."""
        if not math.isfinite(value):
            raise ValueError(f"{name}: {value!r} is not a finite number")
        if name not in self._param_types:
            await self.get_param(name, timeout, retries)
        ptype = self._param_types[name]
        wire = encode_param_value(self.flavour or "px4", value, ptype)
        return await self._param_request(
            name,
            lambda: self.send_to_autopilot(mavlink.MAVLink_param_set_message(*self.target, name.encode(), wire, ptype)),
            timeout,
            retries,
        )

    # -- receiving ---------------------------------------------------------------------------
    def _adopt(self, msg: MAVLinkMessage) -> None:
        self.target = (msg.get_srcSystem(), msg.get_srcComponent())
        self._discover = False
        if self._follow_sysid:
            self.link.codec.mav.srcSystem = self.target[0]
        log.info("autopilot found: system %d component %d on %s", *self.target, self.link.url)

    @property
    def target_lost(self) -> int:
        """Frames of the target system numbered but never received (MAVLink sequence gaps, per system)."""
        return self._target_seq.missing

    def _on_message(self, link: Link, msg: MAVLinkMessage) -> None:
        mtype = msg.get_type()
        if self._discover and mtype == "HEARTBEAT" and is_autopilot(msg):
            self._adopt(msg)
        for fn in self._any_listeners.get(mtype, ()):
            fn(msg)
        if msg.get_srcSystem() == self.target[0]:
            self._target_seq.feed(msg.get_seq())
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return
        if mtype == "HEARTBEAT":
            self.heartbeat = msg
            self._heartbeat_event.set()
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
            self.statustexts = [*self.statustexts[-19:], text.rstrip("\0")]
            self.statustext_count += 1
        elif mtype == "COMMAND_ACK":
            fut = self._acks.get(int(msg.command))
            if fut is not None and not fut.done():
                fut.set_result(int(msg.result))
        elif mtype == "PARAM_VALUE":
            name = param_id_str(msg.param_id)
            self._param_types[name] = int(msg.param_type)
            for fut in self._params.pop(name, []):
                if not fut.done():
                    fut.set_result(msg)
        elif mtype == "ATTITUDE" and self._attitude_listeners:
            fields = attitude_of(msg)
            for afn in self._attitude_listeners:
                afn(fields)
            if self._close_lane is None:  # the target's route is bound now: its next ATTITUDEs take the lane
                self._close_lane = self.link.add_lane(self.target, ATTITUDE_ID, self._attitude_frame)
        for fn in self._listeners.get(mtype, ()):
            fn(msg)

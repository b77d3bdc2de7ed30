"""A small synchronous ground station on an autopilot's GCS link, for scripts and checks beside a flight.

What a script next to `offboard run` needs from the vehicle, done the way a ground station does it: heartbeats
at 1 Hz (PX4 routes nothing to a silent listener), message intervals asked with MAV_CMD_SET_MESSAGE_INTERVAL,
parameters read and set in the autopilot's own encoding (the type taken from its PARAM_VALUE, integers
byte-wise on PX4 — :mod:`offboard.link.params`), ATTITUDE timed by the autopilot's clock (``time_boot_ms``: a
SITL slower than real time on a loaded machine flies the same schedule in more wall seconds), and leaving the
vehicle landed and disarmed. Used by ``benchmarks/bench_disturbance.py`` and the ``sitl`` test group. Blocking
(pymavlink); not part of the flight service, which has its own asyncio link.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
from pymavlink import mavutil

from offboard.errors import OffboardError
from offboard.link.flavours import flavour_for_autopilot
from offboard.link.frames import euler_from_quat
from offboard.link.params import decode_param_value, encode_param_value

__all__ = ["GroundStation", "GroundStationError"]

M = mavutil.mavlink
_DEFAULT_STREAMS = {M.MAVLINK_MSG_ID_ATTITUDE: 50.0}


class GroundStationError(OffboardError):
    """The autopilot did not answer as asked (no heartbeat, no PARAM_VALUE, not in the mode within the time)."""


class GroundStation:
    """Connect to ``url`` as system 255, component 190; wait for the autopilot's HEARTBEAT (its system id and
    flavour from there); ask for ``streams`` (message id → Hz)."""

    def __init__(self, url: str, *, streams: Mapping[int, float] = _DEFAULT_STREAMS, timeout_s: float = 30.0) -> None:
        self.url = url
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega")
        self._stop = threading.Event()
        threading.Thread(target=self._heartbeats, daemon=True, name="gcs-heartbeat").start()
        hb = self._first_autopilot_heartbeat(timeout_s)
        self.sysid: int = hb.get_srcSystem()
        self.flavour = flavour_for_autopilot(hb.autopilot).name
        self.m.target_system, self.m.target_component = self.sysid, 1
        self._ptypes: dict[str, int] = {}
        for msgid, hz in streams.items():
            self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz)

    def _first_autopilot_heartbeat(self, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            hb = self.m.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 1.0))
            if hb is not None and hb.get_srcComponent() == 1 and hb.type != M.MAV_TYPE_GCS:
                return hb
        self.close()
        raise GroundStationError(f"no HEARTBEAT from an autopilot on {self.url} within {timeout_s:g} s")

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._stop.wait(1.0)

    def close(self) -> None:
        self._stop.set()
        self.m.close()

    def command(self, command: int, *params: float) -> None:
        """COMMAND_LONG to the autopilot (up to seven parameters, the rest 0); no wait for the ACK."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.m.mav.command_long_send(self.sysid, 1, command, 0, *p)

    def drain(self) -> None:
        """Drop what has arrived: what comes next is new."""
        while self.m.recv_match(blocking=False) is not None:
            pass

    def heartbeat(self, timeout_s: float = 3.0) -> Any:
        """The autopilot's next HEARTBEAT."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            hb = self.m.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 1.0))
            if hb is not None and hb.get_srcComponent() == 1 and hb.get_srcSystem() == self.sysid:
                return hb
        raise GroundStationError(f"no HEARTBEAT from the autopilot within {timeout_s:g} s")

    def wait_mode(self, name: str, timeout_s: float = 10.0) -> Any:
        """Wait until the autopilot's HEARTBEAT says mode ``name`` (as pymavlink spells it); that HEARTBEAT."""
        deadline = time.monotonic() + timeout_s
        seen = None
        while time.monotonic() < deadline:
            hb = self.heartbeat()
            seen = mavutil.mode_string_v10(hb)
            if seen == name:
                return hb
        raise GroundStationError(f"not in {name} within {timeout_s:g} s (in {seen})")

    def param(self, name: str, value: float | None = None, *, tries: int = 10) -> float:
        """Read parameter ``name`` (``value`` None) or set it, in the type the autopilot reports for it; the
        value the autopilot confirms (a refused set answers with the unchanged value: compare)."""
        ptype: int | None = None
        for _ in range(tries):
            if value is None or ptype is None:
                self.m.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            else:
                wire = encode_param_value(self.flavour, value, ptype)
                self.m.mav.param_set_send(self.sysid, 1, name.encode(), wire, ptype)
            p = self._param_value(name, 1.0)
            if p is None:
                continue
            self._ptypes[name] = int(p.param_type)
            if value is None or ptype is not None:
                return decode_param_value(self.flavour, p.param_value, p.param_type)
            ptype = p.param_type  # known now: set it next round
        raise GroundStationError(f"no PARAM_VALUE for {name} after {tries} tries")

    def send_param(self, name: str, value: float) -> None:
        """Set ``name`` without waiting for the autopilot's confirmation (a disturbance streamed while ATTITUDE is
        read: :meth:`attitude`'s ``each``), in the type :meth:`param` last saw for it, or read now if none (which
        skips the messages that arrive meanwhile: read or set it once before streaming). The echoes are left unread."""
        if name not in self._ptypes:
            self.param(name, tries=2)  # records its type
        ptype = self._ptypes[name]
        self.m.mav.param_set_send(self.sysid, 1, name.encode(), encode_param_value(self.flavour, value, ptype), ptype)

    def _param_value(self, name: str, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            p = self.m.recv_match(type="PARAM_VALUE", blocking=True, timeout=left)
            if p is not None and p.param_id == name and p.get_srcSystem() == self.sysid:
                return p
        return None

    def collect(self, seconds: float, types: Iterable[str] = ("ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT",
                                                                "STATUSTEXT")) -> list[Any]:
        """``seconds`` (wall clock) of the autopilot's messages of ``types``."""
        wanted = list(types)
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.m.recv_match(type=wanted, blocking=True, timeout=left)
            if msg is not None and msg.get_srcComponent() == 1 and msg.get_srcSystem() == self.sysid:
                out.append(msg)
        return out

    def attitude(self, seconds: float, *, max_wall_factor: float = 3.0,
                 each: Callable[[float], None] | None = None,
                 truth: list[tuple[float, float, float, float]] | None = None) -> np.ndarray:
        """Rows (t s, roll, pitch, yaw rad) of ATTITUDE covering ``seconds`` of the autopilot's clock
        (time_boot_ms), in at most ``max_wall_factor`` times that of wall time. ``each`` is called with every
        row's time (s, the autopilot's clock) as it arrives: a schedule kept on the vehicle's clock. ``truth``:
        appended with the simulator's ground truth meanwhile, (t s, roll, pitch, yaw rad) of each
        HIL_STATE_QUATERNION (PX4 SITL streams it when asked; its own clock, time_usec) or SIMSTATE (ArduPilot
        SITL's physics; it carries no time: the last ATTITUDE's is given)."""
        rows: list[tuple[float, float, float, float]] = []
        deadline = time.monotonic() + max_wall_factor * seconds
        kinds = ["ATTITUDE", "HIL_STATE_QUATERNION", "SIMSTATE"] if truth is not None else "ATTITUDE"
        while (left := deadline - time.monotonic()) > 0:
            a = self.m.recv_match(type=kinds, blocking=True, timeout=min(left, 1.0))
            if a is None or a.get_srcComponent() != 1 or a.get_srcSystem() != self.sysid:
                continue
            kind = a.get_type()
            if kind == "HIL_STATE_QUATERNION" and truth is not None:
                truth.append((a.time_usec / 1e6, *euler_from_quat(tuple(a.attitude_quaternion))))
                continue
            if kind == "SIMSTATE" and truth is not None:
                truth.append((rows[-1][0] if rows else math.nan, a.roll, a.pitch, a.yaw))
                continue
            rows.append((a.time_boot_ms / 1000.0, a.roll, a.pitch, a.yaw))
            if each is not None:
                each(rows[-1][0])
            if rows[-1][0] - rows[0][0] >= seconds:
                break
        return np.array(rows).reshape(-1, 4)

    def land_and_disarm(self, timeout_s: float = 120.0) -> None:
        """Leave the vehicle as found: land (PX4: NAV_LAND; ArduPilot: LAND mode) and wait for its own disarm."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.flavour == "px4":
                self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
            else:
                self.command(M.MAV_CMD_DO_SET_MODE, 1, 9)  # custom mode 9: LAND
            if not self.heartbeat().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                return
            time.sleep(2.0)
        raise GroundStationError(f"the vehicle did not land and disarm within {timeout_s:g} s")

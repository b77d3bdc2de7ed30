"""`offboard bench loop`: the loop's latency and rate against a sim-bridge it starts, through a timing UDP
relay on loopback, for our service and for the peers measured the same way.

    sim-bridge (udpout) → relay → peer (udpin)      the relay stamps each ATTITUDE datagram on its way in
    sim-bridge          ← relay ← peer              and each SET_ATTITUDE_TARGET on its way out

Latency = time between an ATTITUDE leaving the relay and the setpoint carrying the same time_boot_ms
arriving back (decode, controller, encode and two loopback hops). The relay reads the MAVLink 2 header
bytes only (msgid, and time_boot_ms at the start of both payloads), so it costs a few µs. A sample is
*missed* when no setpoint answers it. CPU share and resident memory come from /proc of each process.

Peers: ``ours`` — `offboard run --engage --arm --configure` (rates output, the shipped design at the rate);
``pymavlink`` — a minimal loop (recv_match ATTITUDE → set_attitude_target_send); ``floor`` — a client
that answers each ATTITUDE datagram with a pre-encoded setpoint carrying its time_boot_ms and a recomputed
CRC, without decoding anything (it measures the transport's floor); ``mavsdk`` — MAVSDK 4.x (its native
API, as a companion computer): ``set_attitude_rate`` per ``telemetry.attitude_euler``. MAVSDK stamps
setpoints with its own clock, so its setpoint answers the latest unanswered ATTITUDE; its offboard plugin
also re-sends the last setpoint at 20 Hz by itself, and a re-send that beats the answer is counted as it (a
few per cent of samples at 250 Hz: it flatters MAVSDK).

Every peer flies the same thing: after a second of setpoints it switches the vehicle to OFFBOARD and arms it
(the floor blindly, the others until HEARTBEAT shows it). A disarmed sim-bridge skips its physics, so a peer
that left it disarmed would share the two cores with a bridge using a quarter less CPU than ours does.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from offboard.buildinfo import compiled_modules
from offboard.errors import UsageError
from offboard.link.socket_drops import drops_at_port

__all__ = ["PEERS", "TimingRelay", "bench_loop", "free_port", "process_usage"]

PEERS = ("ours", "pymavlink", "floor", "mavsdk")
_ATTITUDE = b"\x1e\x00\x00"
_SETPOINT = b"\x52\x00\x00"
_HEARTBEAT = b"\x00\x00\x00"
_PX4_OFFBOARD = 6  # PX4 main mode (custom_mode bits 16..23)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class TimingRelay(threading.Thread):
    """bridge → relay → peer and back; stamps ATTITUDE in and the SET_ATTITUDE_TARGET with its time_boot_ms out."""

    def __init__(
        self,
        *,
        measuring: bool = False,
        on_setpoint: Callable[[bytes], None] | None = None,
        match_latest: bool = False,
    ) -> None:
        """``on_setpoint``: called (on the relay's thread) with every datagram the peer sends towards the bridge;
        ``match_latest``: a setpoint answers the latest unanswered ATTITUDE (a peer that stamps setpoints with
        its own clock, as MAVSDK does) instead of the one whose time_boot_ms it carries."""
        super().__init__(daemon=True)
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", 0))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.bridge_port = int(self.a.getsockname()[1])
        self.peer_port = free_port()
        self.sent_at: dict[bytes, float] = {}
        self.latency_s: list[float] = []
        self.attitudes = 0
        self.answered = 0
        self.to_peer = 0  # every datagram passed, each way
        self.from_peer = 0
        self.to_peer_span: tuple[int, int] | None = None  # to_peer at the peer's first and last datagram
        self.measuring = measuring
        self.on_setpoint = on_setpoint
        self.match_latest = match_latest
        self._latest: float | None = None
        self.first_ms: int | None = None
        self.last_ms: int | None = None
        self.heartbeats = 0  # the vehicle's HEARTBEATs while measuring, and of them armed in OFFBOARD
        self.heartbeats_flying = 0
        self.stop = threading.Event()

    def close(self) -> None:
        """Stop the thread; its sockets close with it."""
        self.stop.set()
        if self.is_alive():
            self.join(timeout=2)

    def run(self) -> None:
        try:
            self._relay()
        finally:
            self.a.close()
            self.b.close()

    def _relay(self) -> None:
        bridge = None
        peer = ("127.0.0.1", self.peer_port)
        while not self.stop.is_set():
            ready, _, _ = select.select([self.a, self.b], [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                now = time.perf_counter()
                v2 = len(data) >= 14 and data[0] == 0xFD
                if s is self.a:
                    bridge = addr
                    with contextlib.suppress(OSError):
                        self.b.sendto(data, peer)
                        self.to_peer += 1
                    if v2 and data[7:10] == _HEARTBEAT and data[6] == 1 and self.measuring:
                        hb = data[10:-2] + bytes(9)  # custom_mode u32, type, autopilot, base_mode, … (zeros trimmed)
                        self.heartbeats += 1
                        armed = hb[6] & 0x80  # MAV_MODE_FLAG_SAFETY_ARMED
                        self.heartbeats_flying += bool(armed and (hb[2] == _PX4_OFFBOARD))
                    if v2 and data[7:10] == _ATTITUDE and self.measuring:
                        key = data[10:14]
                        self.sent_at[key] = now
                        self._latest = now
                        self.attitudes += 1
                        ms = int.from_bytes(key, "little")
                        self.first_ms = ms if self.first_ms is None else self.first_ms
                        self.last_ms = ms
                elif bridge is not None:
                    self.from_peer += 1
                    first = self.to_peer if self.to_peer_span is None else self.to_peer_span[0]
                    self.to_peer_span = (first, self.to_peer)
                    with contextlib.suppress(OSError):
                        self.a.sendto(data, bridge)
                    if self.on_setpoint is not None:
                        self.on_setpoint(data)
                    if v2 and data[7:10] == _SETPOINT:
                        if self.match_latest:
                            t0, self._latest = self._latest, None
                        else:
                            t0 = self.sent_at.pop(data[10:14], None)
                        if t0 is not None:
                            self.latency_s.append(now - t0)
                            self.answered += 1


def process_usage(pid: int) -> tuple[float, float]:
    """(CPU seconds used, resident MB) of a process, from /proc."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            rss = next((int(line.split()[1]) / 1024.0 for line in f if line.startswith("VmRSS:")), float("nan"))
    except (OSError, StopIteration, IndexError, ValueError):
        return float("nan"), float("nan")
    return cpu, rss


_PYMAVLINK_PEER = """
import sys, time
from pymavlink import mavutil
port, rate = int(sys.argv[1]), float(sys.argv[2])
c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191,
                               dialect="ardupilotmega")
c.wait_heartbeat(timeout=15)
c.mav.command_long_send(1, 1, 511, 0, 30, 1e6 / rate, 0, 0, 0, 0, 0)
q = [1.0, 0.0, 0.0, 0.0]
check = time.monotonic() + 1.0
while True:
    m = c.recv_match(type="ATTITUDE", blocking=True, timeout=5)
    if m is None:
        break
    c.mav.set_attitude_target_send(m.time_boot_ms, 1, 1, 128, q, 0.0, 0.0, 0.0, 0.5)
    if time.monotonic() >= check:  # after a second of setpoints, OFFBOARD and arm, until HEARTBEAT shows both
        check += 1.0
        if c.flightmode != "OFFBOARD":
            c.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        elif not c.motors_armed():
            c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
"""

_FLOOR_PEER = """
import socket, sys, time
from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mav
port, rate = int(sys.argv[1]), float(sys.argv[2])
m = mav.MAVLink(None, srcSystem=1, srcComponent=191)
ask = m.command_long_encode(1, 1, 511, 0, 30, 1e6 / rate, 0, 0, 0, 0, 0).pack(m)
offboard = m.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0).pack(m)
arm = m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(m)
canned = bytearray(m.set_attitude_target_encode(0, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(m))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", port))
s.settimeout(5)
data, addr = s.recvfrom(65536)
s.sendto(ask, addr)
t0 = time.monotonic()
blind = [(t0 + 1.0, offboard), (t0 + 1.5, arm), (t0 + 2.0, offboard), (t0 + 2.5, arm)]  # it reads no answers
while True:
    try:
        data, addr = s.recvfrom(65536)
    except socket.timeout:
        break
    if data[0] == 0xFD and data[7:10] == b"\\x1e\\x00\\x00":
        canned[10:14] = data[10:14]
        crc = mcrf4xx(bytes(canned[1:-2]) + b"\\x31")  # CRC_EXTRA of SET_ATTITUDE_TARGET
        canned[-2], canned[-1] = crc & 0xFF, crc >> 8
        s.sendto(canned, addr)
        if blind and time.monotonic() >= blind[0][0]:
            s.sendto(blind.pop(0)[1], addr)
"""


_MAVSDK_PEER = """
import asyncio, sys
from mavsdk import ComponentType
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import AttitudeRate
port, rate = int(sys.argv[1]), float(sys.argv[2])

async def main():
    cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(cfg) as mav:
        await mav.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mav.first_autopilot(timeout_s=15.0)
        tel, off = TelemetryAsync(system), OffboardAsync(system)
        await tel.set_rate_attitude_euler(rate)
        hold = AttitudeRate(0.0, 0.0, 0.0, 0.5)
        await off.set_attitude_rate(hold)

        async def engage():  # as any offboard client: setpoints first, then OFFBOARD, then arm
            await asyncio.sleep(1.0)
            for step in (off.start, ActionAsync(system).arm):
                try:
                    await step()
                except Exception as exc:
                    print("mavsdk peer:", exc, file=sys.stderr)

        task = asyncio.create_task(engage())
        async for _ in tel.subscribe_attitude_euler():
            await off.set_attitude_rate(hold)

asyncio.run(main())
"""


def _start_peer(peer: str, port: int, rate_hz: float, rt_priority: int | None = None) -> subprocess.Popen[bytes]:
    py = sys.executable
    if peer == "ours":
        cmd = [py, "-m", "offboard.cli", "run", "--connect", f"udpin:127.0.0.1:{port}", "--engage", "--arm",
               "--configure", "--rate", f"{rate_hz:g}", "--log-level", "WARNING", "--no-persist"]
        if rt_priority is not None:
            cmd += ["--rt-priority", str(rt_priority)]
    elif peer == "pymavlink":
        cmd = [py, "-c", _PYMAVLINK_PEER, str(port), f"{rate_hz:g}"]
    elif peer == "floor":
        cmd = [py, "-c", _FLOOR_PEER, str(port), f"{rate_hz:g}"]
    elif peer == "mavsdk":
        cmd = [py, "-c", _MAVSDK_PEER, str(port), f"{rate_hz:g}"]
    else:
        raise ValueError(f"peer must be one of {', '.join(PEERS)}")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if rt_priority is not None and peer != "ours":  # as `chrt -f -p N PID` would: its main thread
        try:
            os.sched_setscheduler(proc.pid, os.SCHED_FIFO, os.sched_param(rt_priority))
        except PermissionError:
            proc.kill()
            proc.wait()
            raise UsageError(f"--rt-priority {rt_priority}: SCHED_FIFO not permitted (root or CAP_SYS_NICE)") from None
    return proc


def bench_loop(
    rate_hz: float, seconds: float, peer: str = "ours", warmup_s: float = 3.0, *, rt_priority: int | None = None
) -> dict[str, Any]:
    relay = TimingRelay(match_latest=peer == "mavsdk")
    relay.start()
    try:
        peer_proc = _start_peer(peer, relay.peer_port, rate_hz, rt_priority)
    except BaseException:
        relay.close()
        raise
    time.sleep(0.3)
    bridge = subprocess.Popen([sys.executable, "-m", "sim_bridge.cli", "--flavour", "px4", "--log-level",
                               "WARNING", "--connect", f"udpout:127.0.0.1:{relay.bridge_port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(warmup_s)
        cpu0 = {n: process_usage(p.pid) for n, p in (("peer", peer_proc), ("bridge", bridge))}
        drops0 = drops_at_port(relay.peer_port)
        t0 = time.monotonic()
        relay.measuring = True
        time.sleep(seconds)
        relay.measuring = False
        wall = time.monotonic() - t0
        time.sleep(0.05)
        cpu1 = {n: process_usage(p.pid) for n, p in (("peer", peer_proc), ("bridge", bridge))}
        drops1 = drops_at_port(relay.peer_port)
    finally:
        relay.close()
        for p in (peer_proc, bridge):
            p.terminate()
        for p in (peer_proc, bridge):
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    lat = sorted(relay.latency_s)
    q = statistics.quantiles(lat, n=100) if len(lat) >= 2 else [float("nan")] * 99
    span_s = ((relay.last_ms or 0) - (relay.first_ms or 0)) / 1000.0
    return {
        "peer": peer,
        "rate_hz_asked": rate_hz,
        "rate_hz": (relay.attitudes - 1) / span_s if span_s > 0 else 0.0,
        "seconds": round(wall, 3),
        "samples": relay.attitudes,
        "answered": relay.answered,
        "samples_missed_fraction": 1.0 - relay.answered / relay.attitudes if relay.attitudes else 1.0,
        "latency_us": {"p50": q[49] * 1e6, "p99": q[98] * 1e6, "max": lat[-1] * 1e6 if lat else float("nan")},
        "cpu_share": {n: (cpu1[n][0] - cpu0[n][0]) / wall for n in cpu0},
        "rss_mb_start": cpu0["peer"][1],
        "rss_mb_end": cpu1["peer"][1],
        "flying_fraction": relay.heartbeats_flying / relay.heartbeats if relay.heartbeats else 0.0,
        # ours runs in a child of this interpreter, same path: what imports compiled here does there
        "compiled_modules": compiled_modules() if peer == "ours" else [],
        "rt_priority": rt_priority,
        # datagrams the kernel dropped unread at the peer's socket while measuring (None: it does not say)
        "peer_socket_drops": drops1 - drops0 if drops0 is not None and drops1 is not None else None,
    }

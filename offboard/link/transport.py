"""MAVLink links over asyncio sockets, addressed by pymavlink-style connection strings.

* ``udpout:HOST:PORT`` — send to HOST:PORT from an ephemeral local port, and also answer every
  address that sends to us (PX4 SITL's offboard link behaves so: it targets 14540 and replies
  to whoever talks to it).
* ``udpin:HOST:PORT`` (or ``udp:``) — listen on HOST:PORT and answer the senders.
* ``tcpin:HOST:PORT`` — TCP server; every accepted connection is a peer of the link.
* ``tcp:HOST:PORT`` — TCP client.
* ``DEVICE[,BAUD]`` (``/dev/ttyACM0,921600``, as pymavlink writes it) or ``serial:DEVICE:BAUD`` — a
  serial port (pyserial), read without blocking from the event loop; default 57600 baud.

A :class:`Link` turns bytes into messages with one parser per peer, and messages into bytes
with the link's own sequence number. It never raises on bad input; it counts it.

Routing (MAVLink's own rule): a message for one system (``send(msg, to=(sysid, compid))``) goes
only to the peer that system was heard from, not to every peer of the link; broadcasts
(heartbeats, telemetry, parameter values) go to all. A (system, component) is bound to the first
peer it was heard from while that peer lives: the same ids arriving from a second address are
dropped and counted (``route_conflicts``) — otherwise one spoofed frame would redirect our
setpoints and feed the controller. Peers a UDP link learned from their traffic expire after
``PEER_EXPIRY_S`` of silence (a ``udpout`` target never does), which frees their bindings.

Who may talk to it: :class:`~offboard.link.security.LinkSecurity` (signing, a sysid allowlist).

The fast lane (:meth:`Link.add_lane`): the flight loop's one hot message — ATTITUDE from the autopilot,
up to 1000 a second — skips the generic path (parser, message object, dispatch) once the route is
known: a whole, unsigned MAVLink 2 datagram with the autopilot's ids and that message id, from the
address the autopilot is bound to, goes straight from the socket callback to one handler as bytes.
Everything the generic path guarantees still holds for it: the same address binding (the same ids
from elsewhere take the generic path and are refused there), the CRC (the handler checks it;
failures are counted as malformed), the flight record, and the peer's liveness. Anything else —
the first frames, signed ones, TCP and serial — takes the generic path as before.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from offboard.errors import UsageError
from offboard.link.mavlink import Codec, MAVLinkMessage, Parser
from offboard.link.security import LinkSecurity, new_signing_state
from offboard.link.socket_drops import udp_drops

__all__ = ["Link", "LinkUrl", "parse_url"]

log = logging.getLogger(__name__)

Scheme = Literal["udpout", "udpin", "tcpin", "tcp", "serial"]
Peer = tuple[str, int]
MAX_UDP_PEERS = 16
PEER_EXPIRY_S = 10.0  # a learned UDP peer silent this long is no longer sent to
_FIXED = float("inf")


@dataclass(frozen=True, slots=True)
class LinkUrl:
    scheme: Scheme
    host: str
    port: int

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.host},{self.port}"
        return f"{self.scheme}:{self.host}:{self.port}"


DEFAULT_BAUD = 57600


def _parse_serial(url: str) -> LinkUrl:
    text = url.strip()
    if text.startswith("serial:"):
        device, _, baud_s = text[len("serial:"):].rpartition(":")
        if not device:
            device, baud_s = baud_s, ""
    else:
        device, _, baud_s = text.partition(",")
    try:
        baud = int(baud_s) if baud_s else DEFAULT_BAUD
    except ValueError:
        raise UsageError(f"connection {url!r}: baud rate {baud_s!r} is not a number") from None
    if not device or baud <= 0:
        raise UsageError(f"connection {url!r}: expected DEVICE[,BAUD], e.g. /dev/ttyACM0,921600")
    return LinkUrl("serial", device, baud)


def parse_url(url: str) -> LinkUrl:
    """Parse ``scheme:host:port`` or a serial ``DEVICE[,BAUD]``; raise UsageError (a ValueError) otherwise."""
    if url.strip().startswith(("/", "serial:", "COM")):
        return _parse_serial(url)
    parts = url.strip().split(":")
    forms = "udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT, DEVICE,BAUD"
    if len(parts) != 3:
        raise UsageError(f"connection {url!r}: expected one of {forms}")
    scheme, host, port_s = parts
    scheme = {"udp": "udpin"}.get(scheme, scheme)
    if scheme not in ("udpout", "udpin", "tcpin", "tcp"):
        raise UsageError(f"connection {url!r}: unknown scheme {parts[0]!r}; expected one of {forms}")
    try:
        port = int(port_s)
    except ValueError:
        raise UsageError(f"connection {url!r}: port {port_s!r} is not a number") from None
    if not 0 <= port < 65536 or (port == 0 and scheme not in ("udpin", "tcpin")):
        raise UsageError(f"connection {url!r}: port {port} out of range (0 = any free port, for udpin/tcpin only)")
    if not host:
        raise UsageError(f"connection {url!r}: empty host")
    return LinkUrl(scheme, host, port)  # type: ignore[arg-type]


MessageHandler = Callable[["Link", MAVLinkMessage], None]
FrameHandler = Callable[[bytes], bool]  # a whole frame → False if it is malformed (its CRC failed)


class _Lane:
    """One fast lane: frames of one message id from one (sysid, compid), from the address it is bound to."""

    __slots__ = ("frames", "handle", "key", "peer", "seen", "src")

    def __init__(self, src: tuple[int, int], msgid: int, handle: FrameHandler) -> None:
        self.src = src
        self.key = bytes((src[0], src[1], msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16))  # header bytes 5..9
        self.handle = handle
        self.peer: Peer | None = None  # the UDP address src is bound to, once known
        self.frames = 0  # frames taken, good or bad
        self.seen = 0  # frames at the last liveness check


class Link:
    """One MAVLink link (one ``--connect``), with its peers, parsers and encoder."""

    def __init__(
        self,
        url: LinkUrl,
        codec: Codec,
        on_message: MessageHandler,
        index: int = 0,
        security: LinkSecurity | None = None,
    ) -> None:
        self.url = url
        self.index = index
        self.codec = codec
        self._on_message = on_message
        self.security = security or LinkSecurity()
        self._signing = new_signing_state(self.security)
        if self._signing is not None:
            codec.mav.signing = self._signing  # one state: our timestamps stay ahead of every peer's
        self._parsers: dict[object, Parser] = {}
        self._routes: dict[tuple[int, int], object] = {}  # (sysid, compid) → the peer it is bound to
        self._retired = [0, 0]  # parse errors and signing refusals of parsers dropped with their peers
        self._lane: _Lane | None = None
        self.lane_errors = 0  # frames the fast lane took whose CRC failed
        self.sysid_refused = 0
        self.route_conflicts = 0
        self._next_expiry = 0.0
        self.recorder: Callable[[bytes, bool], None] | None = None  # (frame, sent?) for a flight record
        self._udp: asyncio.DatagramTransport | None = None
        self._drops_at_close: int | None = None
        self._udp_peers: dict[Peer, float] = {}
        self._tcp_server: asyncio.Server | None = None
        self._tcp_writers: dict[object, asyncio.StreamWriter] = {}
        self._tasks: set[asyncio.Task[None]] = set()
        self._serial: Any = None
        self.bytes_sent = 0
        self.send_errors = 0

    def __repr__(self) -> str:
        return f"Link({self.url})"

    @property
    def parse_errors(self) -> int:
        return self._retired[0] + self.lane_errors + sum(p.errors for p in self._parsers.values())

    @property
    def socket_drops(self) -> int | None:
        """UDP datagrams the kernel dropped at our socket, unread (:mod:`offboard.link.socket_drops`): the
        machine or the service did not keep up. None on other links or where the kernel does not say."""
        if self._udp is None or self._udp.is_closing():
            return self._drops_at_close
        sock = self._udp.get_extra_info("socket")
        return udp_drops(sock) if sock is not None else None

    @property
    def lane_frames(self) -> int:
        """Frames the fast lane took (0 without one)."""
        return self._lane.frames if self._lane is not None else 0

    def add_lane(self, src: tuple[int, int], msgid: int, handle: FrameHandler) -> Callable[[], None]:
        """Hand every whole unsigned MAVLink 2 datagram of ``msgid`` from ``src`` (sysid, compid), arriving from
        the UDP address ``src`` is bound to, to ``handle(frame)`` directly (see the module's docstring); one lane
        per link. Returns the function that removes it. No lane where the link's policy would look at such a
        frame more closely: every frame must be signed, or the sender is not allowed to send ``msgid``."""
        if self._lane is not None:
            raise RuntimeError(f"{self}: a fast lane is already open")
        sec = self.security
        if (self._signing is not None and sec.require_all) or not sec.allows_sender(msgid, src[0]):
            return lambda: None
        lane = _Lane(src, msgid, handle)
        peer = self._routes.get(src)
        if peer in self._udp_peers:
            lane.peer = peer  # (a UDP peer: an address tuple)
        self._lane = lane

        def remove() -> None:
            if self._lane is lane:
                self._lane = None

        return remove

    def _lane_frame(self, lane: _Lane, data: bytes) -> None:
        lane.frames += 1
        try:
            ok = lane.handle(data)
        except Exception:  # a handler bug must not kill the link
            log.exception("%s: fast-lane handler failed", self)
            return
        if not ok:
            self.lane_errors += 1
        elif self.recorder is not None:
            self.recorder(data, False)

    @property
    def signing_refused(self) -> int:
        """Frames refused for a missing or wrong signature (the link has a key)."""
        return self._retired[1] + sum(p.refused for p in self._parsers.values())

    def _drop_parser(self, peer: object) -> None:
        """Forget a peer's parser, keeping what it counted."""
        parser = self._parsers.pop(peer, None)
        if parser is not None:
            self._retired[0] += parser.errors
            self._retired[1] += parser.refused

    @property
    def peer_count(self) -> int:
        return len(self._udp_peers) + len(self._tcp_writers)

    # -- lifecycle ---------------------------------------------------------------------------
    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        u = self.url
        if u.scheme in ("udpout", "udpin"):
            local = (u.host, u.port) if u.scheme == "udpin" else ("0.0.0.0" if u.host == "0.0.0.0" else u.host, 0)
            transport, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self), local_addr=local)
            self._udp = transport
            if u.scheme == "udpout":
                self._udp_peers[(u.host, u.port)] = _FIXED  # the fixed target never expires
        elif u.scheme == "tcpin":
            self._tcp_server = await asyncio.start_server(self._serve_tcp, u.host, u.port)
        elif u.scheme == "serial":
            self._open_serial(loop)
        else:
            task = asyncio.create_task(self._tcp_client())
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    def _open_serial(self, loop: asyncio.AbstractEventLoop) -> None:
        import serial  # pyserial: only for serial links

        try:
            port = serial.serial_for_url(self.url.host, baudrate=self.url.port, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise UsageError(f"serial port {self.url.host}: {exc}") from None
        self._serial = port
        loop.add_reader(port.fileno(), self._serial_readable)

    def _serial_readable(self) -> None:
        try:
            data = self._serial.read(max(1, self._serial.in_waiting))
        except Exception as exc:  # unplugged: keep the service up, count it
            log.warning("%s: serial read failed: %s", self, exc)
            self.send_errors += 1
            return
        if data:
            self._feed("serial", bytes(data))

    async def close(self) -> None:
        if self._serial is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._serial.fileno())
            with contextlib.suppress(Exception):
                self._serial.close()
        for t in list(self._tasks):
            t.cancel()
        for t in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        if self._udp is not None:
            self._drops_at_close = self.socket_drops
            self._udp.close()
        for w in list(self._tcp_writers.values()):
            w.close()
        if self._tcp_server is not None:
            self._tcp_server.close()
            with contextlib.suppress(Exception):
                await self._tcp_server.wait_closed()

    @property
    def local_port(self) -> int | None:
        if self._udp is not None:
            return int(self._udp.get_extra_info("sockname")[1])
        if self._tcp_server is not None and self._tcp_server.sockets:
            return int(self._tcp_server.sockets[0].getsockname()[1])
        return None

    # -- sending -----------------------------------------------------------------------------
    def send(self, msg: MAVLinkMessage, to: tuple[int, int] | None = None) -> None:
        """Encode with this link's codec; send to the peer ``to`` (sysid, compid) was heard from, else to all."""
        self.send_bytes(self.codec.encode(msg), to)

    def _send_to_peer(self, data: bytes, peer: object) -> bool:
        """One peer (a UDP address or a TCP connection); False if it is gone."""
        if peer in self._udp_peers and self._udp is not None and not self._udp.is_closing():
            try:
                self._udp.sendto(data, peer)
            except OSError:
                self.send_errors += 1
                return True
            self.bytes_sent += len(data)
            return True
        w = self._tcp_writers.get(peer)
        if w is not None and not w.is_closing():
            w.write(data)
            self.bytes_sent += len(data)
            return True
        return False

    def _alive(self, peer: object) -> bool:
        return peer in self._udp_peers or peer in self._tcp_writers or peer == "serial"

    def _expire_peers(self, now: float) -> None:
        self._next_expiry = now + 1.0
        lane = self._lane
        if lane is not None and lane.peer in self._udp_peers and lane.frames != lane.seen:
            lane.seen = lane.frames  # the lane's peer spoke since the last check: it lives
            if self._udp_peers[lane.peer] != _FIXED:
                self._udp_peers[lane.peer] = now
        for peer, seen in list(self._udp_peers.items()):
            if seen != _FIXED and now - seen > PEER_EXPIRY_S:
                log.info("%s: peer %s:%d silent for %.0f s, no longer sent to", self, *peer, now - seen)
                del self._udp_peers[peer]
                self._drop_parser(peer)
                for route in [r for r, p in self._routes.items() if p == peer]:
                    del self._routes[route]
                if lane is not None and lane.peer == peer:
                    lane.peer = None

    def send_bytes(self, data: bytes, to: tuple[int, int] | None = None) -> None:
        now = time.monotonic()
        if now >= self._next_expiry:
            self._expire_peers(now)
        if to is not None and self._serial is None:
            peer = self._routes.get(to)
            if peer is not None and self._send_to_peer(data, peer):
                if self.recorder is not None:
                    self.recorder(data, True)
                return
        delivered = False
        if self._serial is not None:
            try:
                self._serial.write(data)
                self.bytes_sent += len(data)
                delivered = True
            except Exception:  # a full output buffer or an unplugged port: drop, never block the loop
                self.send_errors += 1
        if self._udp is not None and not self._udp.is_closing():
            for peer in list(self._udp_peers):
                try:
                    self._udp.sendto(data, peer)
                    self.bytes_sent += len(data)
                    delivered = True
                except OSError:
                    self.send_errors += 1
        for key, w in list(self._tcp_writers.items()):
            if w.is_closing():
                self._tcp_writers.pop(key, None)
                continue
            if w.transport.get_write_buffer_size() > 1 << 20:
                self.send_errors += 1  # a stalled client: drop rather than buffer without bound
                continue
            w.write(data)
            self.bytes_sent += len(data)
            delivered = True
        if delivered and self.recorder is not None:
            self.recorder(data, True)  # the flight record holds what left, once however many peers

    # -- receiving ---------------------------------------------------------------------------
    def _feed(self, peer: object, data: bytes, datagram: bool = False) -> None:
        parser = self._parsers.get(peer)
        if parser is None:
            parser = self._parsers[peer] = Parser(self._signing)
        sec = self.security
        for msg in parser.feed(data, datagram=datagram):
            if self.recorder is not None:
                self.recorder(bytes(msg.get_msgbuf()), False)
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if sec.allow_sysids is not None and not sec.allows_sender(msg.get_msgId(), src[0]):
                self.sysid_refused += 1
                log.debug("%s: %s from system %d refused (not in the allowlist)", self, msg.get_type(), src[0])
                continue
            route = self._routes.get(src)
            if route != peer:
                if route is not None and self._alive(route):
                    self.route_conflicts += 1  # the same system from a second address: a spoof, or a loop
                    continue
                self._routes[src] = peer
            lane = self._lane
            if lane is not None and lane.src == src and lane.peer != peer and peer in self._udp_peers:
                lane.peer = peer  # bound here (a UDP peer): from now on its frames take the lane
            try:
                self._on_message(self, msg)
            except Exception:  # a handler bug must not kill the link
                log.exception("%s: handler failed on %s", self, msg.get_type())

    def _udp_datagram(self, data: bytes, addr: Peer) -> None:
        peer = (addr[0], addr[1])
        if peer not in self._udp_peers and len(self._udp_peers) >= MAX_UDP_PEERS:
            learned = [p for p, t in self._udp_peers.items() if t != _FIXED]
            oldest = min(learned, key=lambda p: self._udp_peers[p], default=None)
            if oldest is not None:
                del self._udp_peers[oldest]
                self._drop_parser(oldest)
        if self._udp_peers.get(peer) != _FIXED:
            self._udp_peers[peer] = time.monotonic()
        self._feed(peer, data, datagram=True)

    async def _serve_tcp(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        key = writer.get_extra_info("peername")
        self._tcp_writers[key] = writer
        log.info("%s: TCP client %s connected", self, key)
        try:
            while data := await reader.read(4096):
                self._feed(key, data)
        except (ConnectionError, OSError):
            pass
        finally:
            self._tcp_writers.pop(key, None)
            self._drop_parser(key)
            writer.close()
            log.info("%s: TCP client %s disconnected", self, key)

    async def _tcp_client(self) -> None:
        while True:
            try:
                reader, writer = await asyncio.open_connection(self.url.host, self.url.port)
            except OSError:
                await asyncio.sleep(1.0)
                continue
            await self._serve_tcp(reader, writer)
            await asyncio.sleep(1.0)


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: Link) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        link = self._link
        lane = link._lane
        if (
            lane is not None
            and addr == lane.peer
            and data[5:10] == lane.key
            and data[0] == 0xFD
            and data[2] == 0  # unsigned, no incompatible flags
            and len(data) == 12 + data[1]
        ):
            link._lane_frame(lane, data)
            return
        link._udp_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable: the peer is not up yet
        log.debug("%s: %s", self._link, exc)

"""Links over real loopback sockets: URL forms, UDP answer-the-sender, TCP server with several clients."""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Callable

import pytest

from offboard.link import transport
from offboard.link.mavlink import Codec, MAVLinkMessage, Parser, attitude_fields, mavlink
from offboard.link.transport import Link, parse_url


def test_parse_url_forms_and_errors() -> None:
    assert str(parse_url("udp:127.0.0.1:14550")) == "udpin:127.0.0.1:14550"
    assert parse_url("tcpin:0.0.0.0:5760").port == 5760
    for bad, why in [("udpout:127.0.0.1", "expected one of"), ("ftp:/dev/x:1", "unknown scheme"),
                     ("udpin:h:port", "not a number"), ("udpin:h:70000", "out of range"), ("tcp::5760", "empty")]:
        with pytest.raises(ValueError, match=why):
            parse_url(bad)


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _heartbeat() -> MAVLinkMessage:
    return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)


async def test_udpin_answers_every_sender() -> None:
    port = _free_port(socket.SOCK_DGRAM)
    got: list[tuple[int, str]] = []
    url = parse_url(f"udpin:127.0.0.1:{port}")
    link = Link(url, Codec(1, 1), lambda lk, m: got.append((m.get_srcSystem(), m.get_type())))
    await link.open()
    loop = asyncio.get_running_loop()
    peers = []
    try:
        for sysid in (200, 201):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setblocking(False)
            s.bind(("127.0.0.1", 0))
            s.sendto(Codec(sysid, 190).encode(_heartbeat()), ("127.0.0.1", port))
            peers.append(s)
        for _ in range(100):
            if len(got) == 2:
                break
            await asyncio.sleep(0.01)
        assert sorted(got) == [(200, "HEARTBEAT"), (201, "HEARTBEAT")] and link.peer_count == 2
        link.send(_heartbeat())
        for s in peers:
            data = await asyncio.wait_for(loop.sock_recv(s, 512), 2.0)
            assert [m.get_srcSystem() for m in Parser().feed(data)] == [1]
    finally:
        for s in peers:
            s.close()
        await link.close()


async def test_tcpin_serves_several_clients_and_survives_a_disconnect() -> None:
    port = _free_port(socket.SOCK_STREAM)
    link = Link(parse_url(f"tcpin:127.0.0.1:{port}"), Codec(1, 1), lambda lk, m: None)
    await link.open()
    try:
        r1, w1 = await asyncio.open_connection("127.0.0.1", port)
        r2, w2 = await asyncio.open_connection("127.0.0.1", port)
        for _ in range(100):
            if link.peer_count == 2:
                break
            await asyncio.sleep(0.01)
        w1.close()
        await w1.wait_closed()
        for _ in range(100):
            if link.peer_count == 1:
                break
            await asyncio.sleep(0.01)
        link.send(_heartbeat())
        data = await asyncio.wait_for(r2.read(512), 2.0)
        assert [m.get_type() for m in Parser().feed(data)] == ["HEARTBEAT"]
        assert link.peer_count == 1
        w2.close()
        del r1
    finally:
        await link.close()


def test_serial_urls_as_pymavlink_writes_them() -> None:
    u = parse_url("/dev/ttyACM0,921600")
    assert (u.scheme, u.host, u.port) == ("serial", "/dev/ttyACM0", 921600)
    assert parse_url("/dev/ttyUSB1").port == 57600
    assert parse_url("serial:/dev/ttyS0:115200").port == 115200
    with pytest.raises(ValueError, match="baud rate"):
        parse_url("/dev/ttyACM0,fast")


async def test_a_serial_link_speaks_mavlink_over_a_pty() -> None:
    master, slave = os.openpty()
    got: list[MAVLinkMessage] = []
    link = Link(parse_url(f"{os.ttyname(slave)},921600"), Codec(1, 191), lambda _l, m: got.append(m))
    await link.open()
    try:
        peer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        frame = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(peer)
        os.write(master, frame[:7])  # a serial port delivers frames in pieces
        await asyncio.sleep(0.05)
        os.write(master, frame[7:])
        for _ in range(100):
            if got:
                break
            await asyncio.sleep(0.01)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].autopilot == 12
        link.send(_heartbeat())
        await asyncio.sleep(0.05)
        out = Parser().feed(os.read(master, 4096))
        assert [(m.get_type(), m.get_srcComponent()) for m in out] == [("HEARTBEAT", 191)]
    finally:
        await link.close()
        os.close(master)
        os.close(slave)


def _attitude_frame(t_ms: int, sysid: int = 1, compid: int = 1, signed_key: bytes | None = None) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if signed_key is not None:
        mav.signing.secret_key = signed_key
        mav.signing.sign_outgoing = True
    return bytes(mav.attitude_encode(t_ms, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03).pack(mav))


async def test_the_fast_lane_keeps_every_rule_of_the_generic_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """ATTITUDE from the bound autopilot skips the parser; the CRC, the address binding, signing, the flight
    record and the peer's liveness still hold for it (real UDP on loopback)."""

    monkeypatch.setattr(transport, "PEER_EXPIRY_S", 0.4)
    port = _free_port(socket.SOCK_DGRAM)
    generic: list[int] = []
    lane: list[int] = []
    recorded: list[bytes] = []
    link = Link(parse_url(f"udpin:127.0.0.1:{port}"), Codec(1, 191),
                lambda lk, m: generic.append(int(m.time_boot_ms)) if m.get_type() == "ATTITUDE" else None)
    link.recorder = lambda frame, sent: None if sent else recorded.append(frame)

    def on_frame(frame: bytes) -> bool:
        f = attitude_fields(frame)
        if f is not None:
            lane.append(f[0])
        return f is not None

    await link.open()
    loop = asyncio.get_running_loop()
    ap, spoof = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (ap, spoof):
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)

    async def settle(cond: Callable[[], bool]) -> None:
        for _ in range(200):
            if cond():
                return
            await asyncio.sleep(0.005)
        raise AssertionError("timed out")

    try:
        ap.sendto(_attitude_frame(1), ("127.0.0.1", port))
        await settle(lambda: generic == [1])
        link.add_lane((1, 1), 30, on_frame)  # the route is bound: the lane takes the next ones
        for t in (2, 3, 4):
            ap.sendto(_attitude_frame(t), ("127.0.0.1", port))
        await settle(lambda: lane == [2, 3, 4])
        bad = bytearray(_attitude_frame(5))
        bad[12] ^= 0x10  # one bit of the payload: the CRC fails
        ap.sendto(bytes(bad), ("127.0.0.1", port))
        spoof.sendto(_attitude_frame(6), ("127.0.0.1", port))  # the autopilot's ids from a second address
        ap.sendto(_attitude_frame(7, signed_key=bytes(32)), ("127.0.0.1", port))  # signed: the generic path
        ap.sendto(_attitude_frame(8, sysid=2), ("127.0.0.1", port))  # another system: the generic path
        await settle(lambda: generic == [1, 7, 8])
        assert lane == [2, 3, 4] and link.lane_frames == 4
        assert link.parse_errors == 1 and link.route_conflicts == 1
        assert [attitude_fields(f)[0] for f in recorded if f[7] == 30 and f[2] == 0] == [1, 2, 3, 4, 6, 8]  # type: ignore[index]
        # (the flight record holds what arrived, the refused spoof too, as before the lane)
        # liveness: a peer heard only through the lane does not expire while it streams
        t_end = loop.time() + 1.2
        t = 100
        while loop.time() < t_end:
            ap.sendto(_attitude_frame(t), ("127.0.0.1", port))
            t += 1
            link.send(_heartbeat(), to=(1, 1))  # (sending runs the expiry check)
            await asyncio.sleep(0.02)
        await settle(lambda: lane[-1] == t - 1)
        got = await asyncio.wait_for(loop.sock_recv(ap, 512), 1.0)
        assert Parser().feed(got)  # still routed to the autopilot's address
        assert link.peer_count == 1  # the spoofer, silent since, expired; the autopilot did not
        assert generic == [1, 7, 8]  # never forgotten and re-learned: every frame of it took the lane
    finally:
        ap.close()
        spoof.close()
        await link.close()


async def test_a_tcp_link_keeps_the_generic_path_and_no_phantom_udp_peer() -> None:
    """The lane is for UDP datagrams: over TCP every ATTITUDE takes the generic path (all delivered, none by the
    lane), and the TCP connection never becomes a UDP peer."""
    port = _free_port(socket.SOCK_STREAM)
    got: list[int] = []
    link = Link(parse_url(f"tcpin:127.0.0.1:{port}"), Codec(1, 191),
                lambda lk, m: got.append(int(m.time_boot_ms)) if m.get_type() == "ATTITUDE" else None)
    await link.open()
    try:
        _reader, writer = await asyncio.open_connection("127.0.0.1", port)
        writer.write(_attitude_frame(1))
        await writer.drain()
        for _ in range(200):
            if got:
                break
            await asyncio.sleep(0.005)
        link.add_lane((1, 1), 30, lambda frame: True)
        for t in (2, 3):
            writer.write(_attitude_frame(t))
        await writer.drain()
        for _ in range(200):
            if len(got) == 3:
                break
            await asyncio.sleep(0.005)
        link._next_expiry = 0.0  # run the expiry (and the lane's liveness) check now
        link.send(_heartbeat())
        assert got == [1, 2, 3] and link.lane_frames == 0 and link.peer_count == 1
        writer.close()
    finally:
        await link.close()

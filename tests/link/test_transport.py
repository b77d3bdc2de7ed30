"""Links over real loopback sockets: URL forms, UDP answer-the-sender, TCP server with several clients."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from offboard.link.mavlink import Codec, MAVLinkMessage, Parser, mavlink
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

"""The kernel's count of datagrams dropped unread at a UDP socket, checked by conservation: on loopback the only
loss is a full receive buffer, so what was sent = what was read + what the kernel says it dropped."""

from __future__ import annotations

import asyncio
import socket
import sys
import threading
import time

import pytest

from offboard.link.mavlink import Codec, MAVLinkMessage, mavlink
from offboard.link.socket_drops import drops_at_port, parse_drops, udp_drops
from offboard.link.transport import Link, parse_url

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/net/udp is Linux's")

TABLE = """\
   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops
  431: 00000000:8A9B 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 79265 2 00000000c1f24ab2 0
11152: 0100007F:B47C 00000000:0000 07 00000000:00034000 00:00000000 00000000   0   0 79264 2 0000000043a7e6da 4744
"""


def test_the_drops_column_of_the_sockets_line() -> None:
    assert parse_drops(TABLE, 79264) == 4744
    assert parse_drops(TABLE, 79265) == 0
    assert parse_drops(TABLE, 1) is None
    assert parse_drops("", 79264) is None
    assert parse_drops("sl local_address\n 1: 0 0\n", 79264) is None  # no such columns: not a guess


def _flood(port: int, n: int, payload: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for _ in range(n):
            tx.sendto(payload, ("127.0.0.1", port))


@linux_only
def test_sent_is_read_plus_dropped_at_a_plain_socket() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        assert udp_drops(rx) == 0
        n = 5000
        _flood(rx.getsockname()[1], n, bytes(100))  # ~1 MB of buffer cost against the default ~200 kB
        rx.setblocking(False)
        read = 0
        while True:
            try:
                rx.recv(2048)
            except BlockingIOError:
                break
            read += 1
        dropped = udp_drops(rx)
        assert dropped is not None and dropped > 0
        assert read + dropped == n
        assert drops_at_port(rx.getsockname()[1]) == dropped  # found by its port, as a benchmark finds a peer's


@linux_only
async def test_a_link_says_what_the_kernel_dropped_while_its_loop_was_blocked() -> None:
    got: list[MAVLinkMessage] = []
    link = Link(parse_url("udpin:127.0.0.1:0"), Codec(1, 191), lambda _lk, m: got.append(m))
    await link.open()
    try:
        port = link.local_port
        assert port is not None and link.socket_drops == 0
        frame = Codec(1, 1).encode(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
        n = 4000
        sender = threading.Thread(target=_flood, args=(port, n, frame))
        sender.start()
        sender.join()
        time.sleep(0.05)  # the event loop blocked: nothing read while the buffer fills
        for _ in range(200):
            await asyncio.sleep(0.01)
            before = len(got)
            await asyncio.sleep(0.02)
            if len(got) == before:
                break
        dropped = link.socket_drops
        assert dropped is not None and dropped > 0
        assert len(got) + dropped == n
    finally:
        await link.close()
    assert link.socket_drops == dropped  # still told after the socket is gone (the exit summary)

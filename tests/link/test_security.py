"""Who may talk to a link, over real loopback sockets: MAVLink 2 signing (pymavlink's mavutil clients sign,
independently of our link), the sysid allowlist, routing to the peer a system was heard from, peer expiry."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from MAVProxy.modules.mavproxy_signing import SigningModule
from pymavlink import mavutil

from offboard.errors import UsageError
from offboard.link import transport
from offboard.link.mavlink import Codec, MAVLinkMessage, mavlink
from offboard.link.security import LinkSecurity, key_from_text, load_key, parse_sysids, signing_timestamp
from offboard.link.transport import Link, parse_url
from tests.conftest import free_port

M = mavlink
KEY = key_from_text("offboard-test-passphrase")
OTHER_KEY = key_from_text("someone else")


def test_key_files_are_mavproxys_passphrases_or_hex(tmp_path: Path) -> None:
    # MAVProxy's own conversion (`signing setup PASSPHRASE`), not ours
    assert SigningModule.passphrase_to_key(None, "offboard-test-passphrase") == KEY
    hexkey = tmp_path / "hex.key"
    hexkey.write_text("ab" * 32 + "\n")
    assert load_key(hexkey) == bytes([0xAB] * 32)
    phrase = tmp_path / "phrase.key"
    phrase.write_text("  offboard-test-passphrase\n")
    assert load_key(phrase) == KEY
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    with pytest.raises(UsageError, match="empty"):
        load_key(empty)
    with pytest.raises(UsageError, match="signing key file"):
        load_key(tmp_path / "missing.key")
    with pytest.raises(UsageError, match="32 bytes"):
        LinkSecurity(key=b"short")
    with pytest.raises(UsageError, match="needs --signing-key"):
        LinkSecurity(require_all=True)
    assert parse_sysids("1, 255") == {1, 255}
    for bad in ("", "0", "256", "a,b"):
        with pytest.raises(UsageError):
            parse_sysids(bad)


class Client:
    """A pymavlink (mavutil) sender on its own UDP socket, signed with ``key`` or not."""

    def __init__(self, port: int, sysid: int, key: bytes | None) -> None:
        self.c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190,
                                            dialect="ardupilotmega")
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True)

    def send_all(self) -> None:
        """A heartbeat (telemetry), a PARAM_SET and a COMMAND_LONG (both commanding)."""
        self.c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.c.mav.param_set_send(1, 191, b"NDO_L", 0.5, M.MAV_PARAM_TYPE_REAL32)
        self.c.mav.command_long_send(1, 191, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.c.close()


@pytest.fixture
def clients() -> Iterator[list[Client]]:
    made: list[Client] = []
    yield made
    for c in made:
        c.close()


async def _link(security: LinkSecurity, got: list[tuple[int, str]]) -> tuple[Link, int]:
    port = free_port()
    link = Link(parse_url(f"udpin:127.0.0.1:{port}"), Codec(1, 191),
                lambda lk, m: got.append((m.get_srcSystem(), m.get_type())), security=security)
    await link.open()
    return link, port


async def _settle(got: list[Any], n: int) -> None:
    for _ in range(100):
        if len(got) >= n:
            break
        await asyncio.sleep(0.01)
    await asyncio.sleep(0.1)  # and nothing more arrives


async def test_with_a_key_unsigned_and_wrongly_signed_commands_are_refused_and_counted(
    clients: list[Client],
) -> None:
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(key=KEY), got)
    try:
        for sysid, key in ((255, KEY), (254, None), (253, OTHER_KEY)):
            clients.append(Client(port, sysid, key))
            clients[-1].send_all()
        await _settle(got, 5)
        assert sorted(got) == sorted([(255, "HEARTBEAT"), (255, "PARAM_SET"), (255, "COMMAND_LONG"),
                                      (254, "HEARTBEAT"), (253, "HEARTBEAT")])
        assert link.signing_refused == 4 and link.parse_errors == 0
    finally:
        await link.close()


async def test_a_replayed_signed_frame_is_refused_from_any_address() -> None:
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(key=KEY), got)
    signer = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    signer.signing.secret_key, signer.signing.sign_outgoing = KEY, True
    signer.signing.timestamp = signing_timestamp() + 1000  # now, as the signing protocol's clock
    frame = signer.param_set_encode(1, 191, b"NDO_L", 0.5, M.MAV_PARAM_TYPE_REAL32).pack(signer)
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.sendto(frame, ("127.0.0.1", port))
        await _settle(got, 1)
        a.sendto(frame, ("127.0.0.1", port))  # the same frame again
        b.sendto(frame, ("127.0.0.1", port))  # and from another address
        await _settle(got, 3)
        assert got == [(255, "PARAM_SET")] and link.signing_refused == 2
    finally:
        a.close()
        b.close()
        await link.close()


async def test_what_we_send_is_signed_and_verifies_with_pymavlink() -> None:
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(key=KEY), got)
    peer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    peer.setup_signing(KEY, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
    try:
        peer.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # so the link learns the peer
        await _settle(got, 1)
        link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        msg = await asyncio.to_thread(peer.recv_match, type="HEARTBEAT", blocking=True, timeout=3)
        assert msg is not None and msg.get_signed() and peer.mav.signing.goodsig_count == 1
    finally:
        peer.close()
        await link.close()


async def test_require_all_refuses_unsigned_telemetry_too(clients: list[Client]) -> None:
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(key=KEY, require_all=True), got)
    try:
        clients.append(Client(port, 254, None))
        clients[-1].send_all()
        clients.append(Client(port, 255, KEY))
        clients[-1].send_all()
        await _settle(got, 3)
        assert {s for s, _ in got} == {255} and len(got) == 3 and link.signing_refused == 3
    finally:
        await link.close()


async def test_the_allowlist_drops_commanding_messages_from_other_systems(clients: list[Client]) -> None:
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(allow_sysids=frozenset({255})), got)
    try:
        for sysid in (255, 7):
            clients.append(Client(port, sysid, None))
            clients[-1].send_all()
        await _settle(got, 4)
        assert sorted(got) == sorted([(255, "HEARTBEAT"), (255, "PARAM_SET"), (255, "COMMAND_LONG"), (7, "HEARTBEAT")])
        assert link.sysid_refused == 2
    finally:
        await link.close()


def _hb(sysid: int) -> bytes:
    return bytes(Codec(sysid, 1).encode(M.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3)))


async def _recv_all(s: socket.socket, wait: float = 0.3) -> list[MAVLinkMessage]:
    await asyncio.sleep(wait)
    out = []
    parser = mavlink.MAVLink(None)
    while True:
        try:
            data = s.recv(4096)
        except BlockingIOError:
            return out
        out += parser.parse_buffer(data) or []


async def test_messages_for_one_system_go_only_to_the_peer_it_was_heard_from() -> None:
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(), got)
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s, sysid in ((autopilot, 1), (gcs, 255)):
            s.setblocking(False)
            s.sendto(_hb(sysid), ("127.0.0.1", port))
        await _settle(got, 2)
        setpoint = M.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
        link.send(setpoint, to=(1, 1))
        link.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))  # a broadcast
        a, g = await _recv_all(autopilot), await _recv_all(gcs, 0.0)
        assert [m.get_type() for m in a] == ["SET_ATTITUDE_TARGET", "HEARTBEAT"]
        assert [m.get_type() for m in g] == ["HEARTBEAT"]
        link.send(setpoint, to=(9, 1))  # a system never heard: to everyone, as before
        assert len(await _recv_all(autopilot)) == 1 and len(await _recv_all(gcs, 0.0)) == 1
    finally:
        autopilot.close()
        gcs.close()
        await link.close()


async def test_learned_peers_expire_and_the_udpout_target_does_not(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "PEER_EXPIRY_S", 0.3)
    target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target.bind(("127.0.0.1", 0))
    target.setblocking(False)
    link = Link(parse_url(f"udpout:127.0.0.1:{target.getsockname()[1]}"), Codec(1, 191), lambda lk, m: None)
    await link.open()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.setblocking(False)
    try:
        peer.sendto(_hb(255), ("127.0.0.1", link.local_port or 0))
        await asyncio.sleep(0.1)
        assert link.peer_count == 2
        hb = M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)
        link.send(hb)
        assert len(await _recv_all(peer)) == 1 and len(await _recv_all(target, 0.0)) == 1
        await asyncio.sleep(1.1)  # silent beyond the expiry (peers are pruned at most once a second)
        link.send(hb)
        assert link.peer_count == 1
        assert await _recv_all(peer) == [] and len(await _recv_all(target, 0.0)) == 1
    finally:
        peer.close()
        target.close()
        await link.close()


async def test_a_system_heard_on_one_address_is_not_taken_from_another(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "PEER_EXPIRY_S", 0.3)
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(), got)
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s in (autopilot, spoofer):
            s.setblocking(False)
        autopilot.sendto(_hb(1), ("127.0.0.1", port))
        await _settle(got, 1)
        spoofer.sendto(_hb(1), ("127.0.0.1", port))  # the autopilot's ids from another address
        await asyncio.sleep(0.1)
        assert len(got) == 1 and link.route_conflicts == 1
        link.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5), to=(1, 1))
        assert len(await _recv_all(autopilot, 0.1)) == 1 and await _recv_all(spoofer, 0.0) == []
        await asyncio.sleep(1.1)  # the first address fell silent and expired: the ids may move
        link.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        spoofer.sendto(_hb(1), ("127.0.0.1", port))
        await _settle(got, 2)
        assert len(got) == 2 and link.route_conflicts == 1
    finally:
        autopilot.close()
        spoofer.close()
        await link.close()


async def test_a_forged_frame_cannot_lock_out_the_genuine_sender() -> None:
    """A frame with the ground station's stream ids, a far-future timestamp and a wrong signature is refused
    without moving the replay state (pymavlink alone would record its timestamp first, and then refuse every
    genuine frame of that sender as old)."""
    got: list[tuple[int, str]] = []
    link, port = await _link(LinkSecurity(key=KEY), got)
    genuine = Client(port, 255, KEY)
    forger = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    forger.signing.secret_key, forger.signing.sign_outgoing = OTHER_KEY, True
    forger.signing.link_id = genuine.c.mav.signing.link_id  # the genuine sender's stream
    forger.signing.timestamp = 2**48 - 10  # the end of the signing clock
    forged = forger.param_set_encode(1, 191, b"NDO_L", 0.9, M.MAV_PARAM_TYPE_REAL32).pack(forger)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.sendto(forged, ("127.0.0.1", port))
        await asyncio.sleep(0.1)
        genuine.send_all()
        await _settle(got, 3)
        assert sorted(t for _, t in got) == ["COMMAND_LONG", "HEARTBEAT", "PARAM_SET"] and link.signing_refused == 1
    finally:
        s.close()
        genuine.close()
        await link.close()

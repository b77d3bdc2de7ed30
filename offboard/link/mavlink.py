"""The one adapter around pymavlink's codec: dialect pinned (ardupilotmega, MAVLink 2), per-peer parsers.

pymavlink is an excellent codec but selects dialects through module globals and environment
variables; everything here imports the dialect module directly and never uses ``mavutil``'s
connection machinery.
"""

from __future__ import annotations

import hashlib
import logging
import struct
from typing import Any

from fastcrc.crc16 import mcrf4xx  # MAVLink's CRC (X.25 / MCRF4XX) in C: what pymavlink itself uses
from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "AttitudeFields",
    "Codec",
    "MAVLinkMessage",
    "Parser",
    "attitude_fields",
    "attitude_message",
    "attitude_of",
    "mavlink",
]

log = logging.getLogger(__name__)

MAVLinkMessage = Any  # pymavlink's MAVLink_message subclasses (untyped)


AttitudeFields = tuple[int, float, float, float, float, float, float]
"""ATTITUDE (#30) as its fields: time_boot_ms, roll, pitch, yaw (rad), rollspeed, pitchspeed, yawspeed (rad/s)."""

_SET_ATTITUDE_TARGET = mavlink.MAVLink_set_attitude_target_message
_SAT_PAYLOAD = struct.Struct("<I4fffffBBB")  # wire order: time_boot_ms, q, body rates, thrust, target, type_mask
_SAT_ID = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_SAT_CRC_EXTRA = bytes([_SET_ATTITUDE_TARGET.crc_extra])
_V2_HEADER = struct.Struct("<BBBBBBBHB")


class Codec:
    """Encodes messages from one (sysid, compid) on one link; keeps that link's sequence number."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self.mav.srcComponent)

    def encode(self, msg: MAVLinkMessage) -> bytes:
        buf: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def attitude_target(
        self,
        time_boot_ms: int,
        target: tuple[int, int],
        type_mask: int,
        q: tuple[float, float, float, float],
        rates: tuple[float, float, float],
        thrust: float,
    ) -> bytes:
        """SET_ATTITUDE_TARGET (#82) as a frame: the flight loop's every answer.

        Unsigned, it is packed here in one struct call and one CRC (no message object): the same bytes as
        pymavlink's ``pack`` — MAVLink 2's trailing zeros trimmed, this link's sequence — held to it byte for
        byte in the tests; a signing link goes through pymavlink, which signs.
        """
        mav = self.mav
        if mav.signing.sign_outgoing:
            msg = _SET_ATTITUDE_TARGET(time_boot_ms, target[0], target[1], type_mask, list(q), *rates, thrust)
            return self.encode(msg)
        payload = _SAT_PAYLOAD.pack(time_boot_ms, q[0], q[1], q[2], q[3], rates[0], rates[1], rates[2], thrust,
                                    target[0], target[1], type_mask)
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        seq = mav.seq
        frame = _V2_HEADER.pack(0xFD, n, 0, 0, seq, mav.srcSystem, mav.srcComponent, _SAT_ID, 0) + payload[:n]
        crc = mcrf4xx(frame[1:] + _SAT_CRC_EXTRA)
        mav.seq = (seq + 1) & 0xFF
        return frame + bytes((crc & 0xFF, crc >> 8))


_STX = (mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2)
_SIGNATURE_LEN = 13


_ATTITUDE_ID = b"\x1e\x00\x00"  # msgid 30, little-endian 24 bits, as in a MAVLink 2 header
_ATTITUDE = mavlink.MAVLink_attitude_message
_ATTITUDE_STRUCT = struct.Struct("<I6f")  # time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed
_ATTITUDE_CRC_EXTRA = bytes([_ATTITUDE.crc_extra])


def attitude_fields(frame: bytes) -> AttitudeFields | None:
    """One whole unsigned MAVLink 2 ATTITUDE frame → its fields, without a message object; None when its CRC
    fails. The flight loop's every sample starts here (the link's fast lane hands it the frame)."""
    mlen = frame[1]
    end = 10 + mlen
    if mcrf4xx(frame[1:end] + _ATTITUDE_CRC_EXTRA) != frame[end] | (frame[end + 1] << 8):
        return None
    if mlen >= _ATTITUDE_STRUCT.size:
        return _ATTITUDE_STRUCT.unpack_from(frame, 10)
    return _ATTITUDE_STRUCT.unpack(frame[10:end] + bytes(_ATTITUDE_STRUCT.size - mlen))


def attitude_of(msg: MAVLinkMessage) -> AttitudeFields:
    """An ATTITUDE message object's fields (what :func:`attitude_fields` gets from a frame)."""
    return (int(msg.time_boot_ms), float(msg.roll), float(msg.pitch), float(msg.yaw),
            float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))


def attitude_message(data: bytes) -> MAVLinkMessage | None:
    """One unsigned MAVLink 2 ATTITUDE frame — the message every sample of the flight loop starts from —
    decoded without pymavlink's generic ``decode``: the same message object (fields, header, CRC, buffer),
    the same CRC check (None when it fails); a third of the time. Checked against ``decode`` in the tests."""
    fields = attitude_fields(data)
    if fields is None:
        return None
    mlen = data[1]
    end = 10 + mlen
    crc = data[end] | (data[end + 1] << 8)
    m = _ATTITUDE(*fields)
    buf = bytearray(data)
    m._signed = False
    m._msgbuf = buf
    m._payload = buf[6:-2]  # what pymavlink's decode keeps (its offset, for both protocol versions)
    m._crc = crc
    m._header = mavlink.MAVLink_header(30, 0, data[3], mlen, data[4], data[5], data[6])
    return m


def _one_v2_frame(data: bytes) -> bool:
    """Exactly one complete MAVLink 2 frame (10-byte header, payload, CRC, the signature if flagged)."""
    if len(data) < 12 or data[0] != mavlink.PROTOCOL_MARKER_V2:
        return False
    signed = bool(data[2] & mavlink.MAVLINK_IFLAG_SIGNED)
    return len(data) == 12 + data[1] + (_SIGNATURE_LEN if signed else 0)


class _VerifyFirst(mavlink.MAVLink):  # type: ignore[misc]  # (pymavlink is untyped here)
    """pymavlink's MAVLink with the signature checked *before* the replay state is touched.

    pymavlink's ``check_signature`` records a stream's timestamp before it compares the signature, so one
    forged frame (any signature) carrying a legitimate sender's (link id, system, component) and a far-future
    timestamp would make every later genuine frame of that sender "old" — refused — and a flood of forged
    stream ids would grow its table without bound. Verified first, only a key holder moves either.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        if key is None or hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            return False
        return bool(super().check_signature(msgbuf, srcSystem, srcComponent))


class Parser:
    """Bytes → messages for one byte stream (one UDP peer or one TCP connection).

    Malformed input (bad CRC, bad prefix, unknown ids, truncated frames) never raises: it is
    counted in ``errors`` and dropped. With a signing state (:mod:`offboard.link.security`), a frame
    its policy refuses (unsigned or wrongly signed where a signature is required) is counted in
    ``refused`` instead.

    Datagram links (``feed(..., datagram=True)``): pymavlink, MAVSDK, PX4 and ArduPilot write
    whole frames per UDP datagram, but a serial-to-UDP bridge may split one. So an incomplete
    frame left at the end of a datagram is kept for the next one *unless* that datagram starts
    with a frame marker: then the stale fragment is dropped (one error) and the new frame parses
    intact. A truncated frame can therefore never swallow the well-formed frame behind it, which a
    plain stream parser (pymavlink's, the C library's) does.
    """

    def __init__(self, signing: Any = None) -> None:
        self._signing = signing  # a shared mavlink.MAVLinkSigning, or None
        self._mav = self._new()
        self.errors = 0
        self.refused = 0
        self.received = 0

    def _new(self) -> Any:
        mav = mavlink.MAVLink(None) if self._signing is None else _VerifyFirst(None)
        mav.robust_parsing = True
        if self._signing is not None:
            mav.signing = self._signing
        return mav

    def _count_bad(self, reason: str) -> None:
        if "signature" in reason:
            self.refused += 1
        else:
            self.errors += 1

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held for the next read."""
        return int(self._mav.buf_len())

    def feed(self, data: bytes, *, datagram: bool = False) -> list[MAVLinkMessage]:
        out: list[MAVLinkMessage] = []
        if datagram and not self.pending and _one_v2_frame(data):
            if data[7:10] == _ATTITUDE_ID and data[2] == 0 and self._signing is None:
                att = attitude_message(data)
                if att is None:
                    self.errors += 1
                    return out
                self.received += 1
                out.append(att)
                return out
            # the usual datagram, one whole MAVLink 2 frame: decode it directly (CRC checked by decode), without
            # pymavlink's byte-at-a-time state machine — the same message, ~a third of the parse time
            try:
                m = self._mav.decode(bytearray(data))
            except mavlink.MAVError as exc:
                self._count_bad(str(exc))
                return out
            except Exception as exc:  # pymavlink raises a few non-MAVError exceptions on garbage
                log.debug("frame dropped after %r", exc)
                self.errors += 1
                return out
            self.received += 1
            out.append(m)
            return out
        if datagram and data and data[0] in _STX and self.pending:
            self.errors += 1  # a stale fragment before a fresh frame: drop the fragment, not the frame
            self._mav = self._new()
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises a few non-MAVError exceptions on garbage
            log.debug("parser reset after %r", exc)
            self.errors += 1
            self._mav = self._new()
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self._count_bad(str(getattr(m, "reason", "")))
                continue
            self.received += 1
            out.append(m)
        return out

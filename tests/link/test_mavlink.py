"""The per-peer parser: garbage never raises, and never costs the well-formed frame behind it."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.link.mavlink import Codec, Parser, attitude_fields, mavlink


def _frame(seq_cmd: int = 400) -> bytes:
    codec = Codec(255, 190)
    return codec.encode(mavlink.MAVLink_command_long_message(1, 1, seq_cmd, 0, 1, 0, 0, 0, 0, 0, 0))


@settings(max_examples=300, deadline=None)
@given(garbage=st.lists(st.binary(min_size=0, max_size=300), max_size=8))
def test_a_frame_after_any_garbage_datagrams_is_received(garbage: list[bytes]) -> None:
    p = Parser()
    for g in garbage:
        p.feed(g, datagram=True)
    got = p.feed(_frame(), datagram=True)
    assert [m.get_type() for m in got] == ["COMMAND_LONG"]
    assert got[0].command == 400


@given(prefix=st.binary(min_size=1, max_size=40))
def test_truncated_frame_then_good_frame(prefix: bytes) -> None:
    good = _frame()
    p = Parser()
    p.feed(good[: max(1, len(good) // 2)], datagram=True)  # truncated
    got = p.feed(good, datagram=True)
    assert [m.command for m in got] == [400]
    assert p.errors >= 1
    del prefix


def test_frame_split_across_datagrams_reassembles() -> None:
    """A serial-to-UDP bridge may cut a frame anywhere; the continuation does not start with STX."""
    frames = _frame(401) + _frame(402)
    cut = next(i for i in range(5, len(frames)) if frames[i] not in (0xFD, 0xFE))
    p = Parser()
    got = p.feed(frames[:cut], datagram=True) + p.feed(frames[cut:], datagram=True)
    assert [m.command for m in got] == [401, 402]
    assert p.errors == 0


def test_stream_mode_counts_errors_and_keeps_going() -> None:
    good = _frame()
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF  # CRC
    p = Parser()
    got = p.feed(bytes(corrupt) + good + b"\x00\x01\x02" + good)
    assert [m.command for m in got] == [400, 400]
    assert p.errors >= 1 and p.received == 2


def test_codec_sequence_wraps() -> None:
    codec = Codec(1, 1)
    msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    seqs = [codec.encode(msg)[4] for _ in range(258)]
    assert seqs[:3] == [0, 1, 2] and seqs[255] == 255 and seqs[256] == 0


def _heartbeat_frame(seq: int = 0) -> bytes:
    c = Codec(1, 1)
    c.mav.seq = seq
    return c.encode(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))


def test_one_frame_datagrams_take_the_direct_decode_and_agree_with_the_stream_parser() -> None:
    """The fast path (a datagram that is exactly one MAVLink 2 frame) gives what pymavlink's own stream
    parser gives, counts a corrupted CRC as an error, and leaves two frames in one datagram to the stream
    path (both arrive)."""
    frame = _heartbeat_frame(7)
    fast = Parser().feed(frame, datagram=True)
    ref = mavlink.MAVLink(None).parse_buffer(frame)
    assert [m.to_dict() for m in fast] == [m.to_dict() for m in ref] and fast[0].get_seq() == 7
    bad = bytearray(frame)
    bad[-1] ^= 0xFF
    p = Parser()
    assert p.feed(bytes(bad), datagram=True) == [] and p.errors == 1
    assert len(p.feed(frame, datagram=True)) == 1  # and the next good one still arrives
    two = _heartbeat_frame(1) + _heartbeat_frame(2)
    assert [m.get_seq() for m in Parser().feed(two, datagram=True)] == [1, 2]


_f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None)
@given(
    fields=st.tuples(st.integers(0, 2**32 - 1), _f32, _f32, _f32, _f32, _f32, _f32),
    ids=st.tuples(st.integers(1, 255), st.integers(0, 255), st.integers(0, 255)),
    flip=st.none() | st.tuples(st.integers(0, 10**6), st.integers(0, 7)),
)
def test_the_attitude_fast_path_decodes_exactly_what_pymavlink_decodes(
    fields: tuple[int, float, float, float, float, float, float], ids: tuple[int, int, int],
    flip: tuple[int, int] | None,
) -> None:
    """ATTITUDE (every sample's message) skips pymavlink's generic decode: same fields (NaN too), header,
    buffer, payload and CRC — including payloads pymavlink's own packer trimmed of trailing zeros — and the
    same refusal of a frame with a flipped bit."""
    sysid, compid, seq = ids
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.seq = seq
    frame = bytearray(enc.attitude_encode(*fields).pack(enc))
    if flip is not None:
        frame[1 + flip[0] % (len(frame) - 1)] ^= 1 << flip[1]
    data = bytes(frame)
    ref = mavlink.MAVLink(None)
    try:
        expected = ref.decode(bytearray(data))
    except Exception:
        expected = None
    p = Parser()
    got = p.feed(data, datagram=True)
    if expected is None:  # the flip broke the CRC or the header
        # a broken length takes the stream path: counted (perhaps twice), or held as the start of a frame split
        # across datagrams
        assert got == [] and (p.errors >= 1 or p.pending > 0)
        return
    assert len(got) == 1 and p.errors == 0
    m = got[0]
    for name in expected.get_fieldnames():
        a, b = getattr(expected, name), getattr(m, name)
        assert a == b or (math.isnan(a) and math.isnan(b)), name
    for attr in ("get_msgbuf", "get_payload", "get_crc", "get_signed", "get_srcSystem", "get_srcComponent",
                 "get_seq", "get_msgId"):
        assert getattr(m, attr)() == getattr(expected, attr)(), attr


@settings(max_examples=300, deadline=None)
@given(
    fields=st.tuples(st.integers(0, 2**32 - 1), _f32, _f32, _f32, _f32, _f32, _f32),
    flip=st.none() | st.tuples(st.integers(0, 10**6), st.integers(0, 7)),
)
def test_attitude_fields_are_pymavlinks_fields_and_a_flipped_bit_is_refused(
    fields: tuple[int, float, float, float, float, float, float], flip: tuple[int, int] | None
) -> None:
    """The fast lane's decode (no message object): pymavlink's decode of the same frame, field for field, or None
    where pymavlink's CRC check refuses it."""
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytearray(enc.attitude_encode(*fields).pack(enc))
    if flip is not None:  # where the lane lets a flip through: the marker, length, flags and ids it checks itself
        places = [3, 4, *range(10, len(frame))]  # compat flags, sequence, payload, CRC
        frame[places[flip[0] % len(places)]] ^= 1 << flip[1]
    data = bytes(frame)
    try:
        expected = mavlink.MAVLink(None).decode(bytearray(data))
    except Exception:
        expected = None
    got = attitude_fields(data)
    assert (got is None) == (expected is None)  # the CRC covers every byte flipped here: both refuse, or neither
    if expected is None:
        return
    want = [getattr(expected, n) for n in ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed",
                                           "yawspeed")]
    assert got is not None
    assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(got, want, strict=True))


_rate = st.floats(allow_nan=True, allow_infinity=True, width=32) | st.sampled_from([0.0, -0.0, 1.0])


@settings(max_examples=300, deadline=None)
@given(
    t_ms=st.integers(0, 2**32 - 1),
    target=st.tuples(st.integers(0, 255), st.integers(0, 255)),
    mask=st.sampled_from([0, 7, 128, 255]) | st.integers(0, 255),
    q=st.tuples(_rate, _rate, _rate, _rate),
    rates=st.tuples(_rate, _rate, _rate),
    thrust=_rate,
    seq=st.integers(0, 255),
)
def test_packed_setpoints_are_pymavlinks_bytes(
    t_ms: int, target: tuple[int, int], mask: int, q: tuple[float, float, float, float],
    rates: tuple[float, float, float], thrust: float, seq: int,
) -> None:
    """Codec.attitude_target (the flight loop's every answer, packed without a message object) is byte for byte
    what pymavlink packs — trailing zeros trimmed, the same sequence numbers — so a real autopilot cannot tell."""
    ours, ref = Codec(7, 191), Codec(7, 191)
    ours.mav.seq = ref.mav.seq = seq
    for _ in range(2):
        a = ours.attitude_target(t_ms, target, mask, q, rates, thrust)
        b = ref.encode(mavlink.MAVLink_set_attitude_target_message(t_ms, *target, mask, list(q), *rates, thrust))
        assert a == b
    assert ours.mav.seq == ref.mav.seq == (seq + 2) % 256


def test_a_signing_codec_signs_its_packed_setpoints() -> None:
    key = bytes(range(32))
    codec = Codec(7, 191)
    codec.mav.signing.secret_key = key
    codec.mav.signing.sign_outgoing = True
    codec.mav.signing.link_id = 1
    frame = codec.attitude_target(1234, (1, 1), 128, (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 0.5)
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = key
    m = rx.decode(bytearray(frame))
    assert m.get_signed() and m.get_type() == "SET_ATTITUDE_TARGET" and m.body_roll_rate == pytest.approx(0.1)

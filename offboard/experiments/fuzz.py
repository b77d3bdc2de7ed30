"""Hostile MAVLink for fuzzing an endpoint (the service or the plant): seeded, reproducible datagrams.

The mix (fractions of ``n``):

* random bytes, 1–280 of them;
* valid frames truncated, or with one bit flipped (a CRC or header mismatch);
* **well-formed frames of every message id the dialect knows, with random payloads and a correct
  CRC** — these pass the parser and reach the handlers with whatever the bytes decode to: NaN, ±inf,
  1e38, negative counts, unterminated strings, out-of-range enums — from random system ids;
* a PARAM_SET storm at the target component: real parameter names with NaN, ±inf, huge, negative,
  out-of-range and wrongly typed values, and unknown names;
* ATTITUDE claiming to come from ``spoof`` with non-finite and absurd fields, and SET_ATTITUDE_TARGET
  claiming it with non-finite ones. A *plausible* impostor (finite, in range) is not bad input but a
  forgery: neither PX4 nor the bundled plant can tell it from the real sender without signing
  (:mod:`offboard.link.security`), so it is not in the mix.

Nothing here sends anything: :func:`hostile_datagrams` returns bytes for the caller's socket.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator, Sequence

from pymavlink.dialects.v20 import ardupilotmega as mav

__all__ = ["MIX", "frame", "hostile_datagrams"]

MIX: dict[str, float] = {"random": 0.25, "truncated": 0.1, "bitflip": 0.15, "wellformed": 0.3,
                         "param_storm": 0.12, "spoof": 0.08}
# never a valid value of any parameter here (every one is bounded): a storm of these must change nothing; as
# integers (PX4's byte-wise encoding) their bit patterns are huge or negative too
_BAD_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e9, -1e9)
_ABSURD = (*_BAD_FLOATS, 1e-45, -1.0, 0.0, 1e6)  # spoofed samples: anything goes
_NON_FINITE = (math.nan, math.inf, -math.inf)
_MSG_IDS = sorted(mav.mavlink_map)


def frame(msgid: int, payload: bytes, sysid: int, compid: int, seq: int = 0) -> bytes:
    """A MAVLink 2 frame with a correct CRC (the message's CRC_EXTRA) around any payload."""
    cls = mav.mavlink_map[msgid]
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    crc = mav.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([cls.crc_extra]))
    return hdr + payload + struct.pack("<H", crc.crc)


def _valid_templates(enc: mav.MAVLink, target: tuple[int, int]) -> list[bytes]:
    return [
        enc.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(enc),
        enc.set_attitude_target_encode(0, *target, 7, (1, 0, 0, 0), 0, 0, 0, 0.5).pack(enc),
        enc.param_set_encode(*target, b"NDO_L", 0.2, mav.MAV_PARAM_TYPE_REAL32).pack(enc),
        enc.command_long_encode(*target, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc),
    ]


def hostile_datagrams(
    n: int,
    *,
    seed: int,
    target: tuple[int, int] = (1, 191),
    param_names: Sequence[str] = ("NDO_L",),
    spoof: tuple[int, int] = (1, 1),
    sysids: Sequence[int] = (7, 42, 200, 250),
) -> Iterator[bytes]:
    """``n`` datagrams of the mix above; PARAM_SETs go to ``target`` (sysid, compid) with ``param_names``."""
    rng = random.Random(seed)
    enc = mav.MAVLink(None, srcSystem=250, srcComponent=190)
    templates = _valid_templates(enc, target)
    kinds = list(MIX)
    weights = [MIX[k] for k in kinds]
    for i in range(n):
        kind = rng.choices(kinds, weights)[0]
        if kind == "random":
            yield rng.randbytes(rng.randint(1, 280))
        elif kind == "truncated":
            t = rng.choice(templates)
            yield t[: rng.randint(1, len(t) - 1)]
        elif kind == "bitflip":
            b = bytearray(rng.choice(templates))
            j = rng.randrange(1, len(b))
            b[j] ^= 1 << rng.randrange(8)
            yield bytes(b)
        elif kind == "wellformed":
            msgid = rng.choice(_MSG_IDS)
            size = mav.mavlink_map[msgid].unpacker.size
            payload = rng.randbytes(rng.randint(1, size))  # MAVLink 2 may trim trailing zeros: any length ≤ size
            yield frame(msgid, payload, rng.choice(sysids), rng.randint(0, 255), i)
        elif kind == "param_storm":
            name = rng.choice([*param_names, "NO_SUCH_PARAM", ""]).encode()
            ptype = rng.choice([mav.MAV_PARAM_TYPE_REAL32, mav.MAV_PARAM_TYPE_INT32])
            payload = struct.pack("<fBB16sB", rng.choice(_BAD_FLOATS), *target, name, ptype)
            yield frame(mav.MAVLINK_MSG_ID_PARAM_SET, payload, rng.choice(sysids), 190, i)
        elif rng.random() < 0.5:  # spoofed ATTITUDE: non-finite or absurd, any time stamp
            fields = [rng.choice(_ABSURD) for _ in range(6)]
            t_ms = rng.randint(0, 2**32 - 1)
            yield frame(mav.MAVLINK_MSG_ID_ATTITUDE, struct.pack("<I6f", t_ms, *fields), *spoof, i)
        else:  # a spoofed SET_ATTITUDE_TARGET, non-finite (one finite and in range would be obeyed, as by PX4)
            fields = [rng.choice(_NON_FINITE) for _ in range(8)]
            payload = struct.pack("<I8fBBB", rng.randint(0, 2**32 - 1), *fields, spoof[0], 1, rng.randrange(256))
            yield frame(mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, payload, *spoof, i)

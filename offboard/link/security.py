"""Who may talk to a link: MAVLink 2 message signing and a system-id allowlist for commanding senders.

Signing is pymavlink's (the MAVLink 2 signing protocol: a 48-bit timestamp in 10 µs units since
2015-01-01 and the first 6 bytes of SHA-256(key ‖ frame) appended to every frame). One
:class:`MAVLinkSigning` state is shared by a link's encoder and all its per-peer parsers, so the
replay check (each (link id, system, component) stream's timestamp must increase) holds across peers:
a frame captured from one address and replayed from another is refused too.

Policy, with a key:

* every frame we send is signed;
* a *commanding* message (:data:`COMMANDING`: parameter writes, commands, mode changes, setpoints,
  manual control, mission writes, signing setup) that is unsigned or wrongly signed is refused and
  counted;
* other unsigned messages (telemetry: HEARTBEAT, ATTITUDE, …) are accepted unless ``require_all``:
  most autopilots in the field do not sign, and a companion must still hear them. ``require_all``
  is ArduPilot's own rule on a signed link (it lets RADIO_STATUS through unsigned, as here).

The allowlist (``allow_sysids``) applies to commanding messages, signed or not: a PARAM_SET or a
COMMAND_LONG from any other system id is dropped before any handler sees it, and counted.

Key files: 64 hexadecimal characters are the 32-byte key itself; anything else is a passphrase,
hashed with SHA-256 to the key exactly as MAVProxy's ``signing setup PASSPHRASE`` does, so the same
file serves MAVProxy users and this project.
"""

from __future__ import annotations

import hashlib
import re
import time
from dataclasses import dataclass
from pathlib import Path

from offboard.errors import UsageError
from offboard.link.mavlink import mavlink

__all__ = [
    "COMMANDING",
    "LinkSecurity",
    "key_from_text",
    "load_key",
    "new_signing_state",
    "parse_sysids",
    "signing_timestamp",
]

M = mavlink
KEY_LEN = 32
SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing timestamp's origin

COMMANDING: frozenset[int] = frozenset(
    {
        M.MAVLINK_MSG_ID_PARAM_SET,
        M.MAVLINK_MSG_ID_PARAM_EXT_SET,
        M.MAVLINK_MSG_ID_COMMAND_LONG,
        M.MAVLINK_MSG_ID_COMMAND_INT,
        M.MAVLINK_MSG_ID_SET_MODE,
        M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
        M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        M.MAVLINK_MSG_ID_MANUAL_CONTROL,
        M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE,
        M.MAVLINK_MSG_ID_MISSION_COUNT,
        M.MAVLINK_MSG_ID_MISSION_ITEM,
        M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
        M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
        M.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
        M.MAVLINK_MSG_ID_SET_HOME_POSITION,
        M.MAVLINK_MSG_ID_SETUP_SIGNING,
        M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
    }
)
_UNSIGNED_ALWAYS = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})


@dataclass(frozen=True, slots=True)
class LinkSecurity:
    """What a link accepts; the default accepts everything (no key, no allowlist)."""

    key: bytes | None = None
    require_all: bool = False  # with a key: refuse every unsigned message, not only commanding ones
    allow_sysids: frozenset[int] | None = None  # None: any system may send commanding messages
    link_id: int = 0  # the signing link id of our outgoing frames

    def __post_init__(self) -> None:
        if self.key is not None and len(self.key) != KEY_LEN:
            raise UsageError(f"a MAVLink signing key is {KEY_LEN} bytes, got {len(self.key)}")
        if self.require_all and self.key is None:
            raise UsageError("--signing-require-all needs --signing-key")
        if self.allow_sysids is not None and not all(0 < s < 256 for s in self.allow_sysids):
            raise UsageError(f"system ids are 1..255, got {sorted(self.allow_sysids)}")
        if not 0 <= self.link_id < 256:
            raise UsageError(f"signing link id is 0..255, got {self.link_id}")

    @property
    def active(self) -> bool:
        return self.key is not None or self.allow_sysids is not None

    def allows_unsigned(self, msg_id: int) -> bool:
        """With a key: may an unsigned (or wrongly signed) message of this id be accepted?"""
        if msg_id in _UNSIGNED_ALWAYS:
            return True
        return not self.require_all and msg_id not in COMMANDING

    def allows_sender(self, msg_id: int, sysid: int) -> bool:
        return self.allow_sysids is None or msg_id not in COMMANDING or sysid in self.allow_sysids


def signing_timestamp(now_s: float | None = None) -> int:
    """The MAVLink signing timestamp: 10 µs units since 2015-01-01 (what pymavlink's mavutil starts at)."""
    now = time.time() if now_s is None else now_s
    return int(max(0.0, now - SIGNING_EPOCH_S) * 100_000)


def new_signing_state(security: LinkSecurity) -> mavlink.MAVLinkSigning | None:
    """One link's signing state (None without a key): shared by its encoder and every peer's parser."""
    if security.key is None:
        return None
    state = mavlink.MAVLinkSigning()
    state.secret_key = security.key
    state.sign_outgoing = True
    state.link_id = security.link_id
    state.timestamp = signing_timestamp()
    state.allow_unsigned_callback = lambda _mav, msg_id: security.allows_unsigned(int(msg_id))
    return state


_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


def key_from_text(text: str) -> bytes:
    """64 hex characters → the key; otherwise a passphrase → SHA-256 (MAVProxy's ``signing setup``)."""
    stripped = text.strip()
    if not stripped:
        raise UsageError("the signing key file is empty")
    if _HEX_KEY.fullmatch(stripped):
        return bytes.fromhex(stripped)
    return hashlib.sha256(stripped.encode("utf-8")).digest()


def load_key(path: Path) -> bytes:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"signing key file {path}: {exc}") from None
    return key_from_text(text)


def parse_sysids(text: str) -> frozenset[int]:
    """``1,255`` → {1, 255}; a clear error otherwise."""
    try:
        ids = frozenset(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise UsageError(f"--allow-sysid {text!r}: expected comma-separated system ids, e.g. 1,255") from None
    if not ids or not all(0 < s < 256 for s in ids):
        raise UsageError(f"--allow-sysid {text!r}: system ids are 1..255")
    return ids


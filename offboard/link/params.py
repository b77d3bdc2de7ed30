"""MAVLink parameter protocol, server half: a fixed, typed, validated table and its wire encoding.

Shared by ``sim_bridge`` (the plant's SIM_* and failsafe parameters) and, later, the offboard
service (its gains). Facts followed (docs and PX4/ArduPilot source):

* param_id is at most 16 characters, NUL-terminated only when shorter;
* the set of names and their indices never change at run time (clients cache by index);
* integers travel in the float field: PX4 byte-wise (the int32's bits reinterpreted),
  ArduPilot by numeric cast — a client picks the decoding from HEARTBEAT.autopilot;
* every PARAM_SET is answered by a PARAM_VALUE, also when refused (with the unchanged value).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from offboard.errors import OffboardError
from offboard.link.mavlink import MAVLinkMessage, mavlink

__all__ = ["Flavour", "ParamError", "ParamSpec", "ParamTable", "decode_param_value", "encode_param_value"]

Flavour = Literal["px4", "ardupilot"]
Kind = Literal["float", "int32", "uint8"]

_WIRE_TYPE = {
    "float": mavlink.MAV_PARAM_TYPE_REAL32,
    "int32": mavlink.MAV_PARAM_TYPE_INT32,
    "uint8": mavlink.MAV_PARAM_TYPE_UINT8,
}


_SIGNED_INT_TYPES = (mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT32)
_UNSIGNED_INT_TYPES = (mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_UINT16, mavlink.MAV_PARAM_TYPE_UINT32)


class ParamError(OffboardError, ValueError):
    """A parameter set was refused; the message says why."""


def encode_param_value(flavour: Flavour, value: float, param_type: int) -> float:
    """The float that carries ``value`` of ``param_type`` in PARAM_VALUE / PARAM_SET for this flavour."""
    if param_type in _SIGNED_INT_TYPES or param_type in _UNSIGNED_INT_TYPES:
        if flavour == "px4":
            fmt = "<i" if param_type in _SIGNED_INT_TYPES else "<I"
            return float(struct.unpack("<f", struct.pack(fmt, int(value)))[0])
        return float(int(value))
    return float(value)


def decode_param_value(flavour: Flavour, wire: float, param_type: int) -> float:
    """Inverse of :func:`encode_param_value`: what a PARAM_VALUE / PARAM_SET float means."""
    if flavour == "px4" and (param_type in _SIGNED_INT_TYPES or param_type in _UNSIGNED_INT_TYPES):
        raw = struct.pack("<f", wire)  # the bits are the integer (even if they read as NaN/inf)
        fmt = "<i" if param_type in _SIGNED_INT_TYPES else "<I"
        return float(struct.unpack(fmt, raw)[0])
    return float(wire)


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    min: float
    max: float
    kind: Kind = "float"
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r} must be 1..16 ASCII characters")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")


Validator = Callable[[str, float], str | None]


class ParamTable:
    """Ordered parameters with values; ``validator`` may refuse a combination (returns a reason)."""

    def __init__(self, specs: Sequence[ParamSpec], flavour: Flavour, validator: Validator | None = None) -> None:
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate parameter names")
        self.flavour: Flavour = flavour
        self._specs = {s.name: s for s in specs}
        self._order = names
        self._index = {n: i for i, n in enumerate(names)}
        self._values: dict[str, float] = {s.name: float(s.default) for s in specs}
        self._validator = validator
        self._listeners: list[Callable[[str, float], None]] = []

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    @property
    def names(self) -> list[str]:
        return list(self._order)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def on_change(self, fn: Callable[[str, float], None]) -> None:
        self._listeners.append(fn)

    def set(self, name: str, value: float) -> float:
        """Validate and store; return the stored value or raise ParamError (value unchanged)."""
        spec = self._specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name}")
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise ParamError(f"{name}: {value!r} is not a finite number")
        if spec.kind != "float":
            if value != math.floor(value):
                raise ParamError(f"{name}: {value!r} is not an integer")
            value = float(int(value))
        if not (spec.min <= value <= spec.max):
            raise ParamError(f"{name}: {value:g} outside [{spec.min:g}, {spec.max:g}]")
        if self._validator is not None:
            reason = self._validator(name, value)
            if reason:
                raise ParamError(f"{name}: {reason}")
        old = self._values[name]
        self._values[name] = float(value)
        if old != value:
            for fn in self._listeners:
                fn(name, float(value))
        return float(value)

    def store(self, name: str, value: float) -> None:
        """Store a value that follows from another accepted one (no validation, no listeners)."""
        if name not in self._specs:
            raise ParamError(f"unknown parameter {name}")
        self._values[name] = float(value)

    def update(self, values: Iterable[tuple[str, float]]) -> None:
        for n, v in values:
            self.set(n, v)

    # -- wire encoding -----------------------------------------------------------------------
    def wire_value(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) as this flavour puts them in PARAM_VALUE."""
        spec = self._specs[name]
        wire_type = int(_WIRE_TYPE[spec.kind])
        return encode_param_value(self.flavour, self._values[name], wire_type), wire_type

    def decode_set(self, name: str, param_value: float, param_type: int) -> float:
        """The value a PARAM_SET means, given the flavour's integer encoding and its param_type."""
        spec = self._specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name}")
        if param_type == mavlink.MAV_PARAM_TYPE_REAL32 or spec.kind == "float":
            return float(param_value)  # the float32 as it came (what an autopilot stores)
        return decode_param_value(self.flavour, param_value, param_type)

    def param_value_msg(self, name: str) -> MAVLinkMessage:
        value, wire_type = self.wire_value(name)
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"), value, wire_type, len(self._order), self._index[name]
        )


def shortest_float32(wire: float) -> float:
    """The decimal a user typed, from the float32 that carried it: 0.08 arrives as 0.07999999821186066 and is
    stored as 0.08 (the shortest decimal that rounds to the same float32; NaN and inf pass through)."""
    if not math.isfinite(wire):
        return float(wire)
    return float(repr(np.float32(wire)).removeprefix("np.float32(").removesuffix(")"))


def param_id_str(raw: bytes | str) -> str:
    """param_id as text: up to 16 characters, NUL-terminated only when shorter."""
    if isinstance(raw, bytes):
        raw = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
    return raw.split("\0", 1)[0][:16]

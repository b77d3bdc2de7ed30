"""Parameter table: validation and the two integer encodings on the wire."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.link.mavlink import mavlink
from offboard.link.params import ParamError, ParamSpec, ParamTable, param_id_str

SPECS = [
    ParamSpec("GAIN", 1.0, 0.0, 10.0),
    ParamSpec("MODE", 1, -1000, 100000, "int32"),
    ParamSpec("FLAG", 0, 0, 1, "uint8"),
]


def table(flavour: str = "px4") -> ParamTable:
    return ParamTable(SPECS, flavour, lambda n, v: "gain 7 is cursed" if n == "GAIN" and v == 7.0 else None)  # type: ignore[arg-type]


@given(v=st.integers(-1000, 100000))
def test_px4_int32_is_bytewise_and_round_trips(v: int) -> None:
    t = table("px4")
    t.set("MODE", v)
    wire, typ = t.wire_value("MODE")
    assert typ == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", wire) == struct.pack("<i", v)
    assert t.decode_set("MODE", wire, typ) == v


@given(v=st.integers(-1000, 100000))
def test_ardupilot_int32_is_a_cast(v: int) -> None:
    t = table("ardupilot")
    t.set("MODE", v)
    wire, typ = t.wire_value("MODE")
    assert wire == float(v) and typ == mavlink.MAV_PARAM_TYPE_INT32
    assert t.decode_set("MODE", float(v), typ) == v


def test_refusals_leave_the_value_unchanged() -> None:
    t = table()
    changes: list[tuple[str, float]] = []
    t.on_change(lambda n, v: changes.append((n, v)))
    for name, bad in [("GAIN", math.nan), ("GAIN", math.inf), ("GAIN", 11.0), ("GAIN", 7.0), ("MODE", 1.5),
                      ("FLAG", 2), ("NOPE", 1.0)]:
        with pytest.raises(ParamError):
            t.set(name, bad)
    assert t["GAIN"] == 1.0 and t["MODE"] == 1 and t["FLAG"] == 0 and changes == []
    t.set("GAIN", 2.5)
    assert changes == [("GAIN", 2.5)]


def test_param_value_message_carries_count_and_index() -> None:
    t = table()
    msg = t.param_value_msg("FLAG")
    assert (msg.param_count, msg.param_index, msg.param_type) == (3, 2, mavlink.MAV_PARAM_TYPE_UINT8)
    assert t.name_at(2) == "FLAG" and t.name_at(3) is None and t.name_at(-1) is None


def test_param_id_sixteen_characters_without_nul() -> None:
    assert param_id_str(b"ABCDEFGHIJKLMNOP") == "ABCDEFGHIJKLMNOP"
    assert param_id_str(b"SIM_MASS\0\0\0junk") == "SIM_MASS"
    with pytest.raises(ValueError):
        ParamSpec("A_NAME_LONGER_THAN_16", 0, 0, 1)
    with pytest.raises(ValueError):
        ParamTable([ParamSpec("X", 0, 0, 1), ParamSpec("X", 0, 0, 1)], "px4")

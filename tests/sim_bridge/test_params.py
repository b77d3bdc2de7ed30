"""Parameter protocol with independent clients: pymavlink's mavparm and MAVProxy (headless)."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavparm, mavutil

from sim_bridge.cli import default_param_set
from sim_bridge.sim_params import build_param_table

from .conftest import Bridge, gcs, recv, recv_until, run_mavproxy

M = mavutil.mavlink


def fetch_all(m: Any, timeout: float = 5.0) -> dict[str, Any]:
    m.param_fetch_all()
    got: dict[str, Any] = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        p = recv(m, "PARAM_VALUE", 0.5)
        if p is None:
            if got and len(got) == next(iter(got.values())).param_count:
                break
            continue
        got[p.param_id] = p
    return got


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_list_is_complete_indexed_and_encoded_by_flavour(start_bridge: Callable[..., Bridge], flavour: str) -> None:
    b = start_bridge("--flavour", flavour)
    m = gcs(b.port)
    params = fetch_all(m)
    count = {p.param_count for p in params.values()}
    assert len(count) == 1 and len(params) == count.pop()
    assert sorted(p.param_index for p in params.values()) == list(range(len(params)))
    assert {"SIM_MASS", "SIM_IXX", "SIM_DIST_TYPE", "SIM_DIST_SCALE", "SIM_RATE_P"} <= set(params)
    timeout_name = "COM_OF_LOSS_T" if flavour == "px4" else "GUID_TIMEOUT"
    assert timeout_name in params
    assert params["SIM_IXX"].param_value == pytest.approx(1.25)  # Table I
    # integers: PX4 byte-wise in the float field, ArduPilot by cast
    axes = params["SIM_DIST_AXES"]
    assert axes.param_type == M.MAV_PARAM_TYPE_INT32
    if flavour == "px4":
        assert struct.unpack("<i", struct.pack("<f", axes.param_value))[0] == 7
    else:
        assert axes.param_value == 7.0


def test_mavparm_round_trip_and_refusals(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot")
    m = gcs(b.port)
    parms = mavparm.MAVParmDict()
    assert parms.mavset(m, "SIM_DIST_SCALE", 0.5, retries=3)
    m.param_fetch_one("SIM_DIST_SCALE")
    assert recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_DIST_SCALE").param_value == 0.5
    # refused sets are answered with the unchanged value and a STATUSTEXT
    for bad in (math.nan, math.inf, 1e9):
        m.param_set_send("SIM_DIST_SCALE", bad)

        def both(ms: list[Any]) -> bool:
            return {x.get_type() for x in ms} >= {"PARAM_VALUE", "STATUSTEXT"}

        got = recv_until(m, ["PARAM_VALUE", "STATUSTEXT"], both)
        pv = [x for x in got if x.get_type() == "PARAM_VALUE" and x.param_id == "SIM_DIST_SCALE"]
        assert pv and pv[0].param_value == 0.5
        assert any(x.get_type() == "STATUSTEXT" and "Param rejected" in x.text for x in got)
    # an integer parameter with a fractional value is refused too, and ArduPilot says why in PARAM_ERROR
    m.param_set_send("GUID_OPTIONS", 2.5, M.MAV_PARAM_TYPE_INT32)
    got = recv_until(m, ["PARAM_VALUE", "PARAM_ERROR"], lambda ms: len(ms) >= 2)
    pv = [x for x in got if x.get_type() == "PARAM_VALUE" and x.param_id == "GUID_OPTIONS"]
    err = [x for x in got if x.get_type() == "PARAM_ERROR"]
    assert pv and pv[0].param_value == 0.0
    assert err and err[0].param_id == "GUID_OPTIONS" and err[0].error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    assert err[0].target_system == 255 and err[0].param_index == pv[0].param_index
    m.param_set_send("NO_SUCH_PARAM", 1.0)
    err2 = recv(m, "PARAM_ERROR", 2.0)
    assert err2 is not None and err2.param_id == "NO_SUCH_PARAM" and err2.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_px4_integer_set_is_decoded_bytewise(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4")
    m = gcs(b.port)
    parms = mavparm.MAVParmDict()
    assert parms.mavset(m, "COM_OBL_RC_ACT", 4, parm_type=M.MAV_PARAM_TYPE_INT32)
    m.param_fetch_one("COM_OBL_RC_ACT")
    pv = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4


@pytest.mark.long
@pytest.mark.paired
def test_mavproxy_lists_and_sets(start_bridge: Callable[..., Bridge], tmp_path: Path) -> None:
    b = start_bridge("--flavour", "px4")
    out = run_mavproxy(
        b.port,
        tmp_path,
        [
            ("param fetch", 3.0),
            ("param set SIM_DIST_SCALE 0.25", 1.5),
            ("param set COM_OBL_RC_ACT 4", 1.5),
            ("param show COM_OBL_RC_ACT", 0.5),
        ],
    )
    count = len(build_param_table(default_param_set(), "px4"))
    assert f"Received {count} parameters" in out  # every one of them (param_count)
    assert "COM_OBL_RC_ACT   4" in out
    saved = (tmp_path / "mav.parm").read_text()
    assert "SIM_MASS" in saved and "COM_OF_LOSS_T" in saved
    # the bridge itself holds the new values
    m = gcs(b.port)
    got = fetch_all(m)
    assert got["SIM_DIST_SCALE"].param_value == 0.25
    assert struct.unpack("<i", struct.pack("<f", got["COM_OBL_RC_ACT"].param_value))[0] == 4

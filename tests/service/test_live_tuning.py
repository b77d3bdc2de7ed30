"""Live tuning of `offboard run` from a ground station on sim-bridge's other link (routed, as through PX4):
pymavlink's own parameter helpers list, read and set the service's parameters at component 191; valid sets
take effect in flight, invalid ones are refused with the unchanged value and a STATUSTEXT; values persist."""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavparm, mavutil

from offboard.control.params import resolve_param_path
from offboard.link.params import decode_param_value
from offboard.service.param_store import MARKER
from tests.service.conftest import Service, Vehicle

M = mavutil.mavlink
COMPID = 191


def fly(vehicle: Callable[..., Vehicle], service: Callable[..., Service], *args: str) -> tuple[Vehicle, Service]:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--engage", "--arm", "--configure", *args)
    s.wait_for(r"in control", 15)
    s.wait_for(r"parameter server: \d+ parameters at component 191", 5)
    v.gcs.target_system, v.gcs.target_component = 1, COMPID
    return v, s


def fetch_all(v: Vehicle, timeout: float = 4.0) -> dict[str, Any]:
    """PARAM_REQUEST_LIST through pymavlink, then by index whatever the stream lost (as MAVProxy does)."""
    v.drain()
    v.gcs.param_fetch_start = 0.0  # pymavlink skips a fetch within 2 s of the last one
    v.gcs.param_fetch_all()
    got: dict[int, Any] = {}
    count = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (count is None or len(got) < count):
        m = v.gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
        if m is None:
            for i in set(range(count or 0)) - set(got):
                v.gcs.mav.param_request_read_send(1, COMPID, b"", i)
            continue
        if m.get_srcComponent() == COMPID:
            got[int(m.param_index)] = m
            count = int(m.param_count)
    assert count is not None and len(got) == count, f"{len(got)} of {count} parameters"
    return {m.param_id: m for m in got.values()}


def set_param(v: Vehicle, name: str, value: float) -> tuple[float, list[str]]:
    """pymavlink's MAVParmDict.mavset (retries, waits for the echo); (value echoed, STATUSTEXTs seen)."""
    v.drain()
    texts: list[str] = []

    def hook(_conn: Any, m: Any) -> None:  # mavset's recv_match discards what it does not wait for
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == COMPID:
            texts.append(m.text)

    v.gcs.message_hooks.append(hook)
    try:
        assert mavparm.MAVParmDict().mavset(v.gcs, name, value, retries=3), f"no PARAM_VALUE for {name}"
    finally:
        v.gcs.message_hooks.remove(hook)
    echoed = None
    deadline = time.monotonic() + 1.0
    v.gcs.mav.param_request_read_send(1, COMPID, name.encode(), -1)
    while time.monotonic() < deadline and echoed is None:
        m = v.gcs.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=0.3)
        if m is None or m.get_srcComponent() != COMPID:
            continue
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.param_id == name:  # integers byte-wise, as PX4 (the vehicle flown) encodes them
            echoed = decode_param_value("px4", float(m.param_value), int(m.param_type))
    assert echoed is not None
    return echoed, texts


def statustexts(v: Vehicle, seconds: float) -> list[str]:
    out = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        m = v.gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=left)
        if m is not None and m.get_srcComponent() == COMPID:
            out.append(m.text)
    return out


def test_a_ground_station_lists_reads_and_sets_the_services_parameters(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    v, s = fly(vehicle, service, "--tune-state", str(tmp_path / "state.toml"))
    params = fetch_all(v)
    assert {"NDO_L", "MDL_P1", "CL_A1", "TAU_R", "WN_Y", "THR_HOVER", "ENV_TILT_DEG", "OUT_MODE"} <= set(params)
    assert all(len(n) <= 16 for n in params)
    assert sorted(int(p.param_index) for p in params.values()) == list(range(len(params)))
    # eq. (14)'s per-sample gain of the rates preset at 100 Hz: 1 - e^{-20 * 0.01}
    assert params["NDO_L"].param_value == pytest.approx(1 - math.exp(-0.2), rel=1e-6)
    assert params["CL_P1"].param_value == pytest.approx(-4.0, rel=1e-4)
    # PX4 convention for integers: the int32's bytes in the float field
    assert params["OUT_MODE"].param_type == M.MAV_PARAM_TYPE_INT32
    # read by index gives the same parameter as by name
    v.drain()
    v.gcs.mav.param_request_read_send(1, COMPID, b"", int(params["CL_P1"].param_index))
    m = v.recv("PARAM_VALUE", 2.0, lambda p: p.get_srcComponent() == COMPID)
    assert m is not None and m.param_id == "CL_P1"
    # a pole set keeps the other pole and moves the coefficient form with it
    echoed, _ = set_param(v, "CL_P1", -3.0)
    assert echoed == pytest.approx(-3.0)
    after = fetch_all(v)
    assert after["CL_P2"].param_value == pytest.approx(-4.0, rel=1e-4)
    z1, z2 = math.exp(-0.03), math.exp(-0.04)
    assert after["CL_A1"].param_value == pytest.approx(-(z1 + z2), rel=1e-6)
    assert after["CL_A2"].param_value == pytest.approx(z1 * z2, rel=1e-6)
    s.wait_for(r"parameter CL_P1 = -3 applied \(with CL_A1, CL_A2\)", 5)
    # the attitude filter's rate-bias learning (D14): on in this preset, an int32 switched off live
    assert params["ATT_BIAS_ON"].param_type == M.MAV_PARAM_TYPE_INT32
    assert decode_param_value("px4", float(params["ATT_BIAS_ON"].param_value), M.MAV_PARAM_TYPE_INT32) == 1
    echoed, _ = set_param(v, "ATT_BIAS_ON", 0)
    assert echoed == 0
    s.wait_for(r"parameter ATT_BIAS_ON = 0 applied", 5)
    # what the NDO observes (D22): the paper's angle-and-rate in this preset, switched to the rate alone live
    assert decode_param_value("px4", float(params["NDO_BY_RATE"].param_value), M.MAV_PARAM_TYPE_INT32) == 0
    echoed, _ = set_param(v, "NDO_BY_RATE", 1)
    assert echoed == 1
    assert s.wait_for(r"parameter NDO_BY_RATE = 1 applied", 5)


def test_invalid_and_destabilizing_sets_are_refused_with_the_unchanged_value_and_a_reason(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    v, s = fly(vehicle, service, "--tune-state", str(tmp_path / "state.toml"))
    before = fetch_all(v)
    ndo = float(before["NDO_L"].param_value)
    for name, bad, reason in (
        ("NDO_L", math.nan, "not a finite number"),
        ("NDO_L", 2.5, "outside"),
        ("CL_A2", 0.45, "not stable"),  # with CL_A1 = -1.92: a root at z = 1.65
        ("OUT_MODE", 1, "cannot change while in control"),
        ("ATT_BIAS_ON", 2, "outside"),
        ("NDO_BY_RATE", -1, "outside"),
    ):
        echoed, texts = set_param(v, name, bad)
        was = decode_param_value("px4", float(before[name].param_value), int(before[name].param_type))
        assert echoed == pytest.approx(was), (name, bad)
        texts += statustexts(v, 0.3)
        assert any(reason in t for t in texts), (name, texts)
    # the same pair reached through TUNE_HOLD, both changes applied at once
    for name, value in (("TUNE_HOLD", 1), ("CL_A2", 0.45), ("CL_A1", -1.4), ("TUNE_HOLD", 0)):
        echoed, _ = set_param(v, name, value)
        assert echoed == pytest.approx(value, rel=1e-6), name
    after = fetch_all(v)
    assert after["CL_P1"].param_value == pytest.approx(math.log(0.9) / 0.01, rel=1e-4)
    assert after["CL_P2"].param_value == pytest.approx(math.log(0.5) / 0.01, rel=1e-4)
    # a held change that would not fly is refused as a whole and the table shows what flies again
    for name, value in (("TUNE_HOLD", 1), ("MDL_A2", 1.2)):
        set_param(v, name, value)
    echoed, texts = set_param(v, "TUNE_HOLD", 0)
    assert echoed == 1.0  # refused: still holding
    assert fetch_all(v)["MDL_A2"].param_value == pytest.approx(float(before["MDL_A2"].param_value))
    assert float(fetch_all(v)["NDO_L"].param_value) == pytest.approx(ndo)
    roll = [math.degrees(m.roll) for m in v.attitudes(1.0) if m.get_type() == "ATTITUDE"]
    assert roll and max(abs(r) for r in roll) < 2.0  # still flying, level
    assert s.proc.poll() is None


def d_hat_after_a_push(v: Vehicle, seconds: float = 0.4, hz: float = 25.0) -> float:
    """Mean DHAT_R (NAMED_VALUE_FLOAT) over ``seconds`` after a 2 rad/s² roll push starts on the bridge."""
    v.gcs.target_component = 1
    for name, value in (("SIM_DIST_UNIT", 1), ("SIM_DIST_AXES", 1), ("SIM_DIST_AMP", 2.0)):
        v.gcs.param_set_send(name, value)  # REAL32: the bridge takes integers as plain floats too
        time.sleep(0.05)
    v.drain()
    v.gcs.param_set_send("SIM_DIST_TYPE", 1)
    ack = v.recv("PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_DIST_TYPE" and p.get_srcComponent() == 1)
    assert ack is not None
    values = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        m = v.gcs.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=left)
        if m is not None and m.name == "DHAT_R":
            values.append(float(m.value))
    v.gcs.param_set_send("SIM_DIST_TYPE", 0)
    v.gcs.target_component = COMPID
    assert len(values) >= 0.5 * seconds * hz
    return sum(values) / len(values)


@pytest.mark.long
@pytest.mark.paired
def test_a_notch_on_d_hat_is_set_live_bandwidth_first_and_one_beyond_nyquist_is_refused(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    """D21 from a ground station: the notch is off in the preset (0 Hz); its bandwidth alone changes nothing, then
    its frequency switches it on mid-flight; at 100 Hz a 60 Hz notch (above Nyquist) and a bandwidth beyond twice
    the frequency are refused with the reason and the value flown echoed."""
    v, s = fly(vehicle, service, "--tune-state", str(tmp_path / "state.toml"))
    before = fetch_all(v)
    assert float(before["NDO_NTCH_HZ"].param_value) == 0.0 and "NDO_NTCH_BW_Y" in before
    assert set_param(v, "NDO_NTCH_BW", 10.0)[0] == pytest.approx(10.0)
    assert set_param(v, "NDO_NTCH_HZ", 18.0)[0] == pytest.approx(18.0)
    s.wait_for(r"parameter NDO_NTCH_HZ = 18 applied", 5)
    for name, bad, reason in (("NDO_NTCH_HZ", 60.0, "below the Nyquist rate 50 Hz"),
                              ("NDO_NTCH_BW", 40.0, "at most twice its frequency")):
        echoed, texts = set_param(v, name, bad)
        assert echoed == pytest.approx(18.0 if name == "NDO_NTCH_HZ" else 10.0), (name, echoed)
        texts += statustexts(v, 0.3)
        assert reason in "".join(texts), (name, texts)  # STATUSTEXT carries it in 50-character pieces
    roll = [math.degrees(m.roll) for m in v.attitudes(1.0) if m.get_type() == "ATTITUDE"]
    assert roll and max(abs(r) for r in roll) < 2.0  # flying level with the notch
    assert s.proc.poll() is None


@pytest.mark.long
def test_an_ndo_gain_set_mid_flight_changes_how_fast_the_estimate_converges(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    """L = 0.01 per sample at 100 Hz is a 1 s observer, L = 0.3 a 28 ms one: in the first 0.4 s of a push the
    fast one's d-hat is several times the slow one's."""
    # 25 Hz: seven messages a tick (the array and six NAMED_VALUE_FLOAT) must fit PX4's forwarding, which passes
    # on one message per 4 ms through a 583-byte buffer (sim_bridge/forwarding.py): 50 Hz would lose some
    v, s = fly(vehicle, service, "--telemetry-hz", "25", "--tune-state", str(tmp_path / "state.toml"))
    assert set_param(v, "NDO_L", 0.01)[0] == pytest.approx(0.01)
    time.sleep(1.0)
    slow = d_hat_after_a_push(v)
    time.sleep(4.0)  # the push is off again: let the estimate settle
    assert set_param(v, "NDO_L", 0.3)[0] == pytest.approx(0.3)
    time.sleep(1.0)
    fast = d_hat_after_a_push(v)
    print(f"mean d-hat over 0.4 s of a 2 rad/s² push: L = 0.01 {slow:.3f}, L = 0.3 {fast:.3f} rad/s²")
    assert fast > 3.0 * slow > 0, (slow, fast)
    assert s.proc.poll() is None


@pytest.mark.long
@pytest.mark.paired
def test_tuned_values_persist_and_are_resumed_only_when_asked(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    mine = tmp_path / "mine.toml"
    shutil.copyfile(str(resolve_param_path("rates")), mine)
    original = mine.read_text()
    v, s = fly(vehicle, service, "--params", str(mine))
    assert set_param(v, "NDO_L", 0.25)[0] == pytest.approx(0.25)
    assert set_param(v, "TAU_Y", 0.08)[0] == pytest.approx(0.08)
    time.sleep(0.6)
    code, _ = s.stop()
    assert code == 0
    text = mine.read_text()
    assert text.startswith(original.rstrip("\n")) and MARKER in text  # the user's comments kept
    assert "NDO_L = 0.25" in text and "TAU_Y = 0.08" in text
    assert not list(tmp_path.glob(".mine.toml.*"))  # no temporary file left behind

    again = service("--connect", v.url, "--params", str(mine), "--configure")
    again.wait_for(r"2 tuned value\(s\) in .*mine.toml not applied \(--resume-params applies them\)", 15)
    v.gcs.target_component = COMPID
    assert float(fetch_all(v)["NDO_L"].param_value) == pytest.approx(1 - math.exp(-0.2), rel=1e-6)
    again.stop()

    resumed = service("--connect", v.url, "--params", str(mine), "--configure", "--resume-params")
    resumed.wait_for(r"resumed NDO_L: 0.181\d* -> 0.25", 15)
    resumed.wait_for(r"resumed TAU_Y: 0.05 -> 0.08", 2)
    assert float(fetch_all(v)["NDO_L"].param_value) == pytest.approx(0.25)
    resumed.stop()


def test_a_shipped_preset_is_never_written_its_tuned_values_go_to_the_state_file(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    preset = Path(str(resolve_param_path("rates")))
    before = preset.read_bytes()
    state = tmp_path / "rates.tuned.toml"
    v, s = fly(vehicle, service, "--tune-state", str(state))
    assert set_param(v, "THR_HOVER", 0.45)[0] == pytest.approx(0.45)
    time.sleep(0.6)
    s.stop()
    assert preset.read_bytes() == before
    assert 'design = "rates"' in state.read_text() and "THR_HOVER = 0.45" in state.read_text()


def test_the_sample_rate_changes_only_out_of_control_and_carries_the_design(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    """Attached but not engaged: CTL_RATE_HZ 50 re-asks the stream, measures it and carries the design (NDO_L
    becomes the same -20 rad/s observer at 20 ms); the pilot's switch then flies at 50 Hz; in control the
    rate is refused."""
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--configure", "--tune-state", str(tmp_path / "state.toml"))
    s.wait_for(r"parameter server: \d+ parameters at component 191", 15)
    v.gcs.target_system, v.gcs.target_component = 1, COMPID
    assert set_param(v, "CTL_RATE_HZ", 50.0)[0] == pytest.approx(50.0)
    s.wait_for(r"rate changed: ATTITUDE at (49|50|51)\.\d Hz, design carried to T = (19|20)\.\d+ ms", 5)
    time.sleep(0.3)
    params = fetch_all(v)
    assert params["NDO_L"].param_value == pytest.approx(1 - math.exp(-20 * 0.02), rel=2e-2)
    assert params["CL_P1"].param_value == pytest.approx(-4.0, rel=1e-3)  # continuous poles kept
    v.gcs.target_component = 1
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert v.command(176, 1, 6, 0) == 0  # the pilot switches to OFFBOARD
    s.wait_for(r"in control: rates output at (49|50|51)\.\d Hz", 8)
    v.gcs.target_component = COMPID
    echoed, texts = set_param(v, "CTL_RATE_HZ", 100.0)
    assert echoed == pytest.approx(50.0, rel=1e-2)  # the rate measured, refused: unchanged
    assert any("while in control" in t for t in texts + statustexts(v, 0.3))


def test_the_whole_list_arrives_through_px4s_forwarding_in_one_request(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    """One PARAM_REQUEST_LIST from the ground station on the PX4 bridge's other link: every PARAM_VALUE arrives
    without a re-request. The bridge forwards as PX4 does (583-byte buffer per link, one message per 4 ms,
    sim_bridge/forwarding.py); real PX4 delivered 18 of 36 of the server's old bursts of 10 every 5 ms."""
    v, _ = fly(vehicle, service)
    v.drain()
    v.gcs.mav.param_request_list_send(1, COMPID)
    got: dict[int, Any] = {}
    count = None
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and (count is None or len(got) < count):
        m = v.gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == COMPID:
            got[int(m.param_index)] = m
            count = int(m.param_count)
    assert count is not None and count > 30
    assert len(got) == count, f"{len(got)} of {count} through the forwarding"

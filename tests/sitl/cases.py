"""The `sitl` group's cases, written once; test_px4_sitl.py and test_ardupilot_sitl.py run them on each."""

from __future__ import annotations

import re
import signal
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil

from offboard.control.params import load_param_set
from offboard.service.gyro_filter import GYRO_LOWPASS_PARAM
from offboard.service.presets import preset_name
from tests.service.conftest import Service
from tests.sitl.conftest import Gcs, ground_station, sitl
from tests.sitl.flights import airborne, fly_steps, judge, mavproxy, never_diverged

M = mavutil.mavlink
DEFAULTS = {"px4": {"COM_OBL_RC_ACT": 0, "COM_RCL_EXCEPT": 0}, "ardupilot": {"GUID_TIMEOUT": 3.0}}


def judged(s: Service, msgs: list[object], what: str) -> None:
    """Every axis within tolerance and no automatic hand-back; on failure, what the service said."""
    try:
        print(what, judge(msgs, what))
        never_diverged(s)
    except AssertionError as exc:
        lines = [ln for ln in s.output.splitlines() if " INFO in control;" not in ln]
        raise AssertionError(f"{exc}\n--- offboard said (flight record: its --tlog, `offboard plot` draws it) ---\n"
                             + "\n".join(lines[-40:])) from None


def handshake_and_configuration_check(gcs: Gcs, services: Callable[..., Service]) -> None:
    """The autopilot's defaults are refused, naming the parameters; --configure sets them and it attaches."""
    for name, value in DEFAULTS[gcs.sitl.name].items():
        assert gcs.param(name, value) == value, name  # in the type the autopilot reports for it
    s = services("--connect", gcs.sitl.url)
    assert s.wait(60) == 6, s.output
    for name in DEFAULTS[gcs.sitl.name]:
        assert name in s.output, s.output
    s = services("--connect", gcs.sitl.url, "--configure")
    for name in DEFAULTS[gcs.sitl.name]:
        s.wait_for(rf"configured {name}: ", 60)
    rate = float(s.wait_for(r"ATTITUDE at ([\d.]+) Hz").group(1))
    asked = 1.0 / load_param_set(preset_name("rates", None, gcs.sitl.name)).ts_s  # PX4 100 Hz, ArduCopter 250 (D20)
    assert abs(rate / asked - 1.0) < 0.03, s.output  # the estimate of the real stream (PX4's 4 ms grid included)
    s.wait_for(r"parameter server: \d+ parameters", 10)
    code, _ = s.stop(signal.SIGINT)
    assert code == 0, s.output
    # a gyro low-pass other than the one the preset was identified with is said at the handshake
    lowpass = GYRO_LOWPASS_PARAM[gcs.sitl.name]
    was = gcs.param(lowpass)
    try:
        gcs.param(lowpass, was + 10.0)
        s = services("--connect", gcs.sitl.url, "--configure")
        s.wait_for(rf"{lowpass} is {was + 10.0:g} Hz, but this design was identified with {was:g} Hz", 30)
        s.wait_for(r"parameter server: \d+ parameters", 10)
        assert s.stop(signal.SIGINT)[0] == 0, s.output
    finally:
        gcs.param(lowpass, was)


def steps_and_sigint_hand_back(gcs: Gcs, services: Callable[..., Service], tmp_path: Path, *args: str) -> None:
    s, msgs = fly_steps(gcs, services, tmp_path, *args)
    judged(s, msgs, " ".join(args) or "the autopilot's rates preset (no --params)")
    assert "but this design was identified with" not in s.output  # the file's gyro filter is the SITL's
    code, took = s.stop(signal.SIGINT)
    assert code == 0 and took < 5.0, s.output
    hb = gcs.wait_mode(gcs.sitl.hold)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # still armed, still flying
    assert airborne(gcs.collect(2.0))


def attitude_steps_and_kill_9(gcs: Gcs, services: Callable[..., Service], tmp_path: Path) -> None:
    """Attitude output, the steps; then kill -9: no setpoint follows and the autopilot's own failsafe flies."""
    s, msgs = fly_steps(gcs, services, tmp_path, "--output", "attitude")
    judged(s, msgs, "attitude")
    s.proc.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    if gcs.sitl.name == "px4":
        hb = gcs.wait_mode("LOITER", 5.0)  # COM_OBL_RC_ACT = 5, set by --configure
        assert time.monotonic() - t_kill < 3.0
    else:  # GUID_TIMEOUT = 0.5 s (--configure): levels and holds, staying in GUIDED_NOGPS
        time.sleep(2.0)
        after = gcs.collect(2.0)
        hb = next(m for m in reversed(after) if m.get_type() == "HEARTBEAT")
        assert mavutil.mode_string_v10(hb) == "GUIDED_NOGPS"
        tilt = [abs(m.roll) + abs(m.pitch) for m in after if m.get_type() == "ATTITUDE"]
        assert tilt and max(tilt) < 0.03
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def identify_then_fly_its_file(gcs: Gcs, services: Callable[..., Service], tmp_path: Path) -> None:
    out = tmp_path / "identified.toml"
    takeoff = "5" if gcs.sitl.name == "px4" else "10"
    ident = services("--connect", gcs.sitl.url, "--engage", "--arm", "--takeoff", takeoff, "--configure",
                     "--out", str(out), command="identify")
    assert ident.wait(300) == 0, ident.output
    fits = tomllib.loads(out.read_text())["identification"]
    for axis in ("roll", "pitch"):
        assert fits[axis]["vaf_check"] >= 0.9 and 0.7 < fits[axis]["gain"] < 1.3, fits[axis]
    assert fits["yaw"]["tau_s"] > 3 * fits["roll"]["tau_s"]  # yaw's loop is the slow one, on both autopilots
    # the file is the autopilot's own preset (no --params) with what identify chose: its filter settings carry over
    preset = load_param_set(preset_name("rates", None, gcs.sitl.name))
    written = load_param_set(out)
    assert (written.rate_bias, written.attitude_filter_s) == (preset.rate_bias, preset.attitude_filter_s)
    # the gyro low-pass the loop was flown with, as the autopilot reports it to a ground station
    assert fits["gyro_lowpass_hz"] == pytest.approx(gcs.param(GYRO_LOWPASS_PARAM[gcs.sitl.name]))
    gcs.wait_mode(gcs.sitl.hold)
    steps_and_sigint_hand_back(gcs, services, tmp_path, "--params", str(out))


def parameters_through_routing_with_mavproxy(services: Callable[..., Service], tmp_path: Path, name: str) -> None:
    """MAVProxy on the autopilot's GCS link, as a user drives it: the whole list of component 191 through the
    autopilot's routing, and a set the service applies (attached, not flying: the flights are the other cases)."""
    s_info = sitl(name)
    s = services("--connect", s_info.url, "--configure")  # attached, on the ground: routing, not flight, is tested
    try:
        count = int(s.wait_for(r"parameter server: (\d+) parameters").group(1))
        sysid = s.wait_for(r"autopilot found: system (\d+)").group(1)
        out = mavproxy(s_info.gcs_url, tmp_path, [
            # MAVProxy sets only a name it holds: on a loaded machine (2026-12-21: 15-40 % CPU steal) the list
            # through PX4's forwarding took longer than 8 s once, so NDO_L is fetched by name before the set.
            # target_system first: while it is 0, MAVProxy's first autopilot HEARTBEAT sets target_system and
            # target_component to the autopilot's (mavproxy_link.py), undoing a "set target_component 191" typed
            # before it (our service's HEARTBEAT can be the first MAVProxy sees): the flake of 2026-12-21 and -22
            (f"set target_system {sysid}", 0.2), ("set target_component 191", 0.5), ("param fetch", 10.0),
            ("param fetch NDO_L", 2.0),
            ("param set NDO_L 0.2", 3.0),
            ("param show NDO_L", 1.0), ("set target_component 1", 0.5),
        ])
        got = [int(n) for n in re.findall(r"Received (\d+) parameters", out)]
        assert count in got, out[-3000:]
        try:
            s.wait_for(r"parameter NDO_L = 0\.2 applied", 5)
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n--- MAVProxy said ---\n{out[-3000:]}") from None
        assert re.search(r"NDO_L\s+0\.2", out), out[-2000:]
    finally:
        for _ in ground_station(name):  # land and disarm, on failure too (after MAVProxy let go of the port)
            pass

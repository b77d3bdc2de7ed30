"""`offboard identify` against sim-bridge in real time: the fitted inner loop is the one the bridge flies
(checked against scipy's step response of its PI rate loop), the file it writes flies, a poor fit is refused."""

from __future__ import annotations

import math
import signal as posix_signal
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from scipy import signal

from offboard.control.params import load_param_set, resolve_param_path
from tests.conftest import children_of, process_alive
from tests.service.conftest import Service, Vehicle

SIM_RATE_I = 10.0  # the bridge's default
# The still-air check (D19) is the subject of two tests here (one in the README's command); the others are about
# the fit and skip its ~15 s of flight, as a user may.
NO_STILL_CHECK = ("--still-check", "0")


def set_bridge_param(v: Vehicle, name: str, value: float, tries: int = 3) -> None:
    """Set a bridge parameter as a ground station does: again if no PARAM_VALUE confirms it (on a loaded machine,
    with identify computing beside it, one set in CI went unanswered for 3 s)."""
    for _ in range(tries):
        v.gcs.param_set_send(name, value)
        if v.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == name and p.param_value == pytest.approx(value)):
            return
    raise AssertionError(f"no PARAM_VALUE confirmed {name} = {value} after {tries} sets")


def identify(v: Vehicle, out: Path, *extra: str, code: int = 0) -> str:
    """`offboard identify` taking off from the bridge to 2 m; its exit code checked, its output returned."""
    ident = Service(["--connect", v.url, "--engage", "--arm", "--takeoff", "2", "--configure", "--out", str(out),
                     *extra], command="identify")
    try:
        assert ident.wait(90) == code, ident.output
    finally:
        ident.kill()
    return ident.output


def pi_loop_time_constant(p: float, i: float) -> float:
    """63 % rise time of the bridge's rate loop ω/ω_sp = (P s + I)/(s² + P s + I), from scipy."""
    t = np.linspace(0.0, 1.0, 20001)
    _, y = signal.step(signal.lti([p, i], [1.0, p, i]), T=t)
    return float(t[np.argmax(y >= 1.0 - math.exp(-1.0))])


# In the long group since 2026-12-25: ~40 s of real-time flight, and the README's command had reached 290-316 s
# of its 5 minutes on the 2-core machine; the rest of this module's identification flights are there already.
@pytest.mark.long
@pytest.mark.paired
def test_identify_finds_the_rate_loop_the_bridge_flies_and_writes_a_design_that_flies(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    v = vehicle("--flavour", "px4")
    set_bridge_param(v, "SIM_RATE_P", 30.0)  # not the default: the fit must find it, not assume it
    out = tmp_path / "ours.toml"
    # 5°/s keeps the loop linear: 30 × 0.087 rad/s = 2.6 rad/s² < the 3.84 rad/s² roll authority
    output = identify(v, out, "--axes", "roll", "--amplitude", "5")
    assert "handed back: the vehicle is in LOITER, armed" in output
    raw = tomllib.loads(out.read_text())
    fit = raw["identification"]["roll"]
    assert "gyro_lowpass_hz" not in raw["identification"]  # the bridge filters no gyro, so none is recorded
    expected = pi_loop_time_constant(30.0, SIM_RATE_I)
    assert fit["tau_s"] == pytest.approx(expected, rel=0.12), (fit, expected)
    assert fit["vaf_check"] >= 0.97 and fit["gain"] == pytest.approx(1.0, abs=0.08)
    assert raw["inner_loop"]["tau_s"][0] == fit["tau_s"]
    # the design was flown in still air with its NDO and without before it was written (the bridge
    # without noise holds still: nothing to slow)
    (still,) = raw["identification"]["still_air"]
    assert still["verdict"] == "kept" and still["samples"] >= 450  # 5 s of 100 Hz
    assert 4.0 <= still["mode_hz"] <= 45.0 and "excites" not in output  # looked for a mode (D21), none excited
    assert still["ndo_pole_rad_s"] == raw["design"]["ndo_pole_rad_s"]
    assert "flying the design in still air: 5 s with the NDO, 5 s without" in output
    pset = load_param_set(out)  # the core's checks pass
    assert pset.inner_loop.tau_s[0] == pytest.approx(fit["tau_s"])
    v.wait_mode("LOITER")
    # and `offboard run` flies it: pilot switches back to OFFBOARD, the service attaches and holds level
    s = service("--connect", v.url, "--params", str(out), "--configure")
    s.wait_for(r"ATTITUDE at", 10)
    assert v.command(176, 1, 6, 0) == 0  # MAV_CMD_DO_SET_MODE OFFBOARD
    s.wait_for(r"in control", 5)
    roll = [math.degrees(m.roll) for m in v.attitudes(2.0) if m.get_type() == "ATTITUDE"]
    assert roll and max(abs(r) for r in roll) < 2.0


@pytest.mark.long
@pytest.mark.paired
def test_identify_per_axis_with_gyro_noise_finds_a_yaw_loop_tuned_apart(
    vehicle: Callable[..., Vehicle], tmp_path: Path
) -> None:
    """Like PX4 (yaw torque from rotor drag: its yaw loop is slower), the bridge's yaw rate loop is set apart
    (SIM_YAW_RATE_P 12 against SIM_RATE_P 30), with 0.5°/s gyro noise: each axis' τ is the one scipy gives
    for that axis' PI loop, and the file flies them per axis."""
    v = vehicle("--flavour", "px4")
    set_bridge_param(v, "SIM_RATE_P", 30.0)
    set_bridge_param(v, "SIM_YAW_RATE_P", 12.0)
    set_bridge_param(v, "SIM_NOISE_RATE", 0.5)
    out = tmp_path / "axes.toml"
    identify(v, out, "--axes", "roll,yaw", "--amplitude", "5", *NO_STILL_CHECK)
    raw = tomllib.loads(out.read_text())
    for axis, p in (("roll", 30.0), ("yaw", 12.0)):
        fit = raw["identification"][axis]
        assert fit["tau_s"] == pytest.approx(pi_loop_time_constant(p, SIM_RATE_I), rel=0.15), (axis, fit)
        assert fit["vaf_check"] >= 0.9, (axis, fit)
    tau = load_param_set(out).inner_loop.tau_s
    assert tau[2] > 1.8 * tau[0]  # the yaw loop is flown as the slower loop it is
    assert tau[1] == load_param_set("rates").inner_loop.tau_s[1]  # pitch not identified: the base design's


@pytest.mark.long
@pytest.mark.paired
def test_an_observer_the_fit_cannot_see_oscillate_is_slowed_in_flight(
    vehicle: Callable[..., Vehicle], tmp_path: Path
) -> None:
    """ArduCopter's case on the bridge: a fast rate loop (SIM_RATE_P 120) with a 20 Hz gyro low-pass the fit did
    not see — switched on while the design is computed, as on a vehicle whose filter differs from the one it was
    identified with (with the filter on during the doublets the fit's delay varied 18–38 ms run to run, and with it
    the design and whether yaw's observer oscillates). The margin checks keep yaw's NDO at 10× its loop; flown in
    still air it holds yaw many times worse than without it. identify slows it (×0.6 a try) until it is not worse,
    and writes that; the tries are in the file, the first one worse."""
    v = vehicle("--flavour", "px4")
    for name, value in (("SIM_RATE_P", 120.0), ("SIM_RATE_I", 60.0)):
        set_bridge_param(v, name, value)
    out = tmp_path / "lpf.toml"
    ident = Service(["--connect", v.url, "--engage", "--arm", "--takeoff", "2", "--configure", "--out", str(out),
                     "--amplitude", "10"], command="identify")
    try:
        ident.wait_for(r"handing back: computing the design", 90)
        set_bridge_param(v, "SIM_GYRO_LPF_HZ", 20.0)
        assert ident.wait(300) == 0, ident.output  # three designs flown on 12-24 (~90 s alone, two tests at once)
    finally:
        ident.kill()
    raw = tomllib.loads(out.read_text())
    tries = raw["identification"]["still_air"]
    assert len(tries) >= 2, ident.output
    first, last = tries[0], tries[-1]
    assert "yaw observer worse than none" in first["verdict"], first
    assert first["yaw_rms_deg"] > 5 * first["yaw_rms_no_ndo_deg"]  # not noise: an oscillation (12-24: 0.084 / 0.001)
    assert last["verdict"] == "kept" and last["yaw_rms_deg"] < 1.5 * last["yaw_rms_no_ndo_deg"] + 0.005, last
    written = raw["design"]["yaw"]["ndo_pole_rad_s"]
    assert written == last["yaw_ndo_pole_rad_s"] and written > first["yaw_ndo_pole_rad_s"]  # slower (less negative)
    assert raw["identification"]["design"]["yaw"]["ndo_pole_rad_s"] == written  # the record says what was written
    load_param_set(out)


@pytest.mark.long
@pytest.mark.paired
def test_identify_killed_outright_leaves_no_worker_behind(vehicle: Callable[..., Vehicle], tmp_path: Path) -> None:
    """SIGKILL (the OOM killer, a harness's timeout) runs no clean-up: the process computing the design must end
    on its own (offboard/worker_pool.py). Killed while it flies the still-air check, the pool in use."""
    v = vehicle("--flavour", "px4")
    ident = Service(["--connect", v.url, "--engage", "--arm", "--takeoff", "2", "--configure", "--out",
                     str(tmp_path / "x.toml"), "--axes", "roll", "--still-check", "20"], command="identify")
    try:
        ident.wait_for(r"flying the design in still air", 90)
        workers = children_of(ident.proc.pid)
        assert workers, ident.output
        ident.proc.send_signal(posix_signal.SIGKILL)  # identify alone, not its process group
        ident.proc.wait(10)
        deadline = time.monotonic() + 5.0
        while (left := [w for w in workers if process_alive(w)]) and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        ident.kill()
    assert not left, f"{left} outlived identify"
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.long
@pytest.mark.paired
def test_identify_the_attitude_loop_second_order(vehicle: Callable[..., Vehicle], tmp_path: Path) -> None:
    v = vehicle("--flavour", "px4")
    out = tmp_path / "att.toml"
    identify(v, out, "--output", "attitude", "--axes", "pitch", *NO_STILL_CHECK)
    fit = tomllib.loads(out.read_text())["identification"]["pitch"]
    # the bridge: P attitude loop (SIM_ATT_P 6) over the PI rate loop; as second order roughly
    # omega_n² = K_a/tau, 2 zeta omega_n = 1/tau with tau = 0.05 s: 11 rad/s, 0.91
    assert 8.0 < fit["omega_n_rad_s"] < 14.0 and 0.6 < fit["zeta"] < 1.3, fit
    assert fit["vaf_check"] >= 0.95


@pytest.mark.long
@pytest.mark.paired
def test_a_poor_fit_is_refused_and_nothing_is_written(vehicle: Callable[..., Vehicle], tmp_path: Path) -> None:
    v = vehicle("--flavour", "px4")
    set_bridge_param(v, "SIM_NOISE_RATE", 40.0)  # a gyro drowning the response (deg/s, 1 sigma)
    out = tmp_path / "noisy.toml"
    output = identify(v, out, "--axes", "yaw", "--amplitude", "4", "--max-rate-deg-s", "2000", code=11)
    assert "fit too poor on yaw" in output and "nothing written" in output
    assert not out.exists()


@pytest.mark.long
@pytest.mark.paired
def test_a_100_ms_latency_is_identified_and_flown_with_the_predictor_and_not_without(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    """SIM_DELAY_S holds every attitude report back 100 ms (estimator + link latency): 10 samples at 100 Hz,
    beyond the rates design's 7-sample margin. Identified, the delay goes into the file and the poles are chosen
    for it; flown with it the vehicle holds a 5° reference; the shipped design on the same loop, told there is no
    delay, leaves its envelope and is handed back."""
    v = vehicle("--flavour", "px4")
    set_bridge_param(v, "SIM_DELAY_S", 0.1)
    out = tmp_path / "late.toml"
    identify(v, out, "--axes", "roll", "--amplitude", "5", *NO_STILL_CHECK)
    raw = tomllib.loads(out.read_text())
    assert "still_air" not in raw["identification"]  # skipped: nothing flown, nothing recorded
    assert raw["identification"]["roll"]["delay_s"] == pytest.approx(0.1, abs=0.012)
    assert raw["inner_loop"]["delay_s"] == pytest.approx(0.1, abs=0.012)
    assert raw["identification"]["design"]["roll_pitch"]["checked_delay_samples"] >= 12  # 10 and 50 % more
    blind = tmp_path / "blind.toml"  # the shipped design on the identified loop, told there is no delay
    raw["inner_loop"]["delay_s"] = 0.0
    raw["design"] = tomllib.loads(resolve_param_path("rates").read_text())["design"]
    blind.write_text(tomli_w.dumps(raw))
    assert load_param_set(blind).inner_loop.delay_s == 0.0
    results = {}
    for name, params in (("predictor", out), ("blind", blind)):
        v.wait_mode("LOITER", 8)
        s = service("--connect", v.url, "--params", str(params), "--configure", "--ref-deg", "5", "0", "0",
                    "--max-tilt-deg", "30")
        s.wait_for(r"design flown", 10)
        assert v.command(176, 1, 6, 0) == 0  # the pilot: OFFBOARD
        s.wait_for(r"in control", 5)
        time.sleep(4.0)
        v.drain()
        roll = [math.degrees(m.roll) for m in v.attitudes(1.5) if m.get_type() == "ATTITUDE"]
        results[name] = (roll, "handing back" in s.output)
        assert s.stop(posix_signal.SIGINT)[0] == 0, s.output
    roll, handed_back = results["predictor"]
    assert not handed_back and roll and max(abs(r - 5.0) for r in roll) < 1.0, roll
    assert results["blind"][1] or max(abs(r - 5.0) for r in results["blind"][0]) > 3.0, results["blind"]


@pytest.mark.long
@pytest.mark.paired
def test_identify_json_prints_the_fits_and_the_choice_alone_on_stdout(
    vehicle: Callable[..., Vehicle], tmp_path: Path
) -> None:
    """`--json`: stdout is one JSON document (the fits, the design chosen per axis group and why); everything
    the service says goes to stderr; the file is written as without it."""
    import json
    import subprocess
    import sys

    v = vehicle("--flavour", "px4")
    out = tmp_path / "j.toml"
    res = subprocess.run([sys.executable, "-m", "offboard.cli", "identify", "--connect", v.url, "--engage", "--arm",
                          "--takeoff", "2", "--configure", "--out", str(out), "--axes", "roll", "--amplitude", "5",
                          "--json"], capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)  # alone on stdout: nothing else parses with it
    assert data["file"] == str(out) and data["identification"]["roll"]["tau_s"] > 0
    choice = data["identification"]["design"]["roll_pitch"]
    assert choice["closed_loop_poles_rad_s"] == data["design"]["closed_loop_poles_rad_s"]
    assert "handed back" in res.stderr and "identifying roll" in res.stderr
    assert data["identification"]["still_air"][0]["verdict"] == "kept"  # the check's flight is in it too
    assert tomllib.loads(out.read_text())["design"] == data["design"]

"""The NDO's estimate against the disturbance a real SITL injected (benchmarks/bench_disturbance.py's flights,
recorded with our --tlog): ArduCopter SITL's SIM_TWIST_X/_Y/_Z = 3, 3, 1 rad/s², an angular acceleration put
straight onto the body while `offboard run` (preset rates_ardupilot) held level.

Three things, each from the recording alone:
* the identified loop's residual (independent of the observer: ω̇ − (K·u(t − d) − ω)/τ from the recorded rates
  and setpoints, with the τ, K, d the preset records) is the injected twist in the first 0.2 s — the model the
  observer runs on is the vehicle's, and the twist is what the SITL says it is;
* our observer's estimate (d̂, the service's DHAT_R/_P telemetry at 10 Hz) reaches most of the injected twist
  within 0.3 s, with its sign;
* then falls back within a second although the twist stays on: ArduCopter takes the torque over (its loop is
  the observer's plant; with its rate PID's I at 1e-5 as fast, so it is the attitude target its rate mode
  integrates, docs/disturbance.md 2026-12-25), which is why the NDO's share of the rejection is the onset
  (docs/disturbance.md).
What this holds is the flight (the estimate as flown, and the preset's identified loop as the model of that
vehicle): a change to the shipped preset's record that no longer explains the vehicle fails it; the code flown
today is held by the sitl group and the benchmark, which regenerate flights like this one.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tests.replay.recorded import OURS, frames

PRESET = Path(__file__).resolve().parents[2] / "params" / "rates_ardupilot.toml"
PX4_PRESET = PRESET.with_name("rates_px4.toml")
TWIST = {"roll": ("SIM_TWIST_X", 0), "pitch": ("SIM_TWIST_Y", 1), "yaw": ("SIM_TWIST_Z", 2)}


Recording = tuple[dict[str, float], float, np.ndarray, np.ndarray, np.ndarray, list[tuple[float, str, float]],
                  np.ndarray]


def read(name: str, prefix: str = "SIM_TWIST_", on: str | None = None) -> Recording:
    """(the disturbance's parameters as the autopilot echoed them, each first non-zero value; onset on the
    autopilot's clock s: the first of them, or the parameter ``on`` becoming non-zero; t s, rates rad/s, our rate
    setpoints, our d̂ telemetry as (s since onset, name, rad/s²), roll and pitch rad)."""
    injected: dict[str, float] = {}
    onset = None
    angles: dict[int, tuple[float, float]] = {}
    att: dict[int, tuple[float, float, float, float]] = {}
    sp: dict[int, tuple[float, float, float]] = {}
    dhat: list[tuple[float, str, float]] = []
    for m in frames(name):
        kind, comp = m.get_type(), m.get_srcComponent()
        if kind == "ATTITUDE" and comp == 1:
            att[int(m.time_boot_ms)] = (m.rollspeed, m.pitchspeed, m.yawspeed, m._timestamp)
            angles[int(m.time_boot_ms)] = (m.roll, m.pitch)
        elif kind == "SET_ATTITUDE_TARGET" and comp == OURS and m.type_mask & 128:
            sp.setdefault(int(m.time_boot_ms), (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate))
        elif kind == "PARAM_VALUE" and comp == 1 and m.param_id.startswith(prefix) and m.param_id not in injected:
            if m.param_value != 0 and m.param_id != "SIM_TWIST_TIME":
                injected[m.param_id] = float(m.param_value)
                if on is None or m.param_id == on:
                    onset = m._timestamp if onset is None else onset
        elif kind == "NAMED_VALUE_FLOAT" and comp == OURS and m.name.startswith("DHAT_"):
            dhat.append((m._timestamp, m.name, float(m.value)))
    assert onset is not None, f"the recording holds no {prefix}* disturbance"
    ts = sorted(t for t in att if t in sp)
    t = np.array(ts) / 1000.0
    rates = np.array([att[k][:3] for k in ts])
    cmds = np.array([sp[k] for k in ts])
    wall = np.array([att[k][3] for k in ts])
    return (injected, float(t[np.searchsorted(wall, onset)]), t, rates, cmds, [(w - onset, n, v) for w, n, v in dhat],
            np.array([angles[k] for k in ts]))


def test_the_twist_is_the_loops_residual_and_the_observer_estimates_its_onset() -> None:
    injected, onset, t, rates, cmds, dhat, _ = read("ap_twist_ours")
    assert injected == {"SIM_TWIST_X": 3.0, "SIM_TWIST_Y": 3.0, "SIM_TWIST_Z": 1.0}
    for axis, (param, i) in TWIST.items():
        residual = _residual(t, rates, cmds, axis, i)
        before = residual[(t >= onset - 3.0) & (t < onset)].mean()
        first = residual[(t >= onset) & (t < onset + 0.2)].mean()
        assert abs(before) < 0.1, (axis, before)  # still air: the model explains the loop
        assert first == pytest.approx(injected[param], rel=0.25), (axis, first)
    for axis in ("roll", "pitch"):
        param = TWIST[axis][0]
        series = [(s, v) for s, name, v in dhat if name == "DHAT_" + axis[0].upper()]
        before = [v for s, v in series if -3.0 <= s < 0.0]
        onset_peak = max(v for s, v in series if 0.0 <= s < 0.3)
        later = [v for s, v in series if 1.0 <= s < 3.0]
        assert max(abs(v) for v in before) < 0.5  # the estimate's noise in still air
        assert 0.6 * injected[param] <= onset_peak <= 1.3 * injected[param], (axis, onset_peak)
        assert abs(float(np.mean(later))) < 0.2 * injected[param], (axis, later)  # the autopilot took it over


def _residual(t: np.ndarray, rates: np.ndarray, cmds: np.ndarray, axis: str, i: int,
              preset: Path = PRESET) -> np.ndarray:
    """ω̇ − (K·u(t − d) − ω)/τ on one axis, with the τ, K, d the preset records (what the observer's model misses);
    the recording at 100 Hz."""
    ident = tomllib.loads(preset.read_text())["identification"][axis]
    n = round(ident["delay_s"] / 0.01)
    u = np.concatenate([np.zeros(n), cmds[:-n, i]]) if n else cmds[:, i]
    return np.asarray(np.gradient(rates[:, i], t) - (ident["gain"] * u - rates[:, i]) / ident["tau_s"])


def test_the_weak_motor_is_the_loops_residual_and_the_swing_back_is_the_observers_lag() -> None:
    """ArduCopter SITL's SIM_ENGINE_MUL 0.85 on motor 1 (SIM_ENGINE_FAIL 1), recorded 2026-12-22 04:03 UTC
    (`ap_motor_ours`: the benchmark's weak-motor flight of ours, preset rates_ardupilot as shipped). What
    docs/disturbance.md says of it, from the recording: the weak motor is a roll torque the identified loop does
    not explain (≥ 20 rad/s² for 0.2 s), which ArduCopter's own integrators take over within ~1 s (its rate mode
    integrates into an attitude target); our d̂ meets it at its onset and then lags it, and that lag is the swing
    back — roll +1.2–1.5° at ~0.09 s, then below −0.9° by 0.2–0.5 s, the two lobes most of the hold's squared tilt."""
    injected, onset, t, rates, cmds, dhat, ang = read("ap_motor_ours", prefix="SIM_ENGINE_", on="SIM_ENGINE_FAIL")
    assert injected == {"SIM_ENGINE_MUL": pytest.approx(0.85), "SIM_ENGINE_FAIL": 1.0}
    res = _residual(t, rates, cmds, "roll", 0)

    def mean(x: np.ndarray, a: float, b: float) -> float:
        return float(x[(t >= onset + a) & (t < onset + b)].mean())

    onset_torque = mean(res, 0.0, 0.2)
    assert abs(mean(res, -3.0, 0.0)) < 0.1  # still air: the model explains the loop
    assert onset_torque > 20.0, onset_torque
    assert abs(mean(res, 1.0, 3.0)) < 0.2 * onset_torque  # the autopilot has taken the torque over
    roll = [(s, v) for s, name, v in dhat if name == "DHAT_R"]
    assert max(abs(v) for s, v in roll if -3.0 <= s < 0.0) < 0.5
    assert 0.7 * onset_torque <= max(v for s, v in roll if 0.0 <= s < 0.3) <= 1.3 * onset_torque
    lagging = [v for s, v in roll if 0.25 <= s < 0.35]
    assert lagging and min(lagging) > 1.5 * mean(res, 0.2, 0.5)  # d̂ still holds what the autopilot has taken
    deg = np.degrees(ang)
    tilt2 = deg[:, 0] ** 2 + deg[:, 1] ** 2
    hold = (t >= onset - 1.0) & (t < onset + 19.0)
    first, back = (t >= onset) & (t < onset + 0.2), (t >= onset + 0.2) & (t < onset + 0.6)
    assert 1.2 <= deg[first, 0].max() <= 1.5 and 0.05 <= t[first][np.argmax(deg[first, 0])] - onset <= 0.15
    assert deg[back, 0].min() <= -0.9
    share_first = tilt2[(t >= onset + 0.05) & (t < onset + 0.2)].sum() / tilt2[hold].sum()
    share_back = tilt2[back].sum() / tilt2[hold].sum()
    assert share_first >= 0.3 and share_back >= 0.45 and share_first + share_back >= 0.85, (share_first, share_back)


@pytest.mark.parametrize(("name", "rate_integrator"), [("px4_motor_ours", True), ("px4_motor_ours_rate_i0", False)])
def test_px4s_rate_integrator_takes_the_weak_motor_over_and_without_one_the_observer_holds_it(
    name: str, rate_integrator: bool
) -> None:
    """PX4 SIH's ``CA_ROTOR0_CT`` × 1.25 (the allocation gives rotor 0 80 % of the thrust it needs: a steady roll
    and pitch torque), flown by ours (preset rates_px4 as shipped, 100 Hz) with PX4 at its defaults
    (``px4_motor_ours``, 2026-12-25 04:49 UTC; MC_ROLLRATE_I / MC_PITCHRATE_I 0.2) and with PX4 started with its
    rate integrators at 0 (``px4_motor_ours_rate_i0``, 06:03 UTC): the paper's plant, with no integrator below the
    observer. With PX4's integrator the torque the identified loop does not explain is gone within seconds, and
    our d̂ with it: the observer's share is the onset, which is why its ratio to no NDO is 1.15× there. Without
    it the torque stays, d̂ holds it to a few per cent — the observer is the integrator, the law flies a standing
    rate setpoint (PX4's rate loop is P alone) — and the vehicle's tilt over the hold is the same as with PX4's
    integrator: the NDO does what that integrator did, no better (docs/disturbance.md)."""
    injected, onset, t, rates, cmds, dhat, ang = read(name, prefix="CA_ROTOR0_CT")
    assert injected == {"CA_ROTOR0_CT": pytest.approx(8.125)}

    def mean(x: np.ndarray, a: float, b: float) -> float:
        return float(x[(t >= onset + a) & (t < onset + b)].mean())

    for axis, i, sign in (("roll", 0, 1.0), ("pitch", 1, -1.0)):  # rotor 0, front right: roll right, pitch down
        res = _residual(t, rates, cmds, axis, i, PX4_PRESET)
        onset_torque, late = sign * mean(res, 0.0, 0.2), sign * mean(res, 5.0, 18.0)
        assert abs(mean(res, -3.0, 0.0)) < 0.1, axis  # still air: the model explains the loop
        assert 3.0 < onset_torque < 7.0, (axis, onset_torque)
        series = np.array([(s, v) for s, n, v in dhat if n == "DHAT_" + axis[0].upper()])
        d_late = sign * float(series[(series[:, 0] >= 5.0) & (series[:, 0] < 18.0), 1].mean())
        assert (sign * series[(series[:, 0] >= 0.0) & (series[:, 0] < 0.5), 1]).max() > 0.5 * onset_torque
        command = math.degrees(sign * mean(cmds[:, i], 5.0, 18.0))
        if rate_integrator:
            assert abs(late) < 0.05 * onset_torque and abs(d_late) < 0.05 * onset_torque, (axis, late, d_late)
            assert abs(command) < 0.2, (axis, command)
        else:
            assert late > 0.9 * onset_torque, (axis, late, onset_torque)
            assert d_late == pytest.approx(late, rel=0.05), axis
            assert command < -10.0, (axis, command)  # a standing rate error against the torque
    deg = np.degrees(ang[(t >= onset) & (t < onset + 20.0)])
    tilt_rms = float(np.sqrt(np.mean(deg[:, 0] ** 2 + deg[:, 1] ** 2)))
    assert 0.08 < tilt_rms < 0.12, tilt_rms  # 0.095° and 0.098° in the benchmark's tables

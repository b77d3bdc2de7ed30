"""Measurement noise and latency in the offline experiment: seeded, reproducible, seen by the controller
only (the trace is the true attitude), and the command line takes them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from offboard.control.params import load_param_set
from offboard.errors import OffboardError
from offboard.experiments.runner import run_variant
from offboard.experiments.scenario import Scenario


def scenario(**kw: float) -> Scenario:
    pset = load_param_set("flyable")
    return Scenario.from_param_set(pset).with_overrides(ts_s=0.01, duration_s=10.0, **kw)


def peak_roll_deg(**kw: float) -> float:
    tr = run_variant(load_param_set("flyable"), scenario(**kw), "ndo")
    t = tr.t_s
    return float(np.abs(np.degrees(tr.euler_rad[(t >= 8.0), 0])).max())


def test_noise_is_seeded_and_changes_what_the_controller_does() -> None:
    clean = peak_roll_deg()
    a = peak_roll_deg(noise_att_deg=0.1, noise_rate_deg_s=2.0, noise_seed=3)
    b = peak_roll_deg(noise_att_deg=0.1, noise_rate_deg_s=2.0, noise_seed=3)
    c = peak_roll_deg(noise_att_deg=0.1, noise_rate_deg_s=2.0, noise_seed=4)
    assert a == b
    assert a not in (c, clean)


def test_the_trace_is_the_true_attitude_not_the_noisy_measurement() -> None:
    tr = run_variant(load_param_set("flyable"), scenario(noise_att_deg=1.0), "no_ndo")
    steps = np.diff(np.degrees(tr.euler_rad[:, 0]))
    assert np.std(steps[200:]) < 0.05  # 1° of white measurement noise would make this ≈ 1.4°


def test_latency_in_whole_samples_is_applied() -> None:
    assert peak_roll_deg(sensor_delay_s=0.03) != peak_roll_deg()


@pytest.mark.parametrize("bad", [{"noise_att_deg": -1.0}, {"sensor_delay_s": 2.0}, {"noise_rate_deg_s": float("nan")}])
def test_bad_levels_are_refused(bad: dict[str, float]) -> None:
    with pytest.raises(OffboardError):
        scenario(**bad)


def test_simulate_takes_noise_from_the_command_line() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "simulate", "--params", "flyable", "--ts", "0.01", "--duration", "3",
         "--variants", "ndo", "--no-plots", "--json", "--noise-att-deg", "0.1", "--noise-rate-deg-s", "2",
         "--delay-ms", "20", "--noise-seed", "5"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert out.returncode == 0, out.stderr
    sensor = json.loads(out.stdout)["interpretation"]["scenario"]["sensor"]
    assert sensor == {"noise_att_deg": 0.1, "noise_rate_deg_s": 2.0, "delay_s": 0.02, "seed": 5}


LONG_OFFLINE = [pytest.mark.long, pytest.mark.offline]


@pytest.mark.parametrize(("preset", "output"), [pytest.param("rates_250hz", "rates", marks=LONG_OFFLINE),
                                               ("rates_50hz", "rates"),
                                               pytest.param("attitude_250hz", "attitude", marks=LONG_OFFLINE)])
def test_the_link_presets_observer_is_never_worse_than_none_with_realistic_noise(preset: str, output: str) -> None:
    """0.1° attitude and 2°/s gyro noise (1 sigma), the paper's schedule as 10 N on the channels, in loopback
    through the bundled autopilot's loop at the preset's own rate (with the preset's attitude filter, D14)."""
    out = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "loopback", "--params", preset, "--output", output, "--no-plots",
         "--json", "--variants", "ndo,no_ndo", "--disturbance-scale", "1", "--noise-att-deg", "0.1",
         "--noise-rate-deg-s", "2"],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert out.returncode == 0, out.stderr
    v = json.loads(out.stdout)["variants"]
    for axis in ("roll", "pitch", "yaw"):
        for metric in ("peak_8_20_deg", "rms_8_20_deg"):
            assert v["ndo"][axis][metric] < v["no_ndo"][axis][metric], (axis, metric, v["ndo"][axis], v["no_ndo"][axis])


def _ndo_and_none(ts: float, attitude_filter_s: float) -> dict[str, dict[str, dict[str, float]]]:
    from dataclasses import replace

    from offboard.experiments.experiment import run_experiment

    pset = replace(load_param_set("flyable"), attitude_filter_s=attitude_filter_s)
    sc = Scenario.from_param_set(pset).with_overrides(ts_s=ts, noise_att_deg=0.1, noise_rate_deg_s=2.0)
    return run_experiment(pset, sc, ("ndo", "no_ndo")).metrics()


def test_in_actuator_mode_the_paper_observer_is_worse_than_none_with_noise_unless_the_attitude_is_filtered() -> None:
    """D14, the decision this test holds: the flyable torque-level design at 100 Hz with an EKF's 0.1° and a
    filtered gyro's 2°/s. Unfiltered, the NDO turns angle noise into "disturbance" and saturates the
    actuator (measured 17.0° peak roll against 5.5° without NDO); with the 0.5 s complementary filter it
    beats no NDO on every axis, peak and RMS."""
    raw = _ndo_and_none(0.01, 0.0)
    assert raw["ndo"]["roll"]["peak_8_20_deg"] > 2 * raw["no_ndo"]["roll"]["peak_8_20_deg"]
    for ts in (0.01, 0.004):
        m = _ndo_and_none(ts, 0.5)
        for axis in ("roll", "pitch", "yaw"):
            for metric in ("peak_8_20_deg", "rms_8_20_deg"):
                assert m["ndo"][axis][metric] < m["no_ndo"][axis][metric], (ts, axis, metric)

"""`sim-bridge --calibrated` against the real SITLs' recordings: `offboard identify` on the calibrated bridge finds
the loops identify found on real PX4 SIH and ArduCopter SITL (tests/data/sitl/{px4,ap}_identify), per axis.

Two checks per axis, both through the interface a user has (`offboard identify --tlog` on the bridge):
* the real loop explains the bridge: the first-order + delay model fitted to the real recording, simulated by
  scipy on the setpoints the bridge got, against the rate the bridge reported (VAF over the doublet train);
* and the bridge's own fit is the real one's: τ within 25 %, gain within 10 %, delay within 15 ms on roll and
  pitch. Why those: two sittings of real PX4 SIH (2026-12-19 and -21) fitted roll τ 54 and 59 ms (8 %), gain
  1.085 and 1.099, delay 38 and 34 ms; the fit's delay grid is the stream's 10 ms. Yaw's parameters are not
  compared: its first-order fit is ill-conditioned (the same two PX4 sittings: τ 277 and 415 ms, delay 150 and
  106 ms, each with check VAF 0.93), so yaw is held by the VAF alone.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from offboard.control.identify import MAX_DELAY_S
from tests.conftest import Bridge, free_port
from tests.replay.recorded import doublet_trains, refit_identification

RECORDING = {"px4": "px4_identify", "ardupilot": "ap_identify"}
MIN_VAF = {"roll": 0.95, "pitch": 0.95, "yaw": 0.85}  # the real fits' own check VAF: 0.987-0.989, yaw 0.93


def simulate(tau_s: float, gain: float, delay_s: float, t_s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """K e^{-sd}/(τs + 1) driven by ``u`` held between samples (scipy, on a 0.5 ms grid), read at ``t_s``."""
    grid = np.arange(t_s[0], t_s[-1] + 1e-9, 0.0005)
    held = u[np.clip(np.searchsorted(t_s, grid - delay_s, side="right") - 1, 0, None)]
    held[grid - delay_s < t_s[0]] = 0.0
    _, y, _ = signal.lsim(signal.lti([gain], [tau_s, 1.0]), held, grid - grid[0])
    return np.interp(t_s, grid, y)


def vaf(y: np.ndarray, y_hat: np.ndarray) -> float:
    return float(1.0 - np.var(y - y_hat) / np.var(y))


@pytest.mark.long  # ~45 s each: take-off and three doublet trains in real time
@pytest.mark.paired
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_identify_on_the_calibrated_bridge_finds_the_real_sitls_loops(
        flavour: str, start_bridge: Callable[..., Bridge], tmp_path: Path) -> None:
    port = free_port()
    start_bridge("--flavour", flavour, "--calibrated", connect_urls=[f"udpout:127.0.0.1:{port}"])
    out, tlog = tmp_path / "identified.toml", tmp_path / "identify.tlog"
    res = subprocess.run([sys.executable, "-m", "offboard.cli", "identify", "--connect", f"udpin:127.0.0.1:{port}",
                          "--engage", "--arm", "--takeoff", "2", "--configure", "--out", str(out), "--tlog", str(tlog),
                          "--still-check", "0"],  # the fit is the subject here
                         capture_output=True, text=True, timeout=150, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
    bridge_fit = tomllib.loads(out.read_text())["identification"]
    real = {a: f for a, (f, _) in refit_identification(RECORDING[flavour], max_delay_s=MAX_DELAY_S).items()}
    rows = []
    for axis, (_, seg) in doublet_trains(tlog).items():
        t = np.array([r[0] for r in seg]) / 1000.0
        u, y = np.array([r[1] for r in seg]), np.array([r[2] for r in seg])
        r = real[axis]
        q = vaf(y, simulate(r.tau_s, r.gain, r.delay_s, t, u))
        b = bridge_fit[axis]
        rows.append(f"{axis}: real tau {r.tau_s * 1000:.0f} ms K {r.gain:.2f} d {r.delay_s * 1000:.0f} ms | bridge "
                    f"tau {b['tau_s'] * 1000:.0f} ms K {b['gain']:.2f} d {b['delay_s'] * 1000:.0f} ms | VAF {q:.3f}")
        assert q >= MIN_VAF[axis], "\n".join(rows)
        if axis != "yaw":
            assert b["tau_s"] == pytest.approx(r.tau_s, rel=0.25), "\n".join(rows)
            assert b["gain"] == pytest.approx(r.gain, rel=0.10), "\n".join(rows)
            assert abs(b["delay_s"] - r.delay_s) <= 0.015, "\n".join(rows)
    print("\n".join(rows))
    assert math.isfinite(bridge_fit["attitude_rate_hz"])

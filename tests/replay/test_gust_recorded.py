"""The paper's time-varying disturbance on a real autopilot, from the recording alone (`ap_gust_250hz_ours`,
tests/data/sitl/README.md): `benchmarks/bench_disturbance.py`'s gust flight of ours on ArduCopter SITL at 250 Hz
(preset `rates_ardupilot_250hz` as shipped) — eq. (30) from Sec. VI's 8th second, less its value there, streamed
by a ground station as SIM_TWIST_X/_Y at 0.1 rad/s² per N·m, which the autopilot echoed as PARAM_VALUEs.

What docs/disturbance.md says of it:
* what our observer estimates (d̂, the DHAT_R/_P telemetry) is not the injected twist itself (correlation < 0.3):
  ArduCopter's own integrators (its rate PID's I, the attitude target its rate mode integrates) absorb the slow
  part before our loop sees it;
* it is the injected twist through a second-order high-pass, s²/(s² + 2ζω·s + ω²) with ζ = 0.7 and ω 1–3 rad/s
  (correlation ≥ 0.95 at the best ω on a grid, with 60–110 % of its amplitude): the part of the paper's
  disturbance left for an outer loop on this autopilot, and what the ≥ 3× of the NDO is measured on.
The injected values are the autopilot's own echoes, the high-pass is scipy's; nothing here runs our code.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from tests.replay.recorded import OURS, frames

GRID_S = 0.01
OMEGAS = np.arange(0.5, 4.01, 0.25)


def _series(name: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(injected SIM_TWIST_X/_Y echoes, our DHAT_R/_P), each as rows (Unix s, value)."""
    twist: dict[str, list[tuple[float, float]]] = {"SIM_TWIST_X": [], "SIM_TWIST_Y": []}
    dhat: dict[str, list[tuple[float, float]]] = {"DHAT_R": [], "DHAT_P": []}
    for m in frames(name):
        kind = m.get_type()
        if kind == "PARAM_VALUE" and m.get_srcComponent() == 1 and m.param_id in twist:
            twist[m.param_id].append((m._timestamp, float(m.param_value)))
        elif kind == "NAMED_VALUE_FLOAT" and m.get_srcComponent() == OURS and m.name in dhat:
            dhat[m.name].append((m._timestamp, float(m.value)))
    return ({k: np.array(v) for k, v in twist.items()}, {k: np.array(v) for k, v in dhat.items()})


def _high_pass(x: np.ndarray, omega: float) -> np.ndarray:
    b, a = signal.bilinear([1.0, 0.0, 0.0], [1.0, 2.0 * 0.7 * omega, omega**2], 1.0 / GRID_S)
    return np.asarray(signal.lfilter(b, a, x))


@pytest.mark.parametrize(("param", "estimate"), [("SIM_TWIST_X", "DHAT_R"), ("SIM_TWIST_Y", "DHAT_P")])
def test_the_observer_estimates_the_paper_disturbance_as_arducopters_loop_passes_it_on(param: str,
                                                                                        estimate: str) -> None:
    twist, dhat = _series("ap_gust_250hz_ours")
    x, y = twist[param], dhat[estimate]
    assert len(x) > 400, len(x)  # 25 Hz for 20 s
    assert x[:, 1].min() < -2.5 and x[:, 1].max() > 0.8  # eq. (30) there: -3.3 to +1.1 rad/s²
    start, end = x[0, 0], x[-1, 0]
    grid = np.arange(start - 2.0, end, GRID_S)
    injected = np.interp(grid, x[:, 0], x[:, 1], left=0.0, right=0.0)  # zero before: the benchmark set it so
    seen = np.interp(grid, y[:, 0], y[:, 1])
    window = (grid > start + 1.0) & (grid < end)
    assert abs(np.corrcoef(injected[window], seen[window])[0, 1]) < 0.3
    fits = [(np.corrcoef(_high_pass(injected, w)[window], seen[window])[0, 1], w) for w in OMEGAS]
    corr, omega = max(fits)
    assert corr >= 0.95, fits
    assert 1.0 <= omega <= 3.0, omega
    gain = np.polyfit(_high_pass(injected, omega)[window], seen[window], 1)[0]
    assert 0.6 <= gain <= 1.1, gain


def test_on_px4_the_observer_estimates_the_injected_allocation_error_itself() -> None:
    """PX4 SIH's gust flight of ours (`px4_gust_ours`, preset `rates_px4`, 2026-12-24 22:01 UTC): eq. (30) as
    CA_ROTOR0_CT × (1 + 0.006 per N·m), the values the benchmark sent in the CSV beside it (PX4 echoed few of them).
    Rotor 0 then gets 1/(1 + 0.006·d) of the thrust the allocation meant: a roll and pitch torque of opposite
    signs on the two axes (rotor 0 sits front right). Unlike ArduCopter's, PX4's rate loop leaves the slow part:
    d̂ follows the injected error itself (|correlation| ≥ 0.6, the two axes' signs opposite), and a high-pass of it
    explains d̂ no better."""
    csv = np.loadtxt(Path(__file__).resolve().parents[1] / "data" / "sitl" / "px4_gust_ours.disturbance.csv",
                     delimiter=",", skiprows=1)
    boot_to_unix: list[tuple[float, float]] = []
    dhat: dict[str, list[tuple[float, float]]] = {"DHAT_R": [], "DHAT_P": []}
    for m in frames("px4_gust_ours"):
        if m.get_type() == "ATTITUDE":
            boot_to_unix.append((m.time_boot_ms / 1000.0, m._timestamp))
        elif m.get_type() == "NAMED_VALUE_FLOAT" and m.name in dhat:
            dhat[m.name].append((m._timestamp, float(m.value)))
    clock = np.array(boot_to_unix)
    sent_at = np.interp(csv[:, 0], clock[:, 0], clock[:, 1])  # the autopilot's clock onto the recording's
    thrust_error = 1.0 / (csv[:, 1] / csv[0, 1]) - 1.0  # rotor 0's thrust over what the allocation meant, − 1
    assert len(csv) > 400 and thrust_error.min() < -0.05 and thrust_error.max() > 0.15
    grid = np.arange(sent_at[0] - 2.0, sent_at[-1], GRID_S)
    injected = np.interp(grid, sent_at, thrust_error, left=0.0, right=0.0)
    window = (grid > sent_at[0] + 1.0) & (grid < sent_at[-1])
    corr = {}
    for name, rows in dhat.items():
        y = np.array(rows)
        seen = np.interp(grid, y[:, 0], y[:, 1])
        corr[name] = np.corrcoef(injected[window], seen[window])[0, 1]
        high_passed = np.corrcoef(_high_pass(injected, 1.0)[window], seen[window])[0, 1]
        assert abs(high_passed) < abs(corr[name]), (name, high_passed, corr[name])
    assert min(abs(c) for c in corr.values()) >= 0.6, corr
    assert corr["DHAT_R"] * corr["DHAT_P"] < 0, corr

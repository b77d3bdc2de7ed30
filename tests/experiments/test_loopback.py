"""The paper's experiment flown over MAVLink against the bundled plant, through `offboard loopback`."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import pytest

from tests.conftest import Bridge


def loopback(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "offboard.cli", "loopback", "--json", "--no-plots", *args],
        check=False, capture_output=True, text=True, timeout=timeout,
    )


def report_of(out: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)  # type: ignore[no-any-return]


def test_paper_experiment_in_loopback_matches_offline() -> None:
    """The README's main job: the paper preset, three variants, 20 s at 1 ms, PX4-like bridge."""
    rep = report_of(loopback("--compare-offline"))
    assert rep["diverged"] == {}
    for v, s in rep["loopback"]["variants"].items():
        assert s["samples"] == 20001 and s["invalid_samples"] == 0, (v, s)
    # the paper's claim, measured over the wire: NDO well below no-NDO on [8, 20] s (offline: 4.78 / 4.66)
    ratio = rep["peak_ratio_no_ndo_over_ndo"]
    assert ratio["roll"] == pytest.approx(4.78, rel=0.01) and ratio["yaw"] == pytest.approx(4.66, rel=0.01)
    # offline with the controller equally blind to Omega_r (MAVLink has no rotor speeds): what is left
    # is float32 on the wire and eq. (1) there and back — microdegrees
    assert rep["interpretation"]["scenario"]["omega_r_feedback"] is False
    diff = rep["loopback"]["max_abs_angle_diff_vs_offline_deg"]
    for v in ("ndo", "no_ndo", "full_info"):
        assert max(diff[v].values()) < 1e-4, diff
    ndo = rep["variants"]["ndo"]["roll"]
    assert ndo["reject_10pct_after_5s_s"] == pytest.approx(0.089, abs=0.002)


def test_flyable_design_at_100_hz_on_ardupilot_flavour() -> None:
    rep = report_of(loopback("--params", "flyable", "--ts", "0.01", "--flavour", "ardupilot", "--compare-offline"))
    assert rep["diverged"] == {}
    assert all(m["u_max_abs"] <= 24.0 + 1e-9 for v in rep["variants"].values() for m in v.values())
    for v, d in rep["loopback"]["max_abs_angle_diff_vs_offline_deg"].items():
        assert max(d.values()) < 1e-3, (v, d)
    assert rep["peak_ratio_no_ndo_over_ndo"]["roll"] > 10


def test_against_a_bridge_the_user_started(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--lockstep", "--flavour", "px4")
    rep = report_of(loopback("--connect", f"udpin:127.0.0.1:{b.port}", "--params", "flyable", "--ts", "0.02",
                             "--duration", "10", "--variants", "ndo"))
    assert list(rep["variants"]) == ["ndo"] and rep["diverged"] == {}
    assert rep["loopback"]["plant"].startswith("udpin:")


def test_a_real_time_bridge_is_refused_with_a_clear_error(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4")
    out = loopback("--connect", f"udpin:127.0.0.1:{b.port}", "--duration", "1")
    assert out.returncode == 2 and "lockstep" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--disturbance", "constant"], "use `offboard simulate`"),
        (["--ts", "0.05"], "0.2 ms <= ts <= 20 ms"),
        (["--variants", "ndo,bogus"], "unknown variant"),
    ],
)
def test_unsupported_scenarios_exit_2(args: list[str], message: str) -> None:
    out = loopback(*args, timeout=60)
    assert out.returncode == 2 and message in out.stderr, out.stderr


@pytest.mark.long
@pytest.mark.offline
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_rates_output_flies_through_the_autopilots_rate_loop(flavour: str) -> None:
    """The mode real autopilots take: body-rate setpoints (SET_ATTITUDE_TARGET mask 128) into the emulated
    PX4/ArduPilot rate loop, whose 24 N authority, PI action and 500 Hz rate the controller only models."""
    rep = report_of(loopback("--params", "flyable", "--ts", "0.01", "--output", "rates", "--flavour", flavour))
    assert rep["diverged"] == {}
    assert rep["loopback"]["output"] == {"mode": "rates", "tau_s": 0.05, "att_gain": None}
    ndo, no_ndo = rep["variants"]["ndo"], rep["variants"]["no_ndo"]
    for ax in ("roll", "pitch", "yaw"):
        assert ndo[ax]["u_max_abs"] <= 3.5 + 1e-9  # rad/s: the rate limit
        assert ndo[ax]["peak_8_20_deg"] < 1.0
        assert no_ndo[ax]["peak_8_20_deg"] > 10 * ndo[ax]["peak_8_20_deg"]


@pytest.mark.long
@pytest.mark.offline
def test_attitude_output_flies_through_the_autopilots_attitude_loop() -> None:
    """Quaternion setpoints (mask 7) into the emulated attitude P + rate PI loops, modelled as second order."""
    rep = report_of(loopback("--params", "flyable", "--ts", "0.01", "--output", "attitude", "--flavour", "ardupilot"))
    assert rep["diverged"] == {}
    assert rep["loopback"]["output"]["mode"] == "attitude"
    ndo, no_ndo = rep["variants"]["ndo"], rep["variants"]["no_ndo"]
    for ax in ("roll", "pitch", "yaw"):
        assert ndo[ax]["peak_8_20_deg"] < 1.0
        assert no_ndo[ax]["peak_8_20_deg"] > 10 * ndo[ax]["peak_8_20_deg"]
    assert max(ndo[ax]["u_max_abs"] for ax in ("roll", "pitch")) <= 0.785  # rad: the 45° tilt limit

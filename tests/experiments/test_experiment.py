"""The Sec. VI experiment through `offboard simulate`, the way a user (or a checking script) runs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from offboard.experiments.metrics import METRIC_NAMES

AXES = ("roll", "pitch", "yaw")
VARIANTS = ("ndo", "no_ndo", "full_info")


def simulate(*args: str, cwd: Path | None = None) -> tuple[int, dict[str, Any] | None, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "simulate", "--json", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        check=False,
    )
    report = json.loads(proc.stdout) if proc.returncode == 0 and proc.stdout.strip() else None
    return proc.returncode, report, proc.stderr


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("paper")
    code, report, err = simulate("--plot-dir", str(out))
    assert code == 0, err
    assert report is not None
    return report


@pytest.fixture(scope="module")
def flyable() -> dict[str, Any]:
    code, report, err = simulate("--params", "flyable", "--no-plots")
    assert code == 0, err
    assert report is not None
    return report


def test_report_has_the_stable_interface(paper: dict[str, Any]) -> None:
    assert set(paper["variants"]) == set(VARIANTS)
    for v in VARIANTS:
        assert set(paper["variants"][v]) == set(AXES)
        for ax in AXES:
            assert set(METRIC_NAMES) <= set(paper["variants"][v][ax])
    assert set(paper["peak_ratio_no_ndo_over_ndo"]) == set(AXES)
    assert paper["interpretation"]["param_set"] == "paper"
    for fig in paper["figures"]:
        assert Path(fig).stat().st_size > 10_000  # a real PNG with four rows of plots


def test_paper_constant_disturbance_is_rejected(paper: dict[str, Any]) -> None:
    """Sec. VI: the 10 N·m step at 5 s is suppressed in all three variants (integrator)."""
    for v in VARIANTS:
        for ax in AXES:
            m = paper["variants"][v][ax]
            assert abs(m["err_at_7p99_deg"]) < 1e-6
            assert abs(m["err_at_4p99_deg"]) < 1e-6  # −30° start has settled before the step
            assert m["reject_10pct_after_5s_s"] is not None and m["reject_10pct_after_5s_s"] < 3.0
            assert not m["diverged"]


def test_paper_ndo_is_well_below_no_ndo(paper: dict[str, Any]) -> None:
    """'roughly four times bigger' without NDO: measured, per axis, on [8, 20] s and [8.5, 20] s."""
    for ax in AXES:
        assert paper["peak_ratio_no_ndo_over_ndo"][ax] > 3.0
        ndo, no = paper["variants"]["ndo"][ax], paper["variants"]["no_ndo"][ax]
        assert no["peak_8p5_20_deg"] > 3.0 * ndo["peak_8p5_20_deg"]
        assert no["rms_8_20_deg"] > 3.0 * ndo["rms_8_20_deg"]


def test_how_close_ndo_comes_to_full_information_is_reported(paper: dict[str, Any]) -> None:
    for ax in AXES:
        r = paper["ratios"][ax]["peak_ratio_ndo_over_full_info"]
        assert r is not None and r > 0
    # Measured: yaw NDO ≈ full info (the NDO also absorbs the 1.25× yaw input-gain error that the
    # true disturbance does not carry); roll/pitch full info is far better than the NDO.
    assert paper["ratios"]["yaw"]["peak_ratio_ndo_over_full_info"] < 2.0
    assert paper["ratios"]["roll"]["peak_ratio_ndo_over_full_info"] > 10.0


def test_paper_demand_is_far_beyond_24_newtons(paper: dict[str, Any]) -> None:
    assert paper["variants"]["ndo"]["roll"]["u_demand_max_abs"] > 1e4
    assert paper["interpretation"]["scenario"]["saturation"] == [None, None, None]


def test_flyable_never_diverges_with_the_24_newton_limit(flyable: dict[str, Any]) -> None:
    for v in VARIANTS:
        for ax in AXES:
            m = flyable["variants"][v][ax]
            assert not m["diverged"]
            assert m["u_max_abs"] <= 24.0
    for ax in AXES:
        assert flyable["variants"]["ndo"][ax]["peak_8_20_deg"] < 1.0
        assert flyable["peak_ratio_no_ndo_over_ndo"][ax] > 5.0


def test_a_diverging_run_stops_and_says_so() -> None:
    """Paper design with 24 N and the torque disturbance: 10 N·m > 4.8 N·m of roll authority."""
    code, report, err = simulate("--saturation", "24", "--duration", "7", "--no-plots", "--variants", "ndo")
    assert code == 0
    assert report is not None
    m = report["variants"]["ndo"]["roll"]
    assert m["diverged"] is True
    assert "left ±90°" in report["diverged"]["ndo"]
    assert "diverged" in err
    assert m["peak_8_20_deg"] is None
    code, _, _ = simulate(
        "--saturation", "24", "--duration", "7", "--no-plots", "--variants", "ndo", "--fail-on-divergence"
    )
    assert code == 3


@pytest.mark.long
@pytest.mark.offline
def test_flyable_capacity_is_reported_and_sane() -> None:
    code, report, err = simulate(
        "--params", "flyable", "--no-plots", "--variants", "ndo", "--capacity", "--duration", "12"
    )
    assert code == 0, err
    assert report is not None
    cap = report["capacity"]
    assert cap["axes"]["roll"]["static_authority"] == pytest.approx(24.0)  # N on the channel
    # eq. (30) peaks at 19.3: the profile is rejected up to about 24/19.3 ≈ 1.25 of its size
    assert 1.0 <= cap["max_rejected_scale"] <= 1.5
    assert cap["min_failed_scale"] is not None and cap["min_failed_scale"] > cap["max_rejected_scale"]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--ts", "-1"], "must be a finite number > 0"),
        (["--saturation", "nan"], "must be finite"),
        (["--params", "nope"], "no parameter file"),
        (["--variants", "ndo,bogus"], "unknown variant"),
        (["--disturbance-file", "/nonexistent.csv"], "does not exist"),
    ],
)
def test_bad_options_give_a_clear_error(args: list[str], match: str) -> None:
    code, _, err = simulate(*args, "--no-plots", "--duration", "0.1")
    assert code == 2
    assert match in err
    assert "Traceback" not in err


def test_scenario_options_change_the_run(tmp_path: Path) -> None:
    csv = tmp_path / "d.csv"
    csv.write_text("t_s,roll,pitch,yaw\n0,0,0,0\n1,0.5,0,0\n")
    code, report, err = simulate(
        "--params",
        "flyable",
        "--ts",
        "0.004",
        "--disturbance-file",
        str(csv),
        "--initial-deg",
        "0",
        "0",
        "0",
        "--duration",
        "3",
        "--no-plots",
        "--variants",
        "ndo,no_ndo",
        "--knowledge",
        "0.9",
    )
    assert code == 0, err
    assert report is not None
    sc = report["interpretation"]["scenario"]
    assert sc["ts_s"] == 0.004 and sc["knowledge_factor"] == 0.9 and sc["disturbance"] == "file"
    assert report["interpretation"]["design"]["ts_s"] == 0.004
    assert report["variants"]["ndo"]["pitch"]["u_max_abs"] < 1e-4  # only the gyroscopic coupling to roll
    assert report["variants"]["ndo"]["roll"]["u_max_abs"] > 0.4  # cancelling the 0.5 N disturbance

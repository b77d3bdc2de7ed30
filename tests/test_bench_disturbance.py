"""benchmarks/bench_disturbance.py's summary over repeated rounds (flying needs a SITL: docs/disturbance.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_disturbance.py"
_spec = importlib.util.spec_from_file_location("bench_disturbance", _PATH)
assert _spec is not None and _spec.loader is not None
bench = importlib.util.module_from_spec(_spec)
sys.modules["bench_disturbance"] = bench
_spec.loader.exec_module(bench)


def _row(cond: str, law: str, n: int, tilt: float, yaw: float = 0.05, **extra: Any) -> dict[str, Any]:
    return {"condition": cond, "law": law, "repeat": n, "tilt_rms": tilt, "yaw_rms": yaw, "tripped": None} | extra


def test_each_round_rotates_the_laws_so_each_is_first_once() -> None:
    laws = ["ours", "ours-no-ndo", "p"]
    orders = [bench.rounds_order(laws, n) for n in range(3)]
    assert [o[0] for o in orders] == laws
    assert all(sorted(o) == sorted(laws) for o in orders)
    assert bench.rounds_order(laws, 3) == laws


def test_summary_gives_medians_and_ratios_within_a_round() -> None:
    rows = [
        _row("still", "ours", 0, 0.030), _row("still", "ours-no-ndo", 0, 0.020),
        _row("still", "ours-no-ndo", 1, 0.022), _row("still", "ours", 1, 0.022),
        _row("still", "ours", 2, 0.024), _row("still", "ours-no-ndo", 2, 0.021),
        _row("still", "p", 2, 0.5, error="never in control"),  # an error row is no figure
        _row("gust", "ours", 0, 0.15), _row("gust", "ours-no-ndo", 0, 0.30, tripped="diverged"),
    ]
    by = {(e["condition"], e["law"]): e for e in bench.summary(rows)}
    ours, none = by[("still", "ours")], by[("still", "ours-no-ndo")]
    assert ours["tilt_rms"] == {"median": 0.024, "min": 0.022, "max": 0.030, "n": 3}
    assert "vs_ours" not in ours
    # the ratio is taken round by round (0.020/0.030, 0.022/0.022, 0.021/0.024), not of the medians (0.021/0.024)
    assert none["vs_ours"]["median"] == pytest.approx(0.021 / 0.024)
    assert none["vs_ours"]["min"] == pytest.approx(0.020 / 0.030)
    assert none["vs_ours"]["max"] == pytest.approx(1.0)
    assert ("still", "p") not in by and ("gust", "ours-no-ndo") not in by  # errored, tripped: left out
    text = bench.summary_table(bench.summary(rows))
    assert "0.0240 [0.0220-0.0300]  n=3" in text and "0.88 [0.67-1.00]" in text


def test_the_figure_draws_the_rounds_spread(tmp_path: Path) -> None:
    rows = [_row("still", law, n, t) for n, (law, t) in enumerate([("ours", 0.02), ("ours", 0.03), ("p", 0.01)])]
    bench.figure(rows, tmp_path / "f.png", "test")
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_the_tilt_about_its_mean_leaves_out_a_steady_offset() -> None:
    """A vehicle held 0.1° off in roll (an estimator's bias, on the truth) swinging ±0.02° in pitch at 1 Hz: its
    tilt RMS carries the offset, its tilt about the mean only the swing (0.02/√2 over whole periods)."""
    t = np.arange(0.0, 10.0, 0.01)
    att = np.column_stack([t, np.full_like(t, np.radians(0.1)), np.radians(0.02) * np.sin(2 * np.pi * t),
                           np.zeros_like(t)])
    m = bench.metrics(att, 0.0)
    assert m["tilt_rms"] == pytest.approx(np.sqrt(0.1**2 + 0.02**2 / 2), rel=1e-3)
    assert m["tilt_dev_rms"] == pytest.approx(0.02 / np.sqrt(2), rel=1e-3)
    assert bench.metrics(att, 0.0, "true_")["true_tilt_dev_rms"] == m["tilt_dev_rms"]


def test_the_summary_compares_the_truth_round_by_round() -> None:
    rows = [_row("still", "ours", n, 0.02, true_tilt_rms=t, true_tilt_dev_rms=d, true_yaw_rms=0.3)
            for n, (t, d) in enumerate([(0.10, 0.04), (0.12, 0.05)])]
    rows += [_row("still", "ours-no-ndo", n, 0.02, true_tilt_rms=t, true_tilt_dev_rms=d, true_yaw_rms=0.01 * (n + 1))
             for n, (t, d) in enumerate([(0.12, 0.02), (0.12, 0.10)])]
    rows.append(_row("still", "p", 0, 0.02))  # flown without the truth: no true ratio, and no error
    by = {e["law"]: e for e in bench.summary(rows)}
    none = by["ours-no-ndo"]
    assert none["true_vs_ours"] == {"median": pytest.approx(1.1), "min": pytest.approx(1.0),
                                    "max": pytest.approx(1.2), "n": 2}
    assert none["true_dev_vs_ours"]["min"] == pytest.approx(0.5) and none["true_dev_vs_ours"]["max"] == 2.0
    assert "true_vs_ours" not in by["p"] and "true_tilt_rms" not in by["p"]
    text = bench.summary_table(bench.summary(rows))
    assert "true / ours 1.10 [1.00-1.20]" in text and "about mean / ours 1.25 [0.50-2.00]" in text
    assert "true yaw 0.0150 [0.0100-0.0200]" in text and "true yaw 0.3000 [0.3000-0.3000]" in text

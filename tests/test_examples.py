"""Every file in examples/ works through the command a user gives it (the README points at them)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

from offboard.service.reference import load_steps

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def offboard(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "offboard.cli", *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def test_every_example_is_covered_here() -> None:
    assert sorted(p.name for p in EXAMPLES.iterdir()) == ["campaign.toml", "px4_sih_rates.toml", "steps.csv"]


def test_the_steps_file_is_a_reference_run_takes() -> None:
    times, steps = load_steps(EXAMPLES / "steps.csv")  # what `offboard run --ref-file` reads
    assert times[0] == 0 and list(times) == sorted(times)
    assert max(abs(a) for s in steps for a in s) > 0.3  # the 20° yaw step, in rad


def test_the_parameter_file_designs_with_margin_and_loads_in_the_service(tmp_path: Path) -> None:
    out = offboard("design", "--params", str(EXAMPLES / "px4_sih_rates.toml"), "--output", "rates")
    assert out.returncode == 0, out.stderr
    margin = json.loads(out.stdout)["delay_margin"]
    # the nominal loop has margin on every axis' own delay
    assert all(m > n for m, n in zip(margin["per_axis"]["no_ndo"], margin["predicted_samples"], strict=True))
    f = tmp_path / "px4_sih.params"
    exported = offboard("params", "export", "--params", str(EXAMPLES / "px4_sih_rates.toml"), "--output", "rates",
                        str(f))
    assert exported.returncode == 0, exported.stderr
    tau_y = next(line.split("\t") for line in f.read_text().splitlines() if "\tTAU_Y\t" in line)
    assert abs(float(tau_y[3]) - 0.4154) < 1e-4  # QGroundControl's .params: the yaw loop's own tau


def test_the_campaign_runs_and_reports(tmp_path: Path) -> None:
    out = offboard("sweep", str(EXAMPLES / "campaign.toml"), "--out", str(tmp_path / "r"), "--workers", "2")
    assert out.returncode == 0, out.stderr
    rows = pq.read_table(tmp_path / "r" / "runs.parquet").to_pylist()
    assert len(rows) == 32
    rep = offboard("sweep", "report", str(tmp_path / "r"), "--json", "--out", str(tmp_path / "fig"))
    assert rep.returncode == 0, rep.stderr

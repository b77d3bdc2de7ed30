"""`offboard sweep`: the same rows on the process pool and on a Dask LocalCluster, a killed campaign resumed
from disk to the same result, a killed worker costing no run, and the report's stability boundary checked
against the core's own delay margin (itself checked against closed-loop poles in tests/control)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from offboard.control.margins import delay_margin
from offboard.control.model import TorqueModel
from offboard.control.params import load_param_set

NOISY = """
[campaign]
params = "flyable"
duration = {duration}
seed = 11
[grid]
ts = [0.005, 0.01]
knowledge = [0.7, 1.0]
noise_att_deg = [0.0, 0.1]
[sample]
method = "lhs"
n = {n}
[sample.ranges]
disturbance_scale = [0.2, 1.2]
"""


def sweep(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "offboard.cli", "sweep", *args],
                          capture_output=True, text=True, timeout=timeout, check=False)


def rows(out: Path) -> list[dict[str, Any]]:
    t = pq.read_table(out / "runs.parquet").drop_columns(["wall_s", "worker"])
    return t.to_pylist()  # type: ignore[no-any-return]


@pytest.mark.long  # ~13 s: starts a Dask LocalCluster (kept out of the README's 5-minute command)
@pytest.mark.offline
def test_pool_and_dask_local_cluster_give_identical_rows(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(NOISY.format(duration=3.0, n=2))
    a = sweep(str(cfg), "--out", str(tmp_path / "pool"), "--workers", "2", "--json")
    assert a.returncode == 0, a.stderr
    b = sweep(str(cfg), "--out", str(tmp_path / "dask"), "--scheduler", "local", "--json")
    assert b.returncode == 0, b.stderr
    sa, sb = json.loads(a.stdout), json.loads(b.stdout)
    assert sa["runs"] == sb["runs"] == 16 and sa["failed"] == sb["failed"] == 0
    assert sa["stable_fraction"] == sb["stable_fraction"]
    ra, rb = rows(tmp_path / "pool"), rows(tmp_path / "dask")
    assert ra == rb
    cols = set(ra[0])
    assert {"run_id", "params", "ts", "knowledge", "noise_att_deg", "disturbance_scale", "noise_seed",
            "ndo_peak_deg", "no_ndo_peak_deg", "ndo_stable", "no_ndo_growth"} <= cols
    assert len({r["noise_seed"] for r in ra}) == 16  # a seed per run
    workers = set(pq.read_table(tmp_path / "dask" / "runs.parquet").column("worker").to_pylist())
    assert len(workers) >= 1


def _start(cfg: Path, out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "offboard.cli", "sweep", str(cfg), "--out", str(out),
                             "--workers", "2", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True, check=False).stdout
    return [int(x) for x in out.split()]


def _wait_parts(out: Path, n: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(list((out / "parts").glob("part-*.parquet"))) >= n:
            return
        time.sleep(0.05)
    raise AssertionError("no chunks written")


@pytest.fixture
def reference(tmp_path: Path) -> tuple[Path, list[dict[str, Any]]]:
    cfg = tmp_path / "big.toml"
    cfg.write_text(NOISY.format(duration=4.0, n=6))  # 48 runs
    out = tmp_path / "ref"
    r = sweep(str(cfg), "--out", str(out), "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    return cfg, rows(out)


@pytest.mark.long
@pytest.mark.offline
def test_a_killed_campaign_resumes_from_disk_to_the_same_result(
    tmp_path: Path, reference: tuple[Path, list[dict[str, Any]]]
) -> None:
    cfg, expected = reference
    out = tmp_path / "killed"
    p = _start(cfg, out)
    _wait_parts(out, 1)
    kids = _children(p.pid)
    os.kill(p.pid, signal.SIGKILL)  # the campaign dies as with kill -9 (or a power cut), workers too
    for k in kids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(k, signal.SIGKILL)
    p.communicate(timeout=10)  # reaps it and closes its pipes
    assert not (out / "runs.parquet").exists()
    done_before = sum(pq.read_table(f).num_rows for f in (out / "parts").glob("part-*.parquet"))
    assert 0 < done_before < len(expected)
    r = sweep(str(cfg), "--out", str(out), "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["runs"] == len(expected) and s["computed_now"] == len(expected) - done_before
    assert rows(out) == expected


@pytest.mark.long
@pytest.mark.offline
def test_a_killed_worker_costs_no_run(tmp_path: Path, reference: tuple[Path, list[dict[str, Any]]]) -> None:
    cfg, expected = reference
    out = tmp_path / "worker"
    p = _start(cfg, out)
    _wait_parts(out, 1)
    kids = _children(p.pid)
    assert kids, "no worker processes found"
    os.kill(kids[-1], signal.SIGKILL)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr
    s = json.loads(stdout)
    assert s["pool_restarts"] >= 1 and s["runs"] == len(expected) and s["failed"] == 0
    assert rows(out) == expected


def test_the_reported_stability_boundary_is_the_cores_delay_margin(tmp_path: Path) -> None:
    """No NDO, no disturbance, exact knowledge, a 5° start: sweeping the measurement delay of the flyable
    design at 100 Hz, the report's last all-stable delay is the core's delay margin (10 samples)."""
    pset = load_param_set("flyable")
    margin = delay_margin(pset.design_at(0.01), TorqueModel(pset.vehicle, 0.01), source="none", n_max=30)
    assert margin is not None
    delays = [10.0 * n for n in range(margin - 3, margin + 4)]
    cfg = tmp_path / "delay.toml"
    cfg.write_text(f"""
[campaign]
params = "flyable"
duration = 6.0
seed = 1
variants = ["no_ndo"]
metric_from = 3.0
tolerance_deg = 1.0
[grid]
ts = [0.01]
knowledge = [1.0]
disturbance_scale = [0.0]
initial_deg = [-5.0]
delay_ms = {delays}
""")
    assert sweep(str(cfg), "--out", str(tmp_path / "d"), "--json").returncode == 0
    rep = sweep("report", str(tmp_path / "d"), "--json")
    assert rep.returncode == 0, rep.stderr
    along = json.loads(rep.stdout)["designs"]["flyable"]["no_ndo"]["along"]["delay_ms"]
    assert along["all_stable_to"] == pytest.approx(10.0 * margin)
    assert along["first_unstable_above"] == pytest.approx(10.0 * (margin + 1))
    assert (tmp_path / "d" / "map_flyable.png").stat().st_size > 10_000


@pytest.mark.parametrize(("text", "why"), [
    ("[campaign]\nparms = 'x'\n", "unknown key"),
    ("[grid]\nknowledge = 0.8\n", "non-empty list"),
    ("[grid]\nwind = [1]\n", "unknown axis"),
    ("[grid]\nts = [1.0]\n", "outside"),
    ("[sample]\nmethod = 'lhs'\nn = 4\n", "ranges"),
    ("[campaign]\nparams = 'no-such-design'\n", "no parameter file"),
])
def test_bad_campaign_files_are_refused_clearly(tmp_path: Path, text: str, why: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    r = sweep(str(cfg), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, r.stderr

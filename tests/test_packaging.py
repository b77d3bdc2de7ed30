"""`pip install .` (a real wheel, not the editable checkout) works from any directory, presets included."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


# What a build leaves in a checkout: setuptools packs whatever build/ holds, so a stale one can ship a module
# that the package list leaves out (it hid offboard.campaign's absence) or an old compiled one.
BUILD_LEFTOVERS = shutil.ignore_patterns("build", "dist", "*.egg-info", ".git", ".*cache", ".hypothesis", "*.so")


@pytest.mark.long
@pytest.mark.offline
def test_the_wheel_ships_the_presets_and_runs_from_anywhere(tmp_path: Path) -> None:
    wheels = tmp_path / "wheels"
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=BUILD_LEFTOVERS)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(wheels), str(src)],
        check=True, capture_output=True, timeout=240,
    )
    (whl,) = wheels.glob("ndo_offboard-*.whl")
    with zipfile.ZipFile(whl) as z:
        names = set(z.namelist())
    shipped = sorted(p.name for p in (ROOT / "params").glob("*.toml"))
    assert shipped and all(f"offboard/params/{n}" in names for n in shipped)
    # every module of the checkout is in the wheel (a package left off the list installs a broken command)
    sources = sorted(str(p.relative_to(ROOT)) for pkg in ("offboard", "sim_bridge") for p in (ROOT / pkg).rglob("*.py"))
    assert len(sources) > 40 and [s for s in sources if s not in names] == []
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(whl)],
        check=True, capture_output=True, timeout=240,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "paper").write_text("not a parameter file")  # must not shadow the shipped preset
    env = {**os.environ, "PYTHONPATH": str(site)}

    def run(*code: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, *code], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120, check=False
        )

    where = run("-c", "import offboard; print(offboard.__file__)")
    assert where.stdout.strip().startswith(str(site)), where  # the installed copy, not the checkout
    assert run("-c", "import offboard.campaign.execute").returncode == 0  # `offboard sweep`'s workers
    version = run("-m", "offboard.cli", "--version")
    assert version.returncode == 0 and version.stdout.startswith("ndo-offboard 0.1.0: pure Python"), version
    for preset in ("paper", "rates"):
        out = run("-m", "offboard.cli", "design", "--params", preset)
        assert out.returncode == 0, out.stderr
        assert json.loads(out.stdout)
    bad = run("-m", "offboard.cli", "design", "--params", "./paper")  # the local file, asked for by path
    assert bad.returncode == 2 and "not valid TOML" in bad.stderr and "Traceback" not in bad.stderr

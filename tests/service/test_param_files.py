"""`offboard params export|import`: QGroundControl .params and MAVProxy .parm, round trip, read and written by
pymavlink's own parameter file code (mavparm) where it has one, validated as one change on import."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavparm

from offboard.control.params import resolve_param_path
from offboard.service.param_store import MARKER


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "offboard.cli", "params", *args],
                          capture_output=True, text=True, timeout=60, check=False)


@pytest.fixture
def mine(tmp_path: Path) -> Path:
    f = tmp_path / "mine.toml"
    shutil.copyfile(str(resolve_param_path("rates")), f)
    return f


def qgc_rows(path: Path) -> dict[str, tuple[int, int, float, int]]:
    rows = {}
    for line in path.read_text().splitlines():
        if line and not line.startswith("#"):
            sysid, compid, name, value, ptype = line.split("\t")
            rows[name] = (int(sysid), int(compid), float(value), int(ptype))
    return rows


def test_qgc_round_trip_keeps_what_was_edited_and_nothing_else(mine: Path, tmp_path: Path) -> None:
    a = tmp_path / "a.params"
    out = cli("export", "--params", str(mine), str(a))
    assert out.returncode == 0, out.stderr
    rows = qgc_rows(a)
    assert rows["NDO_L"] == (1, 191, pytest.approx(1 - math.exp(-0.2), rel=1e-6), 9)
    assert rows["OUT_MODE"][3] == 6  # INT32
    untouched = cli("import", "--params", str(mine), str(a))
    assert untouched.returncode == 0 and "0 tuned value(s)" in untouched.stdout, untouched.stdout
    # the user edits two values in the file, as in QGC's editor; the autopilot's own lines are left alone
    text = a.read_text().replace(f"\tNDO_L\t{a.read_text().split(chr(9) + 'NDO_L' + chr(9))[1].split(chr(9))[0]}\t",
                                 "\tNDO_L\t0.25\t")
    text = text.replace("\tCL_P1\t-4\t", "\tCL_P1\t-3\t") + "1\t1\tMPC_THR_HOVER\t0.42\t9\n"
    a.write_text(text)
    out = cli("import", "--params", str(mine), str(a))
    assert out.returncode == 0, out.stderr
    assert "NDO_L: 0.181269 -> 0.25" in out.stdout and "CL_P1: -4 -> -3" in out.stdout
    assert MARKER in mine.read_text()
    b = tmp_path / "b.params"
    assert cli("export", "--params", str(mine), "--resume-params", str(b)).returncode == 0
    back = qgc_rows(b)
    assert back["NDO_L"][2] == 0.25 and back["CL_P1"][2] == -3.0 and back["CL_P2"][2] == -4.0
    assert "MPC_THR_HOVER" not in back
    without = qgc_rows(tmp_path / "c.params") if cli("export", "--params", str(mine),
                                                        str(tmp_path / "c.params")).returncode == 0 else {}
    assert without["NDO_L"][2] == pytest.approx(0.18126924)  # tuned values only when asked


def test_mavproxy_parm_files_are_read_and_written_by_pymavlink_too(mine: Path, tmp_path: Path) -> None:
    ours = tmp_path / "ours.parm"
    assert cli("export", "--params", str(mine), str(ours)).returncode == 0
    loaded = mavparm.MAVParmDict()
    assert loaded.load(str(ours))  # pymavlink's own reader
    assert loaded["TAU_R"] == pytest.approx(0.05) and len(loaded) == 52  # 40, and yaw's twelve _Y (D16, D21, D22)
    loaded["TAU_Y"] = 0.08
    theirs = tmp_path / "theirs.parm"
    loaded.save(str(theirs), verbose=False)  # pymavlink's own writer (as MAVProxy's `param save`)
    out = cli("import", "--params", str(mine), str(theirs))
    assert out.returncode == 0, out.stderr
    assert "TAU_Y: 0.05 -> 0.08" in out.stdout and "1 tuned value(s)" in out.stdout, out.stdout


def test_an_import_that_would_not_fly_is_refused_whole_and_keeps_nothing(mine: Path, tmp_path: Path) -> None:
    before = mine.read_bytes()
    bad = tmp_path / "bad.parm"
    bad.write_text("NDO_L 0.3\nCL_A1 -1.9\nCL_A2 1.5\n")  # |z|^2 = 1.5: an unstable closed loop
    out = cli("import", "--params", str(mine), str(bad))
    assert out.returncode == 2 and "refused as a whole" in out.stderr and "not stable" in out.stderr
    assert mine.read_bytes() == before
    for text, why in (("NDO_L nan\n", "not finite"), ("NDO_L\n", "expected NAME VALUE"),
                      ("NO_SUCH 1\n", "no parameter")):
        bad.write_text(text)
        out = cli("import", "--params", str(mine), str(bad))
        assert out.returncode == 2 and why in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert mine.read_bytes() == before


def test_a_shipped_preset_imports_into_the_state_file(tmp_path: Path) -> None:
    preset = Path(str(resolve_param_path("rates")))
    before = preset.read_bytes()
    f = tmp_path / "x.parm"
    f.write_text("THR_HOVER 0.42\n")
    state = tmp_path / "state.toml"
    out = cli("import", "--params", "rates", "--tune-state", str(state), str(f))
    assert out.returncode == 0, out.stderr
    assert preset.read_bytes() == before and "THR_HOVER = 0.42" in state.read_text()

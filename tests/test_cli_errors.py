"""Every user error of the `offboard` CLI is one line on stderr and its own exit code — never a traceback."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.errors import ConfigurationError, LinkError, OffboardError, ParamRefusedError, UsageError
from tests.conftest import free_port


def offboard(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "offboard.cli", *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def assert_clean_error(out: subprocess.CompletedProcess[str], code: int, *needles: str) -> None:
    assert out.returncode == code, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr and "Traceback" not in out.stdout
    lines = [ln for ln in out.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, out.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture
def binary(tmp_path: Path) -> Path:
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'name = "caf\xe9"\n')  # not UTF-8
    return p


def test_exit_codes_come_from_one_tree() -> None:
    assert issubclass(ConfigurationError, OffboardError) and ConfigurationError.exit_code == 6
    assert ParamRefusedError.exit_code == 5 and LinkError.exit_code == 4 and UsageError.exit_code == 2


@pytest.mark.parametrize(
    ("args", "code", "needle"),
    [
        (["simulate", "--params", "/nonexistent.toml"], 2, "no parameter file"),
        (["simulate", "--no-plots", "--disturbance-file", "/nonexistent.csv"], 2, "does not exist"),
        (["loopback", "--connect", "bogus", "--no-plots"], 2, "connection 'bogus'"),
        (["run", "--connect", "udpin:127.0.0.1"], 2, "expected one of"),
        (["run", "--axes", "roll,spin"], 2, "--axes"),
        (["run", "--arm"], 2, "--arm needs --engage"),
        (["run", "--engage", "--takeoff", "5"], 2, "--takeoff needs --engage --arm"),
        (["run", "--ref-file", "/nonexistent.csv"], 2, "cannot read"),
        (["run", "--ref-deg", "60", "0", "0"], 2, "exceeds the envelope"),
        (["run", "--params", "/nonexistent.toml"], 2, "no parameter file"),
        (["run", "--connect", "/dev/nonexistent-tty,57600"], 2, "serial port /dev/nonexistent-tty"),
        (["identify", "--still-check", "0.5"], 2, "--still-check needs at least 1 s"),
        (["identify", "--still-check", "-3"], 2, "must be >= 0"),
    ],
)
def test_usage_errors(args: list[str], code: int, needle: str) -> None:
    assert_clean_error(offboard(*args), code, needle)


def test_files_that_are_not_utf8(binary: Path, tmp_path: Path) -> None:
    assert_clean_error(offboard("simulate", "--params", str(binary)), 2, "not a UTF-8")
    assert_clean_error(offboard("run", "--ref-file", str(binary)), 2, "not a UTF-8")
    csv = tmp_path / "d.csv"
    csv.write_bytes(b"0,1,2,\xff\n")
    assert_clean_error(offboard("simulate", "--no-plots", "--disturbance-file", str(csv)), 2, "not a UTF-8")


def test_a_bad_plot_dir_is_refused_before_the_run(tmp_path: Path) -> None:
    f = tmp_path / "a-file"
    f.write_text("x")
    out = offboard("simulate", "--duration", "60", "--plot-dir", str(f))
    assert_clean_error(out, 2, "--plot-dir", "not a directory")
    assert "peak ratio" not in out.stdout  # refused before flying 3 × 60 s


def test_no_vehicle_is_a_link_error(tmp_path: Path) -> None:
    out = offboard("run", "--connect", f"udpin:127.0.0.1:{free_port()}", "--wait", "1")
    assert_clean_error(out, 4, "no HEARTBEAT from an autopilot")


def test_a_port_in_use_is_named() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = offboard("run", "--connect", f"udpin:127.0.0.1:{port}", "--wait", "1")
    assert_clean_error(out, 2, "in use")


def test_a_refused_parameter_is_its_own_exit_code() -> None:
    # SIM_U_MAX tops out at 1e6: the bundled plant answers with the unchanged value
    out = offboard("loopback", "--no-plots", "--saturation", "2e6", "--duration", "0.1", "--variants", "ndo")
    assert_clean_error(out, 5, "SIM_U_MAX")


@pytest.mark.long
@pytest.mark.offline
def test_bad_signing_keys_and_allowlists_are_one_line_each(tmp_path: Path) -> None:
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    for args, needle in (
        (["--signing-key", str(tmp_path / "missing.key")], "signing key file"),
        (["--signing-key", str(empty)], "empty"),
        (["--signing-require-all"], "needs --signing-key"),
        (["--allow-sysid", "1,300"], "1..255"),
        (["--allow-sysid", "a"], "comma-separated"),
    ):
        assert_clean_error(offboard("run", "--wait", "1", *args), UsageError.exit_code, needle)
        bridge = subprocess.run([sys.executable, "-m", "sim_bridge.cli", *args], capture_output=True, text=True,
                                timeout=60, check=False)
        assert bridge.returncode == 2 and needle in bridge.stderr and "Traceback" not in bridge.stderr

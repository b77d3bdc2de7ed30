"""`offboard run --rt-priority N --cpu LIST`: the service flies under SCHED_FIFO on the cores asked, as the kernel
reports it (os.sched_getscheduler / sched_getaffinity of the running process); without the privilege, or with
cores that do not exist, it refuses to start with one clear line instead of flying without them."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable

import pytest

from offboard.errors import UsageError
from offboard.service.realtime import parse_cpus
from tests.conftest import free_port
from tests.service.conftest import Service, Vehicle
from tests.test_cli_errors import assert_clean_error

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling only")


def fifo_permitted(priority: int) -> bool:
    """Whether this user may put a process under SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit)."""
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(5)"])
    try:
        os.sched_setscheduler(child.pid, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except PermissionError:
        return False
    finally:
        child.kill()
        child.wait()


def test_core_lists_parse_as_the_kernel_writes_them() -> None:
    assert parse_cpus("0") == {0}
    assert parse_cpus("0,2-3") == {0, 2, 3}
    assert parse_cpus(" 1 - 1 ") == {1}
    for bad in ("", "a", "3-1", "-1", "0,,1", "1-"):
        with pytest.raises(UsageError, match="--cpu"):
            parse_cpus(bad)


def test_the_service_flies_under_sched_fifo_on_the_cores_asked(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    if not fifo_permitted(7):
        pytest.skip("SCHED_FIFO not permitted for this user")
    core = min(os.sched_getaffinity(0))
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--rate", "250", "--no-persist",
                "--rt-priority", "7", "--cpu", str(core))
    s.wait_for(r"real time: pinned to core\(s\) " + str(core), 10)
    s.wait_for(r"real time: SCHED_FIFO priority 7", 10)
    s.wait_for(r"in control", 20)
    pid = s.proc.pid
    assert os.sched_getscheduler(pid) == os.SCHED_FIFO
    assert os.sched_getparam(pid).sched_priority == 7
    assert os.sched_getaffinity(pid) == {core}
    assert s.stop()[0] == 0  # and it still hands back cleanly


def _run(*args: str, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*prefix, sys.executable, "-m", "offboard.cli", "run", "--connect", f"udpin:127.0.0.1:{free_port()}",
         "--wait", "2", *args], capture_output=True, text=True, timeout=60, check=False,
    )


def test_without_the_privilege_it_refuses_to_start() -> None:
    if os.geteuid() == 0:  # root: take CAP_SYS_NICE away from the service (root's rtprio limit is 0)
        if shutil.which("setpriv") is None:
            pytest.skip("setpriv (util-linux) is needed to run without CAP_SYS_NICE as root")
        prefix: tuple[str, ...] = ("setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice")
    elif fifo_permitted(5):
        pytest.skip("this user may use SCHED_FIFO (an rtprio limit)")
    else:
        prefix = ()
    out = _run("--rt-priority", "5", prefix=prefix)
    assert_clean_error(out, 2, "--rt-priority 5: SCHED_FIFO not permitted", "ulimit -r")
    assert "in control" not in out.stdout + out.stderr


def test_bad_priorities_and_cores_are_usage_errors() -> None:
    assert_clean_error(_run("--rt-priority", "100"), 2, "--rt-priority must be 1..99")
    missing = max(os.sched_getaffinity(0)) + 1
    assert_clean_error(_run("--cpu", str(missing)), 2, f"core(s) {missing} not available")
    assert_clean_error(_run("--cpu", "x"), 2, "--cpu: not a list of cores")

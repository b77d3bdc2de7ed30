"""A pool's worker ends when the process that started it is killed outright (offboard/worker_pool.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from offboard.worker_pool import WATCH_S
from tests.conftest import process_alive

# The parent: a pool of one spawned worker, busy for a minute (as identify's is with its margin checks),
# prints the worker's pid and waits to be killed.
PARENT = """
import multiprocessing, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from offboard.worker_pool import parent_bound_pool
ctx = multiprocessing.get_context("spawn")
pool = parent_bound_pool(1, ctx) if sys.argv[1] == "bound" else ProcessPoolExecutor(1, mp_context=ctx)
print(pool.submit(os.getpid).result(), flush=True)
pool.submit(time.sleep, 60)
time.sleep(60)
"""


def _worker_after_parent_killed(kind: str, wait_s: float) -> tuple[int, bool]:
    with subprocess.Popen([sys.executable, "-c", PARENT, kind], stdout=subprocess.PIPE, text=True) as parent:
        assert parent.stdout is not None
        worker = int(parent.stdout.readline())
        assert process_alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        end = time.monotonic() + wait_s
        while process_alive(worker) and time.monotonic() < end:
            time.sleep(0.05)
        return worker, process_alive(worker)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_bound_worker_exits_when_its_parent_is_killed_and_a_plain_one_does_not() -> None:
    worker, alive = _worker_after_parent_killed("plain", 2.0)
    try:
        assert alive, "a plain pool's worker died with its parent: this test would not see the fault"
    finally:
        os.kill(worker, signal.SIGKILL)
    worker, alive = _worker_after_parent_killed("bound", 10 * WATCH_S + 2.0)
    if alive:
        os.kill(worker, signal.SIGKILL)
    assert not alive, f"worker {worker} outlived its SIGKILLed parent"

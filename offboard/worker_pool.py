"""Process pools whose workers end with the process that started them.

A :class:`~concurrent.futures.ProcessPoolExecutor` worker waits on its call queue, and holds that queue's write
end itself, so when its parent is killed outright (SIGKILL, the OOM killer, a test harness's timeout) it never
reads EOF and stays: on a CPU if it was computing, and holding whatever the parent's stdout was — which is how
`offboard identify`'s worker hung a test run's output pipe (2026-12-24). SIGINT and SIGTERM were never the
problem: they shut the pool down. Each worker here watches its parent and exits once it is gone (it has been
reparented), within :data:`WATCH_S`.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing.context import BaseContext

__all__ = ["WATCH_S", "parent_bound_pool"]

WATCH_S = 0.25  # how often a worker looks for its parent


def _exit_with(parent: int) -> None:
    """Worker initializer: a daemon thread that ends this process when ``parent`` is no longer its parent."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_S)
        os._exit(1)  # no clean-up to do: the results had nowhere to go

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def parent_bound_pool(workers: int, mp_context: BaseContext | None = None) -> ProcessPoolExecutor:
    """A ProcessPoolExecutor of ``workers`` processes that exit when this process dies, however it dies."""
    return ProcessPoolExecutor(workers, mp_context=mp_context, initializer=_exit_with, initargs=(os.getpid(),))

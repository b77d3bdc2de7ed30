"""Shared fixtures: the real `sim-bridge` command on loopback ports."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Bridge:
    def __init__(self, proc: subprocess.Popen[str], ports: list[int], log: Path, log_file: Any) -> None:
        self.proc = proc
        self.ports = ports
        self.log = log
        self._log_file = log_file

    @property
    def port(self) -> int:
        return self.ports[0]

    def stop(self, sig: int = signal.SIGTERM) -> int:
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
                try:
                    return self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
                    raise
            return int(self.proc.returncode)
        finally:
            self._log_file.close()

    def log_text(self) -> str:
        return self.log.read_text()


@pytest.fixture
def start_bridge(tmp_path: Path) -> Iterator[Callable[..., Bridge]]:
    bridges: list[Bridge] = []

    def start(*args: str, links: list[str] | None = None, connect_urls: list[str] | None = None) -> Bridge:
        """``links``: schemes, each on a fresh loopback port; ``connect_urls``: exact URLs instead."""
        ports: list[int] = []
        connect: list[str] = []
        if connect_urls is not None:
            for url in connect_urls:
                ports.append(int(url.rsplit(":", 1)[1]))
                connect += ["--connect", url]
        for spec in ([] if connect_urls is not None else links or ["udpout"]):
            port = free_port(socket.SOCK_STREAM if spec.startswith("tcp") else socket.SOCK_DGRAM)
            ports.append(port)
            connect += ["--connect", f"{spec}:127.0.0.1:{port}"]
        log = tmp_path / f"bridge{len(bridges)}.log"
        log_file = log.open("w")
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_bridge.cli", *connect, *args, "--log-level", "INFO"],
            stdout=subprocess.DEVNULL, stderr=log_file, text=True,
        )
        b = Bridge(proc, ports, log, log_file)
        bridges.append(b)
        return b

    yield start
    for b in bridges:
        with contextlib.suppress(Exception):
            b.stop()



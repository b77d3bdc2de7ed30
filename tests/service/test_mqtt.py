"""`offboard run --mqtt`: JSON telemetry through a real mosquitto broker (started here, on loopback) to an
independent subscriber (paho-mqtt), reference input bounded by the envelope, and a broker restart mid-flight
that the service flies through and recovers from."""

from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import paho.mqtt.client as paho
import pytest

from tests.service.conftest import Service, Vehicle, free_port


class Broker:
    """mosquitto on 127.0.0.1:``port`` (Debian's package; .ci/run installs it)."""

    def __init__(self, tmp: Path) -> None:
        exe = shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)
        if exe is None:
            pytest.fail("mosquitto is not installed: apt-get install mosquitto (.ci/run does)")
        self.exe = exe
        self.port = free_port(socket.SOCK_STREAM)
        self.conf = tmp / "mosquitto.conf"
        self.conf.write_text(f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
        self.proc: subprocess.Popen[bytes] | None = None
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen([self.exe, "-c", str(self.conf)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.05)
        raise AssertionError("mosquitto did not start")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(5)


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    b = Broker(tmp_path)
    yield b
    b.stop()


class Subscriber:
    def __init__(self, port: int, topic: str) -> None:
        self.messages: list[tuple[float, str, Any]] = []
        self._lock = threading.Lock()
        self.client = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id="test-subscriber")
        self.client.on_connect = lambda c, *_: c.subscribe(topic)
        self.client.on_message = self._on_message
        self.client.reconnect_delay_set(0.2, 1.0)
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()

    def _on_message(self, _c: Any, _u: Any, msg: Any) -> None:
        with self._lock:
            self.messages.append((time.monotonic(), msg.topic, json.loads(msg.payload)))

    def since(self, t: float, topic_end: str) -> list[Any]:
        with self._lock:
            return [p for ts, topic, p in self.messages if ts >= t and topic.endswith(topic_end)]

    def publish(self, topic: str, payload: dict[str, Any]) -> None:
        self.client.publish(topic, json.dumps(payload)).wait_for_publish(2)

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def roll_deg(v: Vehicle, seconds: float) -> list[float]:
    v.drain()
    return [math.degrees(m.roll) for m in v.attitudes(seconds) if m.get_type() == "ATTITUDE"]


@pytest.mark.long
def test_telemetry_reference_and_a_broker_restart(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], broker: Broker
) -> None:
    v = vehicle("--flavour", "px4")
    sub = Subscriber(broker.port, "offboard/1/#")
    try:
        s = service("--connect", v.url, "--engage", "--arm", "--configure", "--telemetry-hz", "20",
                    "--mqtt", f"mqtt://127.0.0.1:{broker.port}", "--mqtt-reference")
        s.wait_for(r"in control", 15)
        t0 = time.monotonic()
        time.sleep(2.0)
        tel = sub.since(t0, "/telemetry")
        assert len(tel) >= 25, len(tel)  # 20 Hz
        assert set(tel[-1]) >= {"t_ms", "ref_deg", "err_deg", "v", "d_hat", "u", "saturated", "latency_us"}
        assert all(len(tel[-1][k]) == 3 for k in ("ref_deg", "err_deg", "d_hat", "u"))

        # a reference offset over MQTT: flown; beyond 80 % of the 45° envelope: refused, nothing changes
        sub.publish("offboard/1/reference", {"roll_deg": 5.0, "pitch_deg": 0.0, "yaw_deg": 0.0})
        time.sleep(2.5)
        assert abs(sum(r := roll_deg(v, 0.5)) / len(r) - 5.0) < 0.5
        sub.publish("offboard/1/reference", {"roll_deg": 40.0})
        sub.publish("offboard/1/reference", {"roll_deg": "nan"})
        time.sleep(1.5)
        assert abs(sum(r := roll_deg(v, 0.5)) / len(r) - 5.0) < 0.5
        status = sub.since(t0, "/status")[-1]
        assert status["references"] == 1 and status["references_refused"] == 2, status

        # the broker goes away for 2 s: the service keeps flying; then telemetry resumes by itself
        broker.stop()
        r = roll_deg(v, 2.0)
        assert r and max(abs(x - 5.0) for x in r) < 1.0 and s.proc.poll() is None
        broker.start()
        t1 = time.monotonic()
        deadline = t1 + 15
        while time.monotonic() < deadline and len(sub.since(t1, "/telemetry")) < 20:
            time.sleep(0.2)
        assert len(sub.since(t1, "/telemetry")) >= 20, "telemetry did not resume after the broker restart"
        time.sleep(1.2)
        status = sub.since(t1, "/status")[-1]
        assert status["reconnects"] >= 1 and status["dropped"] > 0, status
        code, _ = s.stop()
        assert code == 0
    finally:
        sub.close()


def test_a_bad_mqtt_url_is_refused_before_flying() -> None:
    import sys

    out = subprocess.run([sys.executable, "-m", "offboard.cli", "run", "--mqtt", "http://x"],
                         capture_output=True, text=True, timeout=30, check=False)
    assert out.returncode == 2 and "mqtt://HOST[:PORT]" in out.stderr

"""`offboard run --tlog`: every frame sent and received is in the record (counted against a UDP relay on the
link, independently of the service), pymavlink's own tools read it, and `offboard plot` draws it."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.service.conftest import Service, UdpRelay, Vehicle


@pytest.mark.long
@pytest.mark.paired
def test_the_tlog_holds_every_frame_and_pymavlink_tools_read_it(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], relay: Callable[..., UdpRelay],
    tmp_path: Path,
) -> None:
    r = relay(loss=0.0)
    tlog = tmp_path / "flight.tlog"
    # the service listens before the vehicle exists, so every datagram the relay passes it is delivered
    s = service("--connect", f"udpin:127.0.0.1:{r.service_port}", "--engage", "--arm", "--configure",
                "--ref-deg", "4", "0", "0", "--tlog", str(tlog), "--telemetry-hz", "20")
    time.sleep(1.5)
    vehicle("--flavour", "px4", relay=r)
    s.wait_for(r"in control", 20)
    time.sleep(3.0)
    t_stop = time.monotonic()
    code, _ = s.stop()
    assert code == 0
    time.sleep(0.3)  # the relay's last datagrams
    m = s.wait_for(r"flight record: (\d+) frames sent, (\d+) received", 2)
    sent, received = int(m.group(1)), int(m.group(2))
    # counted on the wire by the relay, one frame per datagram: all the service sent; and what it was sent
    # up to its stop (after that the relay keeps forwarding the vehicle's stream to a closed port)
    assert sent == r.counts["from_service"] > 500
    delivered = [d for t, d in r.to_service_log]
    assert received > 500 and all(t >= t_stop for t, _ in r.to_service_log[received:])

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    ours = 0
    theirs: list[bytes] = []
    kinds: dict[str, int] = {}
    while (msg := log.recv_match(blocking=False)) is not None:
        if msg.get_type() == "BAD_DATA":
            raise AssertionError(f"bad data in the record: {msg}")
        if msg.get_srcComponent() == 191:
            ours += 1
            kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
        else:
            theirs.append(bytes(msg.get_msgbuf()))
    log.close()
    assert ours == sent
    assert theirs == delivered[:received]  # byte for byte, in order, none missing
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "DEBUG_FLOAT_ARRAY", "NAMED_VALUE_FLOAT"} <= set(kinds)

    dump = subprocess.run(
        ["mavlogdump.py", "--types", "ATTITUDE", "--format", "csv", "--source-component", "1", str(tlog)],
        capture_output=True, text=True, timeout=60, check=True,
    )
    rows = list(csv.DictReader(io.StringIO(dump.stdout)))
    assert len(rows) > 200
    peak_roll = max(abs(float(row["ATTITUDE.roll"])) for row in rows)

    out = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "plot", str(tlog), "--out", str(tmp_path / "f.png"), "--json"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["attitude_samples"] == len(rows)
    assert abs(summary["peak_abs_deg"]["roll"] - peak_roll * 57.29577951308232) < 1e-6
    assert 3.0 < summary["peak_abs_deg"]["roll"] < 6.0  # the 4° reference was flown
    assert summary["controller_samples"] >= 40
    assert (tmp_path / "f.png").stat().st_size > 20_000


def test_plot_refuses_a_missing_or_empty_record(tmp_path: Path) -> None:
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    for f, text in ((tmp_path / "none.tlog", "no such file"), (empty, "no ATTITUDE")):
        out = subprocess.run([sys.executable, "-m", "offboard.cli", "plot", str(f)],
                             capture_output=True, text=True, timeout=60, check=False)
        assert out.returncode == 2 and text in out.stderr and "Traceback" not in out.stderr

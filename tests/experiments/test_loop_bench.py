"""`offboard bench loop`: the interface outside checks use — each peer answers the ATTITUDE stream through
the timing relay at the asked rate (ours and the minimal loops every sample, MAVSDK most), with finite
latency figures and the process figures present, and each flies the vehicle (armed, OFFBOARD), so the
bridge beside it does the same work whichever peer is measured."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

OTHER_PEERS = [pytest.param(p, marks=pytest.mark.long) for p in ("pymavlink", "floor", "mavsdk")]


@pytest.mark.parametrize("peer", ["ours", *OTHER_PEERS])
def test_bench_loop_measures_each_peer(peer: str) -> None:
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "bench", "loop", "--rate", "200", "--seconds", "2",
                          "--peer", peer, "--json"], capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["peer"] == peer and abs(r["rate_hz"] - 200.0) < 10.0, r
    # ours and the two minimal loops answer every sample; MAVSDK's gRPC telemetry -> offboard path is a
    # third party's throughput, and on a loaded 2-core CI machine it fell behind at 200 Hz (16.7 % missed
    # once): the bench reports that, and the test holds it to "answers most", which a broken match fails
    missed_max = 0.5 if peer == "mavsdk" else 0.02
    assert r["samples"] > 300 and r["samples_missed_fraction"] < missed_max, r
    lat = r["latency_us"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"] < 1e6
    assert r["rss_mb_start"] > 0 and r["rss_mb_end"] > 0 and r["cpu_share"]["peer"] > 0
    assert r["flying_fraction"] > 0  # the vehicle's HEARTBEAT showed it armed in OFFBOARD: the same work for all
    if sys.platform.startswith("linux"):  # found by the port each peer listens on, whichever process holds it
        assert isinstance(r["peer_socket_drops"], int) and r["peer_socket_drops"] >= 0, r

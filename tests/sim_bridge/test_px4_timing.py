"""sim-bridge's PX4 flavour with SIM_PX4_GRID = 1 streams ATTITUDE as real PX4 SITL did (tests/data/sitl/
px4_stream_*): the rate delivered for each rate asked, and the spread of the gaps over PX4's 4 ms grid."""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable

import pytest

from tests.replay.recorded import attitude_stream

from .conftest import Bridge, command, gcs, recv, set_px4_int_param


def gap_mix(t_ms: list[int]) -> dict[int, float]:
    c = Counter(b - a for a, b in itertools.pairwise(t_ms))
    n = sum(c.values())
    return {g: k / n for g, k in c.items()}


@pytest.mark.parametrize("asked_hz", [100, 250])
def test_the_px4_flavour_streams_attitude_as_px4_sitl_did(start_bridge: Callable[..., Bridge], asked_hz: int) -> None:
    """Rate within 2 % of PX4 SITL's for the same request (99.96 Hz for 100, 197 Hz for 250), and each gap's
    share within 8 points of the recording's — the emulation's own spread between seeds is ~3 points, PX4's
    between sittings more (8/43/39/10 % one day, 12/38/34/14 % another)."""
    real = attitude_stream(f"px4_stream_{asked_hz}hz").t_ms[-1024:]
    b = start_bridge("--flavour", "px4")
    m = gcs(b.port)
    set_px4_int_param(m, "SIM_PX4_GRID", 1)
    assert command(m, 511, 30, 1e6 / asked_hz) == 0  # MAV_CMD_SET_MESSAGE_INTERVAL
    t: list[int] = []
    while len(t) < 4 * asked_hz:  # ~4 s
        att = recv(m, "ATTITUDE", 2.0)
        assert att is not None
        t.append(int(att.time_boot_ms))
    t = t[asked_hz // 2:]  # after the new interval took over
    ours_hz = 1000.0 * (len(t) - 1) / (t[-1] - t[0])
    real_hz = 1000.0 * (len(real) - 1) / (real[-1] - real[0])
    assert ours_hz == pytest.approx(real_hz, rel=0.02)
    ours, theirs = gap_mix(t), gap_mix(real)
    for g in sorted(set(ours) | set(theirs)):
        if max(ours.get(g, 0.0), theirs.get(g, 0.0)) > 0.03:
            assert abs(ours.get(g, 0.0) - theirs.get(g, 0.0)) < 0.08, (g, ours, theirs)
    assert all(g % 4 == 0 for g in ours)  # on the 4 ms grid

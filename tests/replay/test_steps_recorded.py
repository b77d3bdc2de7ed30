"""The presets flown on the real SITLs (2026-12-21), replayed: `offboard run` with no --params on PX4 SIH and
ArduCopter SITL, the sitl group's steps (roll 10°, pitch 10°, yaw 20°). From the service's own record of the
flight (its OFB_CTL telemetry: reference and error per axis, 10 Hz): every axis settled after each step, and the
oscillation watch never saw a sustained oscillation — while the shipped design of 2026-12-19, recorded on PX4,
trips it (tests/service/test_oscillation.py)."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.experiments.flight_record import read_flight
from offboard.service.oscillation import OscillationWatch
from tests.replay.recorded import tlog_path

SETTLE_S = (3.0, 3.0, 6.0)  # after a step: roll, pitch 3 s, yaw 6 s (the sitl group's windows)
MEAN_TOL_DEG = (0.5, 0.5, 1.0)
WORST_TOL_DEG = (1.0, 1.0, 3.0)


@pytest.mark.parametrize("name", ["px4_steps_rates_px4", "ap_steps_rates_ardupilot", "ap_steps_attitude_ardupilot"])
def test_every_axis_settles_after_each_step_and_nothing_oscillates(name: str) -> None:
    rec = read_flight(tlog_path(name))
    t, ref, err = rec.t_ctl_s, rec.reference_deg, rec.error_deg
    assert len(t) > 300  # 10 Hz over the whole flight
    watch = OscillationWatch()
    for k in range(len(t)):
        assert watch.update(float(t[k]), tuple(np.radians(err[k]))) is None, (name, t[k] - t[0])  # type: ignore[arg-type]
    steps = 0
    for axis in range(3):
        r = np.unwrap(np.radians(ref[:, axis])) if axis == 2 else np.radians(ref[:, axis])
        changes = np.flatnonzero(np.abs(np.diff(np.degrees(r))) > 5.0) + 1
        for i, c in enumerate(changes):
            end = changes[i + 1] if i + 1 < len(changes) else len(t)
            sel = (t >= t[c] + SETTLE_S[axis]) & (np.arange(len(t)) < end)
            if sel.sum() < 5:
                continue
            e = err[sel, axis]
            assert abs(e.mean()) <= MEAN_TOL_DEG[axis] and np.abs(e).max() <= WORST_TOL_DEG[axis], (name, axis, i)
            steps += 1
    assert steps >= 6  # each axis stepped out and back


def test_the_shipped_design_of_2026_12_19_on_px4_is_caught_from_the_same_record() -> None:
    """The same check on the recording of the old uniform design (px4_engage_handback): its yaw limit cycle is
    seen in the service's own telemetry within seven seconds."""
    rec = read_flight(tlog_path("px4_engage_handback"))
    watch = OscillationWatch()
    hits = [(t, o) for t, e in zip(rec.t_ctl_s, rec.error_deg, strict=True)
            if (o := watch.update(float(t), tuple(np.radians(e)))) is not None]  # type: ignore[arg-type]
    assert hits and hits[0][1].axis == 2 and hits[0][0] - rec.t_ctl_s[0] < 7.0

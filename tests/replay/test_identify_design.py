"""identify's design for the loops real autopilots showed (D17): the recorded doublets of PX4 SIH and ArduCopter
SITL refitted with the delay bound identify has now, the poles chosen per axis group, and the file checked."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.control.identify import MAX_DELAY_S
from offboard.control.params import load_param_set
from offboard.service.identify import AXES, choose_designs, design_file
from tests.replay.recorded import refit_identification


@pytest.mark.long  # ~20 s each: the ladder's margin checks, then `offboard design`'s
@pytest.mark.offline
@pytest.mark.parametrize(("name", "flavour"), [("px4_identify", "px4"), ("ap_identify", "ardupilot")])
def test_the_recorded_loops_get_a_design_each_with_margin_and_yaw_its_own(name: str, flavour: str,
                                                                        tmp_path: Path) -> None:
    fits = {AXES.index(a): f for a, (f, _) in refit_identification(name, max_delay_s=MAX_DELAY_S).items()}
    assert all(f.delay_s < MAX_DELAY_S - 0.02 for f in fits.values())  # the bound no longer decides yaw's delay
    assert fits[2].delay_s > 2 * max(fits[0].delay_s, fits[1].delay_s)  # yaw is late as well as slow
    base = load_param_set("rates")
    choices = choose_designs(base, "rates", fits, 100.0)
    tilt, yaw = choices["roll_pitch"], choices["yaw"]
    assert yaw.bandwidth_rad_s < tilt.bandwidth_rad_s  # yaw apart, slower
    assert yaw.rejected  # the faster rungs were refused, each with its reason
    out = tmp_path / f"{flavour}.toml"
    raw = design_file(base, "rates", fits, 100.0, flavour, out, choices)
    import tomli_w

    out.write_text(tomli_w.dumps(raw))
    assert raw["inner_loop"]["yaw_delay_s"] == round(fits[2].delay_s, 4)
    assert raw["design"]["yaw"]["closed_loop_poles_rad_s"] == [-yaw.bandwidth_rad_s] * 2
    # `offboard design`, an independent check of the file: every axis returns to rest beyond its own delay,
    # without the observer as well as with it
    res = subprocess.run([sys.executable, "-m", "offboard.cli", "design", "--params", str(out), "--output", "rates"],
                         capture_output=True, text=True, timeout=300, check=True)
    margin = json.loads(res.stdout)["delay_margin"]
    for src in ("ndo", "no_ndo"):
        assert all(m is not None and m > n for m, n in
                   zip(margin["per_axis"][src], margin["predicted_samples"], strict=True)), margin

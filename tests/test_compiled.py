"""The compiled build (``OFFBOARD_MYPYC=1``, setup.py) answers every sample exactly as the pure-Python source does.

Run by .ci/run against a wheel built with mypyc: ``OFFBOARD_EXPECT_COMPILED=1`` says this interpreter imports the
compiled modules, ``OFFBOARD_PURE_SOURCE`` names the checkout to compare with. The same hostile stream of ATTITUDE
samples (steps, gaps, duplicates, reboots, NaN/inf/huge fields, trips out of the envelope) is flown through the
flight loop in both builds, for each output mode, and through the paper's controller alone: the answers' MAVLink
bytes and the controller's outputs must be identical, bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.buildinfo import compiled_modules

PURE = os.environ.get("OFFBOARD_PURE_SOURCE")
pytestmark = pytest.mark.skipif(
    os.environ.get("OFFBOARD_EXPECT_COMPILED") != "1" or not PURE,
    reason="needs the compiled build installed (OFFBOARD_EXPECT_COMPILED=1) and OFFBOARD_PURE_SOURCE: see .ci/run",
)

FLY = r"""
import hashlib, json, math, random, sys
from offboard.buildinfo import compiled_modules
from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.model import TorqueModel
from offboard.control.params import load_param_set
from offboard.link.mavlink import Codec
from offboard.service.flight import FlightLoop
from offboard.service.modes import output_setup
from offboard.service.reference import Reference, Sine
from offboard.service.vertical import VerticalLoop

TS = 0.004
HOSTILE = (math.nan, math.inf, -math.inf, 1e30, -1e30, 1.6, -1.6)


def samples(seed, n=4000):
    rng = random.Random(seed)
    t, a = 1000, [0.0] * 6
    for _ in range(n):
        t += rng.choice((4,) * 30 + (0, 1, 9, 30, -2)) if rng.random() > 0.004 else rng.choice((-3000, 900))
        a = [x + rng.gauss(0.0, 0.01) for x in a]
        if rng.random() < 0.7:  # back towards level, mostly inside the envelope
            a = [0.9 * x for x in a]
        f = list(a)
        if rng.random() < 0.03:
            f[rng.randrange(6)] = rng.choice(HOSTILE)
        yield (t & 0xFFFFFFFF, *f)


def fly(output, seed):
    pset = load_param_set({"actuator": "paper"}.get(output, output))
    vehicle = pset.controller_vehicle if output == "actuator" else None
    setup = output_setup(output, pset.inner_loop, TS, vehicle=vehicle, hover_thrust=0.5)
    ctl = AttitudeController(pset.design_at(TS), setup.model, u_limit=setup.u_limit)
    codec, out = Codec(1, 191), []
    ref = Reference(sines=(Sine(0, 0.1, 0.5), Sine(2, 0.2, 0.3)))
    loop = FlightLoop(
        setup, ctl, VerticalLoop(0.5), ref, send=lambda m: out.append(codec.encode(m)), target=lambda: (1, 1),
        send_attitude_target=lambda t, m, q, r, th: out.append(codec.attitude_target(t, (1, 1), m, q, r, th)),
    )
    for k, s in enumerate(samples(seed)):
        if k == 50 or (loop.tripped is not None and k % 200 == 0):
            loop.release()
            loop.take_control()
        loop.on_sample(s)
    st = loop.stats
    counts = [st.samples, st.answered, st.controlled, st.standby, st.invalid, st.ignored, st.gaps, st.reboots,
              st.errors]
    return hashlib.sha256(b"".join(out)).hexdigest(), len(out), counts


def controller(seed):
    pset = load_param_set("paper")
    model = TorqueModel(pset.controller_vehicle, 0.001)
    ctl = AttitudeController(pset.design_at(0.001), model, u_limit=(5.0, 5.0, 5.0))
    rows = []
    for s in samples(seed, 3000):
        out = ctl.step(AttitudeMeasurement(s[1:4], s[4:7]), (0.1, -0.05, 0.3))
        rows.append(repr(out))
    return hashlib.sha256("\n".join(rows).encode()).hexdigest()


print(json.dumps({
    "compiled": compiled_modules(),
    "flights": {f"{o}/{seed}": fly(o, seed) for o in ("rates", "attitude", "actuator") for seed in (1, 2)},
    "controller": [controller(seed) for seed in (1, 2)],
}))
"""


def _fly(pythonpath: str) -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": pythonpath}
    out = subprocess.run(
        [sys.executable, "-c", FLY], env=env, cwd=Path(__file__).parent, capture_output=True, text=True, timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    result: dict[str, object] = json.loads(out.stdout)
    return result


def test_this_interpreter_runs_the_compiled_per_sample_path_and_says_so() -> None:
    names = compiled_modules()
    assert "offboard.service.flight" in names and "offboard.control.controller" in names, names
    version = subprocess.run([sys.executable, "-m", "offboard.cli", "--version"], capture_output=True, text=True,
                             timeout=60, check=False)
    assert version.returncode == 0 and f"compiled with mypyc ({len(names)} modules)" in version.stdout, version


def test_compiled_and_pure_builds_answer_every_sample_identically() -> None:
    assert PURE is not None
    compiled = _fly(os.environ.get("PYTHONPATH", ""))
    pure = _fly(PURE)
    assert compiled.pop("compiled") and pure.pop("compiled") == []  # each side really is the build it claims
    flights = compiled["flights"]
    assert isinstance(flights, dict)
    for name, (_, n, counts) in flights.items():  # the streams really were hostile and flown
        assert n > 3000 and counts[2] > 1000 and counts[4] > 10 and counts[8] == 0, (name, counts)
    assert compiled == pure

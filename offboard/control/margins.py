"""Delay margin: how many samples of latency between the command and the loop below a design tolerates.

A link and an autopilot add latency (the identified delay, notes.md §2: a few samples at 100–250 Hz);
the law (24) cancels the model *at the sample the command is computed*, so a command applied n samples
later breaks the cancellation. :func:`delay_margin` flies the design's own controller — NDO, law,
pre-controller, exactly the code that flies — on its own model with the applied command delayed by
n = 0, 1, 2, … samples, from a 0.1 rad offset on every axis, and returns the largest n for which every
delay up to it decays. On a linear model (rates, attitude output) this is the stability of a linear loop,
so it is checked against the closed-loop poles python-control computes for the no-NDO loop
(tests/control/test_margins.py).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

from offboard.control.controller import AttitudeController, AttitudeMeasurement, Delays, delays_of
from offboard.control.design import AxisDesigns, ControllerDesign
from offboard.control.model import PlantModel, Vec3

__all__ = [
    "axis_decays_with_delay",
    "axis_delay_margins",
    "axis_overshoot",
    "axis_return_from_offset",
    "decays_with_delay",
    "delay_margin",
]

Source = Literal["ndo", "none"]
START_RAD = 0.1


def axis_return_from_offset(
    design: ControllerDesign | AxisDesigns,
    model: PlantModel,
    delay_samples: int | Delays,
    *,
    source: Source = "ndo",
    samples: int = 4000,
    predicted_samples: int | Delays = 0,
    plant: PlantModel | None = None,
) -> tuple[tuple[bool, bool, bool], Vec3]:
    """One return from 0.1 rad on every axis: (per axis, returned to rest; per axis, the overshoot past zero as
    a fraction of the start). :func:`axis_decays_with_delay` and :func:`axis_overshoot` are its two halves."""
    ctl = AttitudeController(design, model, disturbance=source, delay_samples=predicted_samples)
    actual = delays_of(delay_samples)
    ts = ctl.ts_s
    x1: Vec3 = (START_RAD, START_RAD, START_RAD)  # Ξ(k)
    x2: Vec3 = x1  # Ξ(k+1): at rest
    lines = [deque([0.0] * n) for n in actual]
    window = samples // 5
    early = [0.0, 0.0, 0.0]
    late = [0.0, 0.0, 0.0]
    blown = [False, False, False]
    under = [0.0, 0.0, 0.0]  # the deepest excursion past zero (the start is +0.1 rad)
    truth = model if plant is None else plant
    g = truth.g
    for k in range(samples):
        rate = ((x2[0] - x1[0]) / ts, (x2[1] - x1[1]) / ts, (x2[2] - x1[2]) / ts)
        out = ctl.step(AttitudeMeasurement(x1, rate))
        u = [0.0, 0.0, 0.0]
        for a in range(3):
            lines[a].append(out.u[a])
            u[a] = lines[a].popleft()
        f = truth.f(x1, x2, 0.0)
        x3 = [f[0] + g[0] * u[0], f[1] + g[1] * u[1], f[2] + g[2] * u[2]]
        x1n = list(x2)
        for a in range(3):
            if blown[a] or not (math.isfinite(x3[a]) and abs(x3[a]) <= 1e3):
                blown[a] = True  # this axis failed: held at rest so that it cannot drag the others along
                x3[a] = x1n[a] = 0.0
        x1, x2 = (x1n[0], x1n[1], x1n[2]), (x3[0], x3[1], x3[2])
        if all(blown):
            return (False, False, False), (math.inf, math.inf, math.inf)
        for a in range(3):
            under[a] = max(under[a], -x2[a])
            size = abs(x2[a])
            if k < window:
                early[a] = max(early[a], size)
            elif k >= samples - window:
                late[a] = max(late[a], size)
    ok = [not blown[a] and late[a] < 1e-3 * max(early[a], START_RAD) for a in range(3)]
    over = [math.inf if blown[a] else under[a] / START_RAD for a in range(3)]
    return (ok[0], ok[1], ok[2]), (over[0], over[1], over[2])


def axis_decays_with_delay(
    design: ControllerDesign | AxisDesigns,
    model: PlantModel,
    delay_samples: int | Delays,
    *,
    source: Source = "ndo",
    samples: int = 4000,
    predicted_samples: int | Delays = 0,
    plant: PlantModel | None = None,
) -> tuple[bool, bool, bool]:
    """Per axis: True if that axis, with the command applied ``delay_samples`` late, returns to rest from
    0.1 rad; ``predicted_samples``: the delay the controller's predictor assumes (0: none). An axis that blows
    up is failed and held at rest from then on, so that it does not fail the others with it (the controller
    still sees it: on a coupled model the others' verdict is then the one with that axis at rest). ``plant``: the
    loop the commands really drive, where it is not the controller's ``model`` (a τ or gain off the identified)."""
    return axis_return_from_offset(design, model, delay_samples, source=source, samples=samples,
                                   predicted_samples=predicted_samples, plant=plant)[0]


def axis_overshoot(
    design: ControllerDesign | AxisDesigns,
    model: PlantModel,
    delay_samples: int | Delays,
    *,
    source: Source = "ndo",
    samples: int = 4000,
    predicted_samples: int | Delays = 0,
    plant: PlantModel | None = None,
) -> Vec3:
    """Per axis: how far past zero the return from 0.1 rad swings, as a fraction of 0.1 rad (0: no overshoot;
    inf: blew up). The same run as :func:`axis_decays_with_delay`."""
    return axis_return_from_offset(design, model, delay_samples, source=source, samples=samples,
                                   predicted_samples=predicted_samples, plant=plant)[1]


def decays_with_delay(
    design: ControllerDesign | AxisDesigns,
    model: PlantModel,
    delay_samples: int | Delays,
    *,
    source: Source = "ndo",
    samples: int = 4000,
    predicted_samples: int | Delays = 0,
) -> bool:
    """True if the loop with the command applied ``delay_samples`` late returns to rest from 0.1 rad on every
    axis; ``predicted_samples``: the delay the controller's predictor assumes (0: none)."""
    return all(axis_decays_with_delay(design, model, delay_samples, source=source, samples=samples,
                                      predicted_samples=predicted_samples))


def axis_delay_margins(
    design: ControllerDesign | AxisDesigns,
    model: PlantModel,
    *,
    source: Source = "ndo",
    n_max: int = 30,
    samples: int = 4000,
    predicted_samples: int | Delays = 0,
) -> tuple[int | None, int | None, int | None]:
    """Per axis, the largest actual delay n ≤ ``n_max`` (samples) such that every delay from the predicted one up
    to n decays on that axis (the predictor assuming ``predicted_samples``); None where even the assumed delay
    does not. All axes are delayed by the same number of samples beyond what each one predicts."""
    predicted = delays_of(predicted_samples)
    margins: list[int | None] = [None, None, None]
    alive = [True, True, True]
    for extra in range(0, n_max - min(predicted) + 1):
        actual = tuple(min(p + extra, n_max) for p in predicted)
        ok = axis_decays_with_delay(design, model, actual, source=source, samples=samples,  # type: ignore[arg-type]
                                    predicted_samples=predicted)
        for a in range(3):
            if alive[a] and predicted[a] + extra <= n_max:
                if ok[a]:
                    margins[a] = predicted[a] + extra
                else:
                    alive[a] = False
        if not any(alive[a] and predicted[a] + extra < n_max for a in range(3)):
            break
    return (margins[0], margins[1], margins[2])


def delay_margin(
    design: ControllerDesign | AxisDesigns,
    model: PlantModel,
    *,
    source: Source = "ndo",
    n_max: int = 30,
    samples: int = 4000,
    predicted_samples: int = 0,
) -> int | None:
    """The largest n ≤ ``n_max`` such that actual delays from ``predicted_samples`` up to n all decay (with the
    predictor assuming ``predicted_samples``); None if even the assumed delay does not."""
    margin: int | None = None
    for n in range(predicted_samples, n_max + 1):
        if not decays_with_delay(design, model, n, source=source, samples=samples, predicted_samples=predicted_samples):
            break
        margin = n
    return margin

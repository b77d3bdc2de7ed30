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

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.design import ControllerDesign
from offboard.control.model import PlantModel, Vec3

__all__ = ["decays_with_delay", "delay_margin"]

Source = Literal["ndo", "none"]
START_RAD = 0.1


def decays_with_delay(
    design: ControllerDesign,
    model: PlantModel,
    delay_samples: int,
    *,
    source: Source = "ndo",
    samples: int = 4000,
    predicted_samples: int = 0,
) -> bool:
    """True if the loop with the command applied ``delay_samples`` late returns to rest from 0.1 rad;
    ``predicted_samples``: the delay the controller's predictor assumes (0: none)."""
    ctl = AttitudeController(design, model, disturbance=source, delay_samples=predicted_samples)
    ts = design.ts_s
    x1: Vec3 = (START_RAD, START_RAD, START_RAD)  # Ξ(k)
    x2: Vec3 = x1  # Ξ(k+1): at rest
    pending: deque[Vec3] = deque([(0.0, 0.0, 0.0)] * delay_samples)
    window = samples // 5
    early = late = 0.0
    g = model.g
    for k in range(samples):
        rate = ((x2[0] - x1[0]) / ts, (x2[1] - x1[1]) / ts, (x2[2] - x1[2]) / ts)
        out = ctl.step(AttitudeMeasurement(x1, rate))
        pending.append(out.u)
        u = pending.popleft()
        f = model.f(x1, x2, 0.0)
        x3 = (f[0] + g[0] * u[0], f[1] + g[1] * u[1], f[2] + g[2] * u[2])
        x1, x2 = x2, x3
        size = max(abs(x) for x in x2)
        if not math.isfinite(size) or size > 1e3:
            return False
        if k < window:
            early = max(early, size)
        elif k >= samples - window:
            late = max(late, size)
    return late < 1e-3 * max(early, START_RAD)


def delay_margin(
    design: ControllerDesign,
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

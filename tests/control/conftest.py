"""Helpers: the discretized model (8)–(9) itself as a plant, for exact linear checks."""

from __future__ import annotations

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.model import PlantModel, Vec3


class ModelPlant:
    """x1(k+1) = x2(k); x2(k+1) = f(k) + g·u(k) + d(k) — exactly the model the design assumes."""

    def __init__(self, model: PlantModel, x1: Vec3 = (0.0, 0.0, 0.0), x2: Vec3 | None = None) -> None:
        self.model = model
        self.x1 = x1
        self.x2 = x2 if x2 is not None else x1

    def measure(self) -> AttitudeMeasurement:
        ts = self.model.ts_s
        rate = tuple((b - a) / ts for a, b in zip(self.x1, self.x2, strict=True))
        return AttitudeMeasurement(self.x1, rate)  # type: ignore[arg-type]

    def advance(self, u: Vec3, d: Vec3 = (0.0, 0.0, 0.0)) -> None:
        f = self.model.f(self.x1, self.x2, 0.0)
        g = self.model.g
        nxt = tuple(f[i] + g[i] * u[i] + d[i] for i in range(3))
        self.x1, self.x2 = self.x2, nxt  # type: ignore[assignment]


def run_linear(ctl: AttitudeController, plant: ModelPlant, refs: list[Vec3], d: Vec3 = (0.0, 0.0, 0.0)) -> list[Vec3]:
    ys: list[Vec3] = []
    for r in refs:
        ys.append(plant.x1)
        out = ctl.step(plant.measure(), r)
        plant.advance(out.u, d)
    return ys

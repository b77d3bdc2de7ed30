"""The offline experiment's scenario: what the `[scenario]` table and `offboard simulate` options set."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from offboard.control.errors import ParameterError
from offboard.control.model import Vec3
from offboard.control.params import ParamSet
from offboard.control.vehicle import VehicleParams
from sim_bridge.disturbance import (
    DisturbanceUnit,
    Profile,
    constant_profile,
    file_profile,
    paper_profile,
    zero_profile,
)

__all__ = ["DisturbanceKind", "Scenario"]

DisturbanceKind = Literal["paper", "zero", "constant", "file"]


def _vec3_deg(name: str, value: Any) -> Vec3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ParameterError(f"scenario.{name} needs 3 values (roll, pitch, yaw), got {value!r}")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise ParameterError(f"scenario.{name} must be finite, got {value!r}")
    return (math.radians(out[0]), math.radians(out[1]), math.radians(out[2]))


KNOWLEDGE_GROUPS: dict[str, tuple[str, ...]] = {
    "inertia": ("ix_kg_m2", "iy_kg_m2", "iz_kg_m2"),
    "arm": ("l_m",),
    "rot_drag": ("k_rot",),
    "rotor": ("jr_kg_m2", "b_lift", "d_drag"),
    "mass": ("m_kg", "k_trans_n_s_m"),
}


@dataclass(frozen=True, kw_only=True, slots=True)
class Scenario:
    """Everything about one offline run besides the design itself."""

    ts_s: float
    duration_s: float = 20.0
    initial_euler_rad: Vec3 = (-math.pi / 6, -math.pi / 6, -math.pi / 6)
    initial_rate_rad_s: Vec3 = (0.0, 0.0, 0.0)
    disturbance: DisturbanceKind = "paper"
    disturbance_value: float = 10.0  # for "constant"
    disturbance_file: Path | None = None
    disturbance_unit: DisturbanceUnit = "torque"
    disturbance_scale: float = 1.0
    knowledge_factor: float = 0.8
    # extra factors on top of knowledge_factor, per parameter group (KNOWLEDGE_GROUPS), e.g. (("inertia", 0.9),)
    knowledge_groups: tuple[tuple[str, float], ...] = ()
    saturation: Vec3 = (math.inf, math.inf, math.inf)
    d_hat_bound_rad_s2: Vec3 = (math.inf, math.inf, math.inf)
    substeps: int = 2
    divergence_deg: float = 90.0
    omega_r_feedback: bool = True  # the controller sees the plant's Ω_r (False: as over MAVLink, Ω_r = 0)
    # what the controller measures (sim_bridge.sensors, as the bridge's SIM_NOISE_* / SIM_DELAY_S):
    noise_att_deg: float = 0.0  # white noise on the Euler angles, 1 sigma
    noise_rate_deg_s: float = 0.0  # white noise on the body rates (gyro), 1 sigma
    sensor_delay_s: float = 0.0  # latency of the measurement, whole samples
    noise_seed: int = 1

    def __post_init__(self) -> None:
        for name in ("noise_att_deg", "noise_rate_deg_s", "sensor_delay_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.sensor_delay_s > 0.5:
            raise ParameterError(f"sensor delay must be <= 0.5 s, got {self.sensor_delay_s!r}")
        if not (math.isfinite(self.ts_s) and self.ts_s > 0):
            raise ParameterError(f"sampling time must be > 0 s, got {self.ts_s!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ParameterError(f"duration must be > 0 s, got {self.duration_s!r}")
        if self.duration_s / self.ts_s > 5e7:
            raise ParameterError("more than 5e7 samples: shorten the duration or raise the sampling time")
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ParameterError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if self.disturbance not in ("paper", "zero", "constant", "file"):
            raise ParameterError(f"disturbance must be paper, zero, constant or file, got {self.disturbance!r}")
        if self.disturbance_unit not in ("torque", "acceleration", "channel"):
            raise ParameterError(
                f"disturbance unit must be torque, acceleration or channel, got {self.disturbance_unit!r}"
            )
        if self.disturbance == "file" and self.disturbance_file is None:
            raise ParameterError("disturbance 'file' needs a file (--disturbance-file)")
        for name in ("disturbance_value", "disturbance_scale", "knowledge_factor"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"{name} must be finite")
        for group, k in self.knowledge_groups:
            if group not in KNOWLEDGE_GROUPS or not (math.isfinite(k) and k > 0):
                raise ParameterError(
                    f"knowledge group {group!r} × {k!r}: groups {', '.join(KNOWLEDGE_GROUPS)}, factor > 0"
                )
        if self.knowledge_factor <= 0:
            raise ParameterError(f"knowledge factor must be > 0, got {self.knowledge_factor}")
        if any(not (s > 0) for s in self.saturation):
            raise ParameterError(f"saturation must be > 0 (inf = none), got {self.saturation!r}")

    @classmethod
    def from_param_set(cls, pset: ParamSet) -> Scenario:
        data = dict(pset.scenario)
        kw: dict[str, Any] = {
            "ts_s": pset.ts_s,
            "knowledge_factor": pset.knowledge_factor,
            "saturation": pset.limits.saturation,
            "d_hat_bound_rad_s2": pset.limits.d_hat_bound_rad_s2,
        }
        if "initial_euler_deg" in data:
            kw["initial_euler_rad"] = _vec3_deg("initial_euler_deg", data.pop("initial_euler_deg"))
        if "initial_rate_deg_s" in data:
            kw["initial_rate_rad_s"] = _vec3_deg("initial_rate_deg_s", data.pop("initial_rate_deg_s"))
        if "disturbance_file" in data:
            f = Path(data.pop("disturbance_file"))
            if not f.is_absolute() and pset.path is not None:
                f = pset.path.parent / f
            kw["disturbance_file"] = f
        for key in (
            "duration_s",
            "disturbance",
            "disturbance_value",
            "disturbance_unit",
            "disturbance_scale",
            "substeps",
            "divergence_deg",
            "omega_r_feedback",
            "noise_att_deg",
            "noise_rate_deg_s",
            "sensor_delay_s",
            "noise_seed",
        ):
            if key in data:
                kw[key] = data.pop(key)
        if data:
            raise ParameterError(f"scenario: unknown key(s) {', '.join(sorted(data))}")
        return cls(**kw)

    def with_overrides(self, **changes: Any) -> Scenario:
        """A copy with the given fields replaced (``None`` values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def believed(self, vehicle: VehicleParams) -> VehicleParams:
        """The vehicle the controller believes in: knowledge_factor × every value, then each group's factor."""
        v = vehicle.scaled(self.knowledge_factor)
        changes: dict[str, Any] = {}
        for group, k in self.knowledge_groups:
            for name in KNOWLEDGE_GROUPS[group]:
                x = getattr(v, name)
                changes[name] = tuple(e * k for e in x) if isinstance(x, tuple) else x * k
        return replace(v, **changes) if changes else v

    def profile(self) -> Profile:
        s = self.disturbance_scale
        if self.disturbance == "paper":
            return paper_profile(scale=s)
        if self.disturbance == "zero":
            return zero_profile
        if self.disturbance == "constant":
            return constant_profile(self.disturbance_value * s, start_s=5.0)
        assert self.disturbance_file is not None
        return file_profile(self.disturbance_file, scale=s)

    @property
    def n_samples(self) -> int:
        return round(self.duration_s / self.ts_s) + 1

    def summary(self) -> dict[str, Any]:
        def lim(v: Vec3) -> list[float | None]:
            return [None if math.isinf(x) else x for x in v]

        return {
            "ts_s": self.ts_s,
            "duration_s": self.duration_s,
            "initial_euler_deg": [math.degrees(x) for x in self.initial_euler_rad],
            "initial_rate_deg_s": [math.degrees(x) for x in self.initial_rate_rad_s],
            "disturbance": self.disturbance,
            "disturbance_unit": self.disturbance_unit,
            "disturbance_scale": self.disturbance_scale,
            "disturbance_value": self.disturbance_value if self.disturbance == "constant" else None,
            "disturbance_file": str(self.disturbance_file) if self.disturbance_file else None,
            "knowledge_factor": self.knowledge_factor,
            "saturation": lim(self.saturation),
            "d_hat_bound_rad_s2": lim(self.d_hat_bound_rad_s2),
            "substeps": self.substeps,
            "omega_r_feedback": self.omega_r_feedback,
            "sensor": {
                "noise_att_deg": self.noise_att_deg,
                "noise_rate_deg_s": self.noise_rate_deg_s,
                "delay_s": self.sensor_delay_s,
                "seed": self.noise_seed,
            },
        }

"""Parameter sets: the TOML files in ``params/``, loaded into typed, frozen, validated objects.

A parameter file has these tables (see params/paper.toml for a commented example):

* ``[vehicle]``    the true vehicle (Table I); the plant simulates it.
* ``[controller]`` ``knowledge_factor`` — the controller's model is this fraction of every true
                   value (Sec. VI: 0.8) —, ``ts_s``, the sampling time to run at, and
                   ``bumpless_start`` (preload the integrator from the first measurement).
* ``[design]``     :class:`~offboard.control.design.DesignSpec`, coefficients or poles.
* ``[limits]``     ``saturation`` per channel (N, N, N·m; 0 = none) and ``d_hat_bound_rad_s2``.
* ``[scenario]``   the offline experiment (read by :mod:`offboard.sim.scenario`).
* ``[interpretation]`` free text: which reading of the paper the set uses, and why.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.control.design import ControllerDesign, DesignSpec, design_controller, rediscretize
from offboard.control.errors import ControlError, ParameterError
from offboard.control.model import Vec3
from offboard.control.vehicle import VehicleParams

__all__ = ["PARAMS_DIR", "LimitsConfig", "ParamSet", "load_param_set", "resolve_param_path"]

PARAMS_DIR = Path(__file__).resolve().parents[2] / "params"


def _vec3_limit(name: str, value: Any) -> Vec3:
    vals = value if isinstance(value, list | tuple) else [value, value, value]
    if len(vals) != 3:
        raise ParameterError(f"limits.{name} needs one value or three, got {value!r}")
    out: list[float] = []
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or v < 0:
            raise ParameterError(f"limits.{name} must be >= 0 (0 = no limit), got {value!r}")
        out.append(math.inf if v == 0 else float(v))
    return (out[0], out[1], out[2])


@dataclass(frozen=True, kw_only=True, slots=True)
class LimitsConfig:
    """Channel saturation (u2, u3 in N; u4 in N·m; inf = none) and the bound on |d̂| (rad/s²)."""

    saturation: Vec3 = (math.inf, math.inf, math.inf)
    d_hat_bound_rad_s2: Vec3 = (math.inf, math.inf, math.inf)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> LimitsConfig:
        data = dict(data)
        sat = _vec3_limit("saturation", data.pop("saturation", 0))
        bound = _vec3_limit("d_hat_bound_rad_s2", data.pop("d_hat_bound_rad_s2", 0))
        if data:
            raise ParameterError(f"limits: unknown key(s) {', '.join(sorted(data))}")
        return cls(saturation=sat, d_hat_bound_rad_s2=bound)


@dataclass(frozen=True, kw_only=True, slots=True)
class ParamSet:
    """One parameter file, validated."""

    name: str
    description: str
    path: Path | None
    vehicle: VehicleParams
    knowledge_factor: float
    ts_s: float
    bumpless_start: bool
    design_spec: DesignSpec
    limits: LimitsConfig
    scenario: Mapping[str, Any] = field(default_factory=dict)
    interpretation: Mapping[str, Any] = field(default_factory=dict)

    @property
    def controller_vehicle(self) -> VehicleParams:
        """The vehicle the controller believes in (knowledge_factor × true values)."""
        return self.vehicle.scaled(self.knowledge_factor)

    def design_at(self, ts_s: float | None = None) -> ControllerDesign:
        """The design carried to ``ts_s`` (default: this set's ``ts_s``) and checked."""
        return design_controller(rediscretize(self.design_spec, ts_s or self.ts_s))


def resolve_param_path(name_or_path: str | Path) -> Path:
    """A path as given, or the name of a shipped set (``paper`` → params/paper.toml)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    shipped = PARAMS_DIR / f"{name_or_path}.toml"
    if shipped.exists():
        return shipped
    names = ", ".join(sorted(x.stem for x in PARAMS_DIR.glob("*.toml")))
    raise ParameterError(f"no parameter file {str(name_or_path)!r} (shipped sets: {names})")


def load_param_set(name_or_path: str | Path) -> ParamSet:
    """Read and validate a parameter file; errors name the file and the offending key."""
    path = resolve_param_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return parse_param_set(raw, path)
    except ControlError as exc:
        raise type(exc)(f"{path}: {exc}") from None


def parse_param_set(raw: Mapping[str, Any], path: Path | None = None) -> ParamSet:
    known = {"name", "description", "vehicle", "controller", "design", "limits", "scenario", "interpretation"}
    unknown = set(raw) - known
    if unknown:
        raise ParameterError(f"unknown table(s) or key(s): {', '.join(sorted(unknown))}")
    if "design" not in raw:
        raise ParameterError("missing [design] table")
    vehicle = VehicleParams.from_mapping(raw.get("vehicle", {}))
    ctl = dict(raw.get("controller", {}))
    knowledge = ctl.pop("knowledge_factor", 1.0)
    spec = DesignSpec.from_mapping(raw["design"])
    ts = ctl.pop("ts_s", spec.ts_s)
    bumpless = ctl.pop("bumpless_start", False)
    if not isinstance(bumpless, bool):
        raise ParameterError(f"controller.bumpless_start must be true or false, got {bumpless!r}")
    if ctl:
        raise ParameterError(f"controller: unknown key(s) {', '.join(sorted(ctl))}")
    if isinstance(ts, bool) or not isinstance(ts, int | float) or not (math.isfinite(ts) and ts > 0):
        raise ParameterError(f"controller.ts_s must be a sampling time > 0 s, got {ts!r}")
    if (
        isinstance(knowledge, bool)
        or not isinstance(knowledge, int | float)
        or not (math.isfinite(knowledge) and knowledge > 0)
    ):
        raise ParameterError(f"controller.knowledge_factor must be > 0, got {knowledge!r}")
    pset = ParamSet(
        name=str(raw.get("name", path.stem if path else "unnamed")),
        description=str(raw.get("description", "")),
        path=path,
        vehicle=vehicle,
        knowledge_factor=float(knowledge),
        ts_s=float(ts),
        bumpless_start=bumpless,
        design_spec=spec,
        limits=LimitsConfig.from_mapping(raw.get("limits", {})),
        scenario=dict(raw.get("scenario", {})),
        interpretation=dict(raw.get("interpretation", {})),
    )
    pset.design_at()  # refuse an unusable design at load time
    return pset

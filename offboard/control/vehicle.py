"""Vehicle parameters of the quadrotor (paper Table I), as a typed, frozen, validated object."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from offboard.control.errors import ParameterError

__all__ = ["VehicleParams"]


@dataclass(frozen=True, kw_only=True, slots=True)
class VehicleParams:
    """Physical parameters of the rigid-body quadrotor, eqs. (2)–(7), Table I.

    Units are SI. Table I writes the inertias as N·s²/rad, which is kg·m² per radian.
    """

    m_kg: float = 2.0
    ix_kg_m2: float = 1.25
    iy_kg_m2: float = 1.25
    iz_kg_m2: float = 2.2
    k_trans_n_s_m: tuple[float, float, float] = (0.01, 0.01, 0.01)  # K1..K3, eqs. (2)-(4)
    k_rot: tuple[float, float, float] = (0.012, 0.012, 0.012)  # K4..K6, eqs. (5)-(7)
    l_m: float = 0.2  # rotor-to-centre distance (lever arm of u2, u3)
    jr_kg_m2: float = 0.2  # rotor inertia J_r (gyroscopic term)
    b_lift: float = 5.0  # F_j = b Ω_j²
    d_drag: float = 2.0  # yaw moment scale: u4 = (d/b)(F2 + F4 − F1 − F3)
    g_m_s2: float = 9.8

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if not isinstance(v, int | float) or not math.isfinite(v):
                    raise ParameterError(f"vehicle.{f.name} must be a finite number, got {value!r}")
                if f.name.startswith("k_"):
                    if v < 0:
                        raise ParameterError(f"vehicle.{f.name} must be >= 0, got {value!r}")
                elif v <= 0:
                    raise ParameterError(f"vehicle.{f.name} must be > 0, got {value!r}")
            if isinstance(value, tuple) and len(value) != 3:
                raise ParameterError(f"vehicle.{f.name} needs 3 values, got {len(value)}")

    @property
    def inertia_kg_m2(self) -> tuple[float, float, float]:
        return (self.ix_kg_m2, self.iy_kg_m2, self.iz_kg_m2)

    @property
    def moment_arm_m(self) -> tuple[float, float, float]:
        """Moment produced per unit of channel input u2, u3, u4 (eqs. 5–7: l·u2, l·u3, u4)."""
        return (self.l_m, self.l_m, 1.0)

    def scaled(self, factor: float) -> VehicleParams:
        """Every value times ``factor``: the paper's "controller knows 80 % of all parameters".

        g is scaled too (Table I lists it); it does not enter the attitude law.
        """
        if not (math.isfinite(factor) and factor > 0):
            raise ParameterError(f"knowledge factor must be a finite number > 0, got {factor!r}")
        changes: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            changes[f.name] = tuple(x * factor for x in v) if isinstance(v, tuple) else v * factor
        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> VehicleParams:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ParameterError(f"unknown vehicle parameter(s): {', '.join(sorted(unknown))}")
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            kwargs[key] = tuple(float(x) for x in value) if isinstance(value, list) else value
        return cls(**kwargs)

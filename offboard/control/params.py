"""Parameter sets: the TOML files in ``params/``, loaded into typed, frozen, validated objects.

A parameter file has these tables (see params/paper.toml for a commented example):

* ``[vehicle]``    the true vehicle (Table I); the plant simulates it.
* ``[controller]`` ``knowledge_factor`` — the controller's model is this fraction of every true
                   value (Sec. VI: 0.8) —, ``ts_s``, the sampling time to run at, and
                   ``bumpless_start`` (preload the integrator from the first measurement) and
                   ``attitude_filter_s``, the complementary filter on the measured attitude (0 = off; D14),
                   ``rate_bias``, whether that filter learns the reported rates' bias (default true), and
                   ``ndo_residual``, what the NDO compares with its prediction: ``"angle"`` (default: the new
                   angle and rate, D1) or ``"rate"`` (the new rate alone, D22; ArduCopter's rates presets).
* ``[design]``     :class:`~offboard.control.design.DesignSpec`, coefficients or poles, for every axis;
                   ``[design.yaw]`` overrides any of its keys for yaw alone (D16).
* ``[limits]``     ``saturation`` per channel (N, N, N·m; 0 = none) and ``d_hat_bound_rad_s2``.
* ``[scenario]``   the offline experiment (read by :mod:`offboard.experiments.scenario`).
* ``[inner_loop]`` the autopilot's loops under ``rates`` / ``attitude`` output (:class:`InnerLoopConfig`).
* ``[interpretation]`` free text: which reading of the paper the set uses, and why.
* ``[identification]`` the record `offboard identify` leaves (fits, quality, date, the design chosen); the
                   identified gains set the P baseline's (`--law p`), nothing else reads it.
* ``[tuned]``      live-tuned values `offboard run` keeps (applied only with ``--resume-params``).
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from offboard.control.autodesign import NDO_RATIO_RANGE
from offboard.control.controller import NDO_RESIDUALS, NdoResidual
from offboard.control.design import AxisDesigns, DesignSpec, design_controller, rediscretize
from offboard.control.errors import ControlError, ParameterError
from offboard.control.model import Vec3
from offboard.control.vehicle import VehicleParams

__all__ = [
    "InnerLoopConfig",
    "LimitsConfig",
    "ParamSet",
    "is_shipped",
    "load_param_set",
    "resolve_param_path",
    "shipped_sets",
]

_PRESETS_PACKAGE = "offboard.params"  # params/ at the top level, installed as this package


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


def _positive(table: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise ParameterError(f"{table}.{key} must be a finite number > 0, got {value!r}")
    return float(value)


# The bundled plant's inner loops (SIM_RATE_P = 20 → τ = 0.05 s; SIM_ATT_P = 6 over it).
_TAU_S = 0.05
_OMEGA_N = math.sqrt(6.0 / _TAU_S)
_ZETA = 1.0 / (2.0 * _TAU_S * _OMEGA_N)
_RATE_LIMIT = 2.0  # rad/s: below PX4's MC_*RATE_MAX (220°/s) and SIM_RATE_MAX (3.5)
_TILT_LIMIT = math.radians(35.0)


def _per_axis(table: str, key: str, value: Any) -> Vec3:
    """One positive value for all three axes, or a list of three (roll, pitch, yaw)."""
    values = value if isinstance(value, list) else [value] * 3
    if len(values) != 3:
        raise ParameterError(f"{table}.{key} needs one value or three (roll, pitch, yaw), got {value!r}")
    v = [_positive(table, key, x) for x in values]
    return (v[0], v[1], v[2])


@dataclass(frozen=True, kw_only=True, slots=True)
class InnerLoopConfig:
    """The autopilot's loops under the controller in ``rates`` / ``attitude`` output (``[inner_loop]``).

    * rates: Ξ̈ = (u − Ξ̇)/τ per axis (``tau_s``, one value or three);
    * attitude: Ξ̈ = ω_n²(u − Ξ) − 2ζω_n Ξ̇ (``omega_n_rad_s``, ``zeta``, one value or three; or
      ``att_gain`` K_a for a P attitude loop over the rate loop: ω_n² = K_a/τ, 2ζω_n = 1/τ per axis).

    Defaults are the bundled plant's (1/SIM_RATE_P = 0.05 s, SIM_ATT_P = 6); the identification
    issue measures them on real autopilots. ``output`` is the mode the design is made for.
    """

    output: str | None = None
    tau_s: Vec3 = (_TAU_S, _TAU_S, _TAU_S)
    omega_n_rad_s: Vec3 = (_OMEGA_N, _OMEGA_N, _OMEGA_N)
    zeta: Vec3 = (_ZETA, _ZETA, _ZETA)
    rate_limit_rad_s: float = _RATE_LIMIT
    tilt_limit_rad: float = _TILT_LIMIT
    delay_s: float = 0.0  # from our command to the loop below acting on it: the predictor's delay
    yaw_delay_s: float | None = None  # yaw's, where it differs (PX4: 100+ ms against 36 ms for roll)
    rate_gain: Vec3 = (1.0, 1.0, 1.0)  # rates output: the rate loop answers K·u (identified; ArduCopter yaw 1.5)

    @property
    def delays_s(self) -> Vec3:
        """The predictor's delay per axis (roll, pitch, yaw), s."""
        yaw = self.delay_s if self.yaw_delay_s is None else self.yaw_delay_s
        return (self.delay_s, self.delay_s, yaw)

    def delay_samples(self, ts_s: float) -> tuple[int, int, int]:
        """The delay per axis in whole samples at sampling time ``ts_s`` (what the controller's predictor assumes)."""
        d = self.delays_s
        return (round(d[0] / ts_s), round(d[1] / ts_s), round(d[2] / ts_s))

    @classmethod
    def from_tau_and_gain(cls, tau_s: float, att_gain: float, **kw: Any) -> InnerLoopConfig:
        wn = math.sqrt(att_gain / tau_s)
        z = 1.0 / (2.0 * tau_s * wn)
        return cls(tau_s=(tau_s, tau_s, tau_s), omega_n_rad_s=(wn, wn, wn), zeta=(z, z, z), **kw)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> InnerLoopConfig:
        t = "inner_loop"
        data = dict(data)
        output = data.pop("output", None)
        if output is not None and output not in ("rates", "attitude", "actuator"):
            raise ParameterError(f"{t}.output must be rates, attitude or actuator, got {output!r}")
        tau = _per_axis(t, "tau_s", data.pop("tau_s", _TAU_S))
        gain = data.pop("att_gain", None)
        wn = data.pop("omega_n_rad_s", None)
        zeta = data.pop("zeta", None)
        if gain is not None and (wn is not None or zeta is not None):
            raise ParameterError(f"{t}: give att_gain or omega_n_rad_s + zeta, not both")
        if gain is not None:
            k = _per_axis(t, "att_gain", gain)
            wn_l = [math.sqrt(k[i] / tau[i]) for i in range(3)]
            zeta_l = [1.0 / (2.0 * tau[i] * wn_l[i]) for i in range(3)]
            wn_f: Vec3 = (wn_l[0], wn_l[1], wn_l[2])
            zeta_f: Vec3 = (zeta_l[0], zeta_l[1], zeta_l[2])
        else:
            wn_f = _per_axis(t, "omega_n_rad_s", wn if wn is not None else _OMEGA_N)
            zeta_f = _per_axis(t, "zeta", zeta if zeta is not None else _ZETA)
        rate_lim = _positive(t, "rate_limit_rad_s", data.pop("rate_limit_rad_s", _RATE_LIMIT))
        tilt_deg = _positive(t, "tilt_limit_deg", data.pop("tilt_limit_deg", math.degrees(_TILT_LIMIT)))
        if tilt_deg >= 80.0:
            raise ParameterError(f"{t}.tilt_limit_deg must be < 80, got {tilt_deg!r}")
        rate_gain = _per_axis(t, "rate_gain", data.pop("rate_gain", 1.0))
        if not all(0.2 <= k <= 5.0 for k in rate_gain):
            raise ParameterError(f"{t}.rate_gain must be in [0.2, 5], got {list(rate_gain)!r}")
        delay = data.pop("delay_s", 0.0)
        yaw_delay = data.pop("yaw_delay_s", None)
        for key, d in (("delay_s", delay), ("yaw_delay_s", 0.0 if yaw_delay is None else yaw_delay)):
            if isinstance(d, bool) or not isinstance(d, int | float) or not 0.0 <= d <= 0.5:
                raise ParameterError(f"{t}.{key} must be in [0, 0.5] s, got {d!r}")
        if data:
            raise ParameterError(f"{t}: unknown key(s) {', '.join(sorted(data))}")
        return cls(
            output=output,
            tau_s=tau,
            omega_n_rad_s=wn_f,
            zeta=zeta_f,
            rate_limit_rad_s=rate_lim,
            tilt_limit_rad=math.radians(tilt_deg),
            delay_s=float(delay),
            yaw_delay_s=None if yaw_delay is None else float(yaw_delay),
            rate_gain=rate_gain,
        )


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
    design_spec: DesignSpec  # every axis', or roll's and pitch's where yaw has its own
    limits: LimitsConfig
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    attitude_filter_s: float = 0.0  # complementary filter on the measured attitude, s (0 = off; D14)
    rate_bias: bool = True  # that filter learns the reported rates' bias ([controller] rate_bias; D14)
    ndo_residual: NdoResidual = "angle"  # what the NDO compares: new angle and rate (D1) or rate alone (D22)
    scenario: Mapping[str, Any] = field(default_factory=dict)
    interpretation: Mapping[str, Any] = field(default_factory=dict)
    yaw_design_spec: DesignSpec | None = None  # ``[design.yaw]``: yaw's own design (D16)
    identification: Mapping[str, Any] = field(default_factory=dict)  # identify's record (the P law reads gains)
    ndo_ratio_max: float | None = None  # ``[identify] ndo_ratio_max``: the cap identify keeps on this base (D20)

    @property
    def controller_vehicle(self) -> VehicleParams:
        """The vehicle the controller believes in (knowledge_factor × true values)."""
        return self.vehicle.scaled(self.knowledge_factor)

    def design_at(self, ts_s: float | None = None) -> AxisDesigns:
        """The design of each axis carried to ``ts_s`` (default: this set's ``ts_s``) and checked."""
        ts = ts_s or self.ts_s
        tilt = design_controller(rediscretize(self.design_spec, ts))
        if self.yaw_design_spec is None:
            return AxisDesigns.uniform(tilt)
        try:
            yaw = design_controller(rediscretize(self.yaw_design_spec, ts))
        except ControlError as exc:
            raise type(exc)(f"design.yaw: {exc}") from None
        return AxisDesigns(tilt, tilt, yaw)


def _presets() -> Traversable:
    """The installed presets (a wheel: package data), else params/ of the source tree this runs from.

    (In a checkout, ``offboard`` is imported from the tree itself, where params/ sits beside it
    rather than inside it; the wheel maps it into the package.)
    """
    try:
        return importlib.resources.files(_PRESETS_PACKAGE)
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "params"


def is_shipped(path: Path | None) -> bool:
    """Whether ``path`` is one of the shipped preset files (never to be written)."""
    if path is None:
        return False
    try:
        return Path(str(path)).resolve().parent == Path(str(_presets())).resolve()
    except OSError:
        return False


def shipped_sets() -> list[str]:
    """Names of the parameter sets shipped with the package (``paper``, ``flyable``, …)."""
    return sorted(p.name[:-5] for p in _presets().iterdir() if p.name.endswith(".toml"))


def resolve_param_path(name_or_path: str | Path) -> Path | Traversable:
    """The shipped set of that name (``paper`` → the installed paper.toml), else the file at that path.

    A shipped name always means the shipped set, so a file called ``paper`` in the working
    directory cannot shadow it; give ``./paper`` (or a name ending in .toml) for a file.
    """
    text = str(name_or_path)
    if isinstance(name_or_path, str) and text in shipped_sets():
        return _presets() / f"{text}.toml"
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.exists():
        raise ParameterError(f"{p} is not a file")
    raise ParameterError(f"no parameter file {text!r} (shipped sets: {', '.join(shipped_sets())})")


def load_param_set(name_or_path: str | Path) -> ParamSet:
    """Read and validate a parameter file; errors name the file and the offending key."""
    src = resolve_param_path(name_or_path)
    path = src if isinstance(src, Path) else Path(str(src))
    try:
        raw = tomllib.loads(src.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ParameterError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return parse_param_set(raw, path)
    except ControlError as exc:
        raise type(exc)(f"{path}: {exc}") from None


_POLE_FORM = frozenset({"model_poles_rad_s", "closed_loop_poles_rad_s", "ndo_pole_rad_s", "rho1"})
_COEFF_FORM = frozenset({"rho", "closed_loop_den", "ndo_gain", "closed_loop_numerator"})


def _yaw_spec(base: Mapping[str, Any], override: Any) -> DesignSpec:
    """``[design.yaw]``: the base design with the keys yaw gives replaced. A key of the other form (poles for a
    coefficient base, or the reverse) drops the base's form entirely: yaw then states its own design whole."""
    if not isinstance(override, Mapping):
        raise ParameterError("design.yaw must be a table ([design.yaw])")
    merged = dict(base)
    if _POLE_FORM & set(override) and not _POLE_FORM & set(base):
        merged = {k: v for k, v in merged.items() if k not in _COEFF_FORM}
    elif _COEFF_FORM & set(override) and not _COEFF_FORM & set(base):
        merged = {k: v for k, v in merged.items() if k not in _POLE_FORM}
    merged.update(override)
    try:
        return DesignSpec.from_mapping(merged)
    except ControlError as exc:
        raise type(exc)(f"design.yaw: {str(exc).removeprefix('design: ').removeprefix('design.')}") from None


def parse_param_set(raw: Mapping[str, Any], path: Path | None = None) -> ParamSet:
    known = {
        "name", "description", "vehicle", "controller", "design", "limits", "inner_loop", "scenario",
        "interpretation", "identification", "tuned", "identify",
    }
    unknown = set(raw) - known
    if unknown:
        raise ParameterError(f"unknown table(s) or key(s): {', '.join(sorted(unknown))}")
    if "design" not in raw:
        raise ParameterError("missing [design] table")
    vehicle = VehicleParams.from_mapping(raw.get("vehicle", {}))
    ctl = dict(raw.get("controller", {}))
    knowledge = ctl.pop("knowledge_factor", 1.0)
    design_raw = dict(raw["design"])
    yaw_raw = design_raw.pop("yaw", None)
    spec = DesignSpec.from_mapping(design_raw)
    yaw_spec = None if yaw_raw is None else _yaw_spec(design_raw, yaw_raw)
    ts = ctl.pop("ts_s", spec.ts_s)
    bumpless = ctl.pop("bumpless_start", False)
    att_filter = ctl.pop("attitude_filter_s", 0.0)
    if isinstance(att_filter, bool) or not isinstance(att_filter, int | float) or not (
        math.isfinite(att_filter) and att_filter >= 0
    ):
        raise ParameterError(f"controller.attitude_filter_s must be a time constant >= 0 s (0 = off), "
                             f"got {att_filter!r}")
    rate_bias = ctl.pop("rate_bias", True)
    for key, flag in (("bumpless_start", bumpless), ("rate_bias", rate_bias)):
        if not isinstance(flag, bool):
            raise ParameterError(f"controller.{key} must be true or false, got {flag!r}")
    residual = ctl.pop("ndo_residual", "angle")
    if residual not in NDO_RESIDUALS:
        raise ParameterError(f"controller.ndo_residual must be one of {', '.join(NDO_RESIDUALS)} (D22), "
                             f"got {residual!r}")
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
    ident_cfg = dict(raw.get("identify", {}))
    ratio_max = ident_cfg.pop("ndo_ratio_max", None)
    if ident_cfg:
        raise ParameterError(f"identify: unknown key(s) {', '.join(sorted(ident_cfg))}")
    lo, hi = NDO_RATIO_RANGE
    if ratio_max is not None and (isinstance(ratio_max, bool) or not isinstance(ratio_max, int | float)
                                  or not (math.isfinite(ratio_max) and lo <= ratio_max <= hi)):
        raise ParameterError(f"identify.ndo_ratio_max must be an NDO ratio in [{lo:g}, {hi:g}], got {ratio_max!r}")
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
        inner_loop=InnerLoopConfig.from_mapping(raw.get("inner_loop", {})),
        attitude_filter_s=float(att_filter),
        rate_bias=rate_bias,
        ndo_residual=residual,
        scenario=dict(raw.get("scenario", {})),
        interpretation=dict(raw.get("interpretation", {})),
        yaw_design_spec=yaw_spec,
        identification=dict(raw.get("identification", {})),
        ndo_ratio_max=None if ratio_max is None else float(ratio_max),
    )
    pset.design_at()  # refuse an unusable design at load time
    return pset

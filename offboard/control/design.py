"""Controller design: linear model (eqs. 25–26), pre-controller (eqs. 27–29), NDO gain, and the checks.

A :class:`DesignSpec` is what a user writes (coefficients at a design sampling time, or
continuous-time poles). :func:`design_controller` turns it into a :class:`ControllerDesign`
— the pre-controller in the partial-fraction form the runtime filter uses, the closed-loop
poles actually obtained, and the NDO error pole — or refuses it with a :class:`DesignError`.

Decisions (see docs/paper-decisions.md):

* The linearized model carries an explicit numerator ``b0``:
  ``G(z) = b0 / (ρ1 z² + ρ2 z + ρ3)``. The law (24) then reads
  ``u = (b0·v − ρ1(f + d̂) − ρ2 x2 − ρ3 x1)/(g ρ1)``. ``b0 = 1`` is eq. (24)/(26) as printed;
  ``b0 = ρ1 + ρ2 + ρ3`` is Sec. VI's "ρ0 = 0.0198, unity static gain".
* ``precontroller = "matched"`` derives G_P from eq. (27) for the G actually in the loop, so
  the closed loop is exactly ``N_C / D_C``. ``"printed"`` uses eq. (29) literally (designed for
  b0 = 1, with ρ1 in its denominator); with b0 ≠ 1 the closed-loop poles then move, and the
  design reports where they went.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from offboard.control.errors import DesignError, ParameterError
from offboard.control.notch import notch_coefficients
from offboard.control.stability import jury_stable, map_pole, quadratic_roots

__all__ = [
    "AXIS_NAMES",
    "AxisDesigns",
    "ControllerDesign",
    "DesignSpec",
    "PreControllerForm",
    "design_controller",
    "rediscretize",
]

PreControllerForm = Literal["matched", "printed"]
AXIS_NAMES = ("roll", "pitch", "yaw")

_ROOT_TOL = 1e-9


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"design.{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True, kw_only=True, slots=True)
class DesignSpec:
    """The paper's design parameters, stated at the sampling time ``ts_s``.

    ``rho`` = (ρ1, ρ2, ρ3) of eqs. (24)–(26); ``closed_loop_den`` = (α1, α2) of eq. (28);
    ``closed_loop_numerator`` = N_C (None: the offset-free choice N_C = 1 + α1 + α2, Sec. V);
    ``model_numerator`` = b0 of G(z) = b0/(ρ1 z² + ρ2 z + ρ3); ``ndo_gain`` = L of eqs. (13)–(14);
    ``ndo_notch_hz`` / ``ndo_notch_bw_hz``: a notch on the d̂ the law uses (0 = none; D21, :mod:`.notch`).
    """

    ts_s: float
    rho: tuple[float, float, float]
    closed_loop_den: tuple[float, float]
    ndo_gain: float
    model_numerator: float = 1.0
    closed_loop_numerator: float | None = None
    precontroller: PreControllerForm = "matched"
    ndo_notch_hz: float = 0.0
    ndo_notch_bw_hz: float = 0.0

    def __post_init__(self) -> None:
        ts = _finite("ts_s", self.ts_s)
        if ts <= 0:
            raise DesignError(f"sampling time must be > 0 s, got {self.ts_s!r}")
        if len(self.rho) != 3 or len(self.closed_loop_den) != 2:
            raise ParameterError("design.rho needs 3 values and design.closed_loop_den 2 values")
        for i, r in enumerate(self.rho):
            _finite(f"rho[{i}]", r)
        for i, a in enumerate(self.closed_loop_den):
            _finite(f"closed_loop_den[{i}]", a)
        _finite("ndo_gain", self.ndo_gain)
        _finite("model_numerator", self.model_numerator)
        if self.closed_loop_numerator is not None:
            _finite("closed_loop_numerator", self.closed_loop_numerator)
        if self.rho[0] == 0.0:
            raise DesignError("ρ1 = 0: eq. (26) requires ρ1 ≠ 0 (the law divides by g·ρ1)")
        if self.model_numerator == 0.0:
            raise DesignError("model numerator b0 = 0: the new input v would have no effect")
        if self.precontroller not in ("matched", "printed"):
            raise ParameterError(f"design.precontroller must be 'matched' or 'printed', got {self.precontroller!r}")
        if self.ndo_notch_hz != 0.0:  # 0 = no notch, whatever the bandwidth (a GCS may set the bandwidth first)
            try:
                notch_coefficients(self.ndo_notch_hz, self.ndo_notch_bw_hz, ts)
            except DesignError as exc:
                raise DesignError(f"design.ndo_notch_hz / ndo_notch_bw_hz: {exc}") from None

    # -- alternative constructor ------------------------------------------------------------
    @classmethod
    def from_poles(
        cls,
        *,
        ts_s: float,
        model_poles_rad_s: Sequence[complex],
        closed_loop_poles_rad_s: Sequence[complex],
        ndo_pole_rad_s: float,
        rho1: float = 1.0,
        model_numerator: float | Literal["unity_dc"] = "unity_dc",
        precontroller: PreControllerForm = "matched",
        ndo_notch_hz: float = 0.0,
        ndo_notch_bw_hz: float = 0.0,
    ) -> DesignSpec:
        """A design from continuous-time pole locations (rad/s), discretized with z = e^{sT}."""
        ts = _finite("ts_s", ts_s)
        if ts <= 0:
            raise DesignError(f"sampling time must be > 0 s, got {ts_s!r}")
        a_m = _monic_from_s(model_poles_rad_s, ts, "model_poles_rad_s")
        d_c = _monic_from_s(closed_loop_poles_rad_s, ts, "closed_loop_poles_rad_s")
        lam = _finite("ndo_pole_rad_s", ndo_pole_rad_s)
        if lam >= 0:
            raise DesignError(f"NDO pole must be negative (stable), got {lam} rad/s")
        rho = (rho1, rho1 * a_m[1], rho1 * a_m[2])
        b0 = rho1 * (1 + a_m[1] + a_m[2]) if model_numerator == "unity_dc" else float(model_numerator)
        return cls(
            ts_s=ts,
            rho=rho,
            closed_loop_den=(d_c[1], d_c[2]),
            ndo_gain=1.0 - math.exp(lam * ts),
            model_numerator=b0,
            precontroller=precontroller,
            ndo_notch_hz=float(ndo_notch_hz),
            ndo_notch_bw_hz=float(ndo_notch_bw_hz),
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> DesignSpec:
        """Build from a ``[design]`` table: either coefficients or continuous-time poles."""
        data = dict(data)
        try:
            if "model_poles_rad_s" in data:
                b0: Any = data.pop("model_numerator", "unity_dc")
                spec = cls.from_poles(
                    ts_s=data.pop("ts_s"),
                    model_poles_rad_s=[_complex(p) for p in data.pop("model_poles_rad_s")],
                    closed_loop_poles_rad_s=[_complex(p) for p in data.pop("closed_loop_poles_rad_s")],
                    ndo_pole_rad_s=data.pop("ndo_pole_rad_s"),
                    rho1=data.pop("rho1", 1.0),
                    model_numerator=b0,
                    precontroller=data.pop("precontroller", "matched"),
                    ndo_notch_hz=data.pop("ndo_notch_hz", 0.0),
                    ndo_notch_bw_hz=data.pop("ndo_notch_bw_hz", 0.0),
                )
            else:
                b0 = data.pop("model_numerator", 1.0)
                rho = tuple(float(x) for x in data.pop("rho"))
                if b0 == "unity_dc":
                    b0 = sum(rho)
                spec = cls(
                    ts_s=data.pop("ts_s"),
                    rho=rho,  # type: ignore[arg-type]
                    closed_loop_den=tuple(float(x) for x in data.pop("closed_loop_den")),  # type: ignore[arg-type]
                    ndo_gain=data.pop("ndo_gain"),
                    model_numerator=b0,
                    closed_loop_numerator=data.pop("closed_loop_numerator", None),
                    precontroller=data.pop("precontroller", "matched"),
                    ndo_notch_hz=float(data.pop("ndo_notch_hz", 0.0)),
                    ndo_notch_bw_hz=float(data.pop("ndo_notch_bw_hz", 0.0)),
                )
        except KeyError as exc:
            raise ParameterError(f"design: missing key {exc.args[0]!r}") from None
        if data:
            raise ParameterError(f"design: unknown key(s) {', '.join(sorted(data))}")
        return spec

    @property
    def model_den_monic(self) -> tuple[float, float, float]:
        """A(z) = z² + (ρ2/ρ1) z + ρ3/ρ1: the denominator of eq. (26)."""
        r1, r2, r3 = self.rho
        return (1.0, r2 / r1, r3 / r1)

    @property
    def n_c(self) -> float:
        """Closed-loop numerator N_C (Sec. V): D_C(1) unless given explicitly."""
        if self.closed_loop_numerator is not None:
            return self.closed_loop_numerator
        a1, a2 = self.closed_loop_den
        return 1.0 + a1 + a2


def _complex(p: Any) -> complex:
    if isinstance(p, list | tuple):
        if len(p) != 2:
            raise ParameterError(f"a complex pole is written [re, im], got {p!r}")
        return complex(float(p[0]), float(p[1]))
    return complex(float(p), 0.0)


def _monic_from_s(poles: Sequence[complex], ts: float, name: str) -> tuple[float, float, float]:
    if len(poles) != 2:
        raise ParameterError(f"design.{name} needs exactly 2 poles, got {len(poles)}")
    zs = [complex(np.exp(complex(p) * ts)) for p in poles]
    coeffs = np.poly(zs)
    if np.max(np.abs(coeffs.imag)) > 1e-9:
        raise ParameterError(f"design.{name}: complex poles must come in conjugate pairs, got {poles!r}")
    c = coeffs.real
    return (1.0, float(c[1]), float(c[2]))


@dataclass(frozen=True, slots=True)
class ControllerDesign:
    """A validated design, ready for the runtime (all at ``spec.ts_s``).

    Pre-controller (eq. 27/29) in partial fractions:
    ``G_P(z) = K·[1 + c_int/(z − 1) + c_pole/(z − p)]``.
    """

    spec: DesignSpec
    precontroller_gain: float  # K
    precontroller_pole: float  # p = −(1 + α1) for the offset-free choice
    c_int: float
    c_pole: float
    precontroller_num: tuple[float, float, float]  # descending powers of z
    precontroller_den: tuple[float, float, float]
    closed_loop_char: tuple[float, float, float]  # characteristic polynomial actually obtained
    closed_loop_poles: tuple[complex, ...]
    model_poles: tuple[complex, ...]  # poles of A(z), cancelled by the pre-controller's zeros
    ndo_pole: float  # 1 − L, eq. (18)

    @property
    def ts_s(self) -> float:
        return self.spec.ts_s

    @property
    def closed_loop_tf(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Reference → output transfer function G_C = N/D of the linearized loop."""
        r1 = self.spec.rho[0]
        gain = self.precontroller_gain * self.spec.model_numerator / r1
        return ((gain,), self.closed_loop_char)

    def summary(self) -> dict[str, Any]:
        """The design as plain data, for reports and logs."""

        def fmt(zs: Sequence[complex]) -> list[float | list[float]]:
            return [z.real if abs(z.imag) < 1e-12 else [z.real, z.imag] for z in zs]

        ts = self.ts_s
        notch = ({"ndo_notch_hz": self.spec.ndo_notch_hz, "ndo_notch_bw_hz": self.spec.ndo_notch_bw_hz}
                 if self.spec.ndo_notch_hz else {})
        return {
            "ts_s": ts,
            "rho": list(self.spec.rho),
            "model_numerator": self.spec.model_numerator,
            "closed_loop_den_designed": [1.0, *self.spec.closed_loop_den],
            "closed_loop_char_obtained": list(self.closed_loop_char),
            "closed_loop_poles": fmt(self.closed_loop_poles),
            "closed_loop_time_constants_s": [
                (-ts / math.log(abs(z))) if 0 < abs(z) < 1 else None for z in self.closed_loop_poles
            ],
            "model_poles": fmt(self.model_poles),
            "precontroller_num": list(self.precontroller_num),
            "precontroller_den": list(self.precontroller_den),
            "precontroller_form": self.spec.precontroller,
            "ndo_gain": self.spec.ndo_gain,
            "ndo_pole": self.ndo_pole,
            **notch,
        }


def design_controller(spec: DesignSpec) -> ControllerDesign:
    """Derive the pre-controller (eq. 27, or eq. 29 as printed) and check the design.

    Refuses (DesignError) a design whose
    * closed loop ``(z − 1)(z − p) + K·b0/ρ1`` is not Jury-stable,
    * cancelled model poles (roots of A(z), hidden modes of the loop) are not Jury-stable,
    * pre-controller has no integrator at z = 1 (not offset-free, N_C ≠ D_C(1)),
    * NDO error dynamics e(k+1) = (1 − L) e(k) (eq. 18) are not contracting: |1 − L| ≥ 1.
    """
    r1, _r2, _r3 = spec.rho
    a1, a2 = spec.closed_loop_den
    n_c = spec.n_c
    a_m = spec.model_den_monic
    d_c = (1.0, a1, a2)

    if abs(1.0 - spec.ndo_gain) >= 1.0:
        raise DesignError(
            f"NDO gain L = {spec.ndo_gain}: the estimation error contracts by (1 − L) per step "
            "(eq. 18), so 0 < L < 2 is required"
        )
    if not jury_stable(a_m):
        raise DesignError(
            f"model denominator A(z) = z² + {a_m[1]:.6g} z + {a_m[2]:.6g} has roots outside the unit "
            "circle; the pre-controller cancels them, so the loop would be internally unstable"
        )
    if not jury_stable(d_c):
        raise DesignError(f"closed-loop denominator D_C(z) = z² + {a1:.6g} z + {a2:.6g} (eq. 28) is not stable")
    # Pre-controller denominator D_C(z) − N_C must contain the integrator (z − 1).
    den_at_1 = 1.0 + a1 + a2 - n_c
    if abs(den_at_1) > _ROOT_TOL * max(1.0, abs(n_c)):
        raise DesignError(
            f"not offset-free: N_C = {n_c:.6g} but D_C(1) = {1 + a1 + a2:.6g}; the pre-controller "
            "then has no integrator at z = 1 and constant errors remain (Sec. V requires N_C = D_C(1))"
        )
    pole = -(1.0 + a1)  # (z − 1)(z − p) = z² + α1 z − 1 − α1
    if abs(pole - 1.0) < 1e-12:
        raise DesignError("pre-controller would need a double integrator (α1 = −2); refused")

    b0 = spec.model_numerator
    gain = n_c * r1 / b0 if spec.precontroller == "matched" else n_c / r1
    a_at_1 = a_m[0] + a_m[1] + a_m[2]
    a_at_p = pole * pole + a_m[1] * pole + a_m[2]
    c_int = a_at_1 / (1.0 - pole)
    c_pole = a_at_p / (pole - 1.0)

    loop_gain = gain * b0 / r1
    char = (1.0, -(1.0 + pole), pole + loop_gain)
    if not jury_stable(char):
        roots = quadratic_roots(*char)
        raise DesignError(
            "the closed loop obtained is unstable: characteristic polynomial "
            f"z² + {char[1]:.6g} z + {char[2]:.6g}, poles {', '.join(f'{r:.5g}' for r in roots)}"
        )
    return ControllerDesign(
        spec=spec,
        precontroller_gain=gain,
        precontroller_pole=pole,
        c_int=c_int,
        c_pole=c_pole,
        precontroller_num=(gain * a_m[0], gain * a_m[1], gain * a_m[2]),
        precontroller_den=(1.0, -(1.0 + pole), pole),
        closed_loop_char=char,
        closed_loop_poles=quadratic_roots(*char),
        model_poles=quadratic_roots(*a_m),
        ndo_pole=1.0 - spec.ndo_gain,
    )


def rediscretize(spec: DesignSpec, ts_s: float) -> DesignSpec:
    """Carry a design to sampling time ``ts_s`` keeping its continuous-time poles (z = e^{sT}).

    Mapped: the roots of A(z) (the linearized model, hence the pre-controller's zeros), the
    roots of D_C(z) (the closed loop; the pre-controller's free pole p = −(1 + α1) follows from
    them, its integrator stays at z = 1), and the NDO error pole 1 − L. ρ1 is kept, and b0 is
    scaled so that the static gain of G(z) is unchanged. The pre-controller form is kept.
    """
    ts_new = _finite("ts_s", ts_s)
    if ts_new <= 0:
        raise DesignError(f"sampling time must be > 0 s, got {ts_s!r}")
    if ts_new == spec.ts_s:
        return spec

    def carry(monic: tuple[float, float, float], what: str) -> tuple[float, float, float]:
        try:
            zs = [map_pole(complex(r), spec.ts_s, ts_new) for r in np.roots(monic)]
        except ValueError as exc:
            raise DesignError(f"cannot carry the {what} to T = {ts_new} s: {exc}") from None
        c = np.real(np.poly(zs))
        return (1.0, float(c[1]), float(c[2]))

    a_old = spec.model_den_monic
    a_new = carry(a_old, "model poles")
    d_new = carry((1.0, *spec.closed_loop_den), "closed-loop poles")
    ndo_pole_new = map_pole(complex(1.0 - spec.ndo_gain), spec.ts_s, ts_new).real
    r1 = spec.rho[0]
    dc_old = sum(a_old)
    dc_new = sum(a_new)
    b0 = spec.model_numerator * (dc_new / dc_old) if dc_old != 0 else spec.model_numerator
    n_c = None
    if spec.closed_loop_numerator is not None:
        n_c = 1.0 + d_new[1] + d_new[2]
    return replace(
        spec,
        ts_s=ts_new,
        rho=(r1, r1 * a_new[1], r1 * a_new[2]),
        closed_loop_den=(d_new[1], d_new[2]),
        ndo_gain=1.0 - ndo_pole_new,
        model_numerator=b0,
        closed_loop_numerator=n_c,
    )


@dataclass(frozen=True, slots=True)
class AxisDesigns:
    """One :class:`ControllerDesign` per axis (roll, pitch, yaw), all at one sampling time.

    The paper designs one loop for all three axes; a real autopilot's yaw loop is several times slower
    than its roll loop (notes.md §2: PX4 τ 438 ms against 58 ms), so yaw gets its own poles
    (docs/paper-decisions.md, D16). ``uniform`` is the paper's case.
    """

    roll: ControllerDesign
    pitch: ControllerDesign
    yaw: ControllerDesign

    def __post_init__(self) -> None:
        ts = self.roll.ts_s
        if any(abs(d.ts_s - ts) > 1e-12 * ts for d in (self.pitch, self.yaw)):
            raise DesignError("the three axes' designs must be stated at one sampling time")

    @classmethod
    def uniform(cls, design: ControllerDesign) -> AxisDesigns:
        return cls(design, design, design)

    @classmethod
    def of(cls, design: ControllerDesign | AxisDesigns) -> AxisDesigns:
        return design if isinstance(design, AxisDesigns) else cls.uniform(design)

    @property
    def axes(self) -> tuple[ControllerDesign, ControllerDesign, ControllerDesign]:
        return (self.roll, self.pitch, self.yaw)

    @property
    def ts_s(self) -> float:
        return self.roll.ts_s

    @property
    def is_uniform(self) -> bool:
        return self.roll.spec == self.pitch.spec == self.yaw.spec

    def __getitem__(self, axis: int) -> ControllerDesign:
        return self.axes[axis]

    def summary(self) -> dict[str, Any]:
        """Roll's design as plain data, and a ``yaw`` (and ``pitch``) entry where that axis differs."""
        out = self.roll.summary()
        for name, d in (("pitch", self.pitch), ("yaw", self.yaw)):
            if d.spec != self.roll.spec:
                out[name] = d.summary()
        return out

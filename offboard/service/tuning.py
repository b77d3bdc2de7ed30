"""Live tuning: the controller's parameters as one fixed table, every change validated as a whole design.

Pure (no I/O): :class:`Tuner` holds the values, refuses a change that would not fly — non-finite, out
of range, a design the core's checks reject (closed loop, pre-controller and NDO inside the unit circle,
offset-free), a change that cannot be made bumplessly while in control — and otherwise hands the flight
loop a *recipe* for the new controller, applied between two control steps with bumpless transfer
(:meth:`~offboard.control.controller.AttitudeController.retuned`).

The design is held as the discrete coefficients at the rate flown (``MDL_A1/A2``: the model
A(z) = z² + a1 z + a2; ``CL_A1/A2``: the closed loop D_C(z)), and also shown in pole form (``MDL_P1/P2``,
``CL_P1/P2``, rad/s, z = e^{sT}). Changing one pole of a pair keeps the other, so any single change in
pole form is a stable pair; the coefficient form can pass through unstable pairs, so a change of both
coefficients is made atomically with ``TUNE_HOLD``: while it is 1, sets are range-checked and held,
and setting it back to 0 applies them all at once — or refuses them all, restoring the values flown.

Yaw has its own design (D16): the names above are roll's and pitch's, the same names ending in ``_Y``
(``NDO_L_Y``, ``CL_P1_Y``, …, ``DELAY_S_Y``) are yaw's. A file with one design starts both at its values.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

from offboard.control.controller import AttitudeController, Law
from offboard.control.design import AxisDesigns, ControllerDesign, DesignSpec, design_controller, rediscretize
from offboard.control.errors import ControlError
from offboard.control.model import Vec3
from offboard.control.params import InnerLoopConfig, ParamSet
from offboard.control.stability import quadratic_roots
from offboard.errors import UsageError
from offboard.link.params import Flavour, Kind, ParamError, ParamSpec, ParamTable, shortest_float32
from offboard.service.flight import Envelope
from offboard.service.modes import OutputSetup, check_law, output_setup

__all__ = ["NOT_IN_FLIGHT", "OUTPUT_CODES", "Recipe", "Tuner", "offline_tuner"]

OUTPUT_CODES = {"rates": 0, "attitude": 1, "actuator": 2}
_OUTPUT_NAMES = {v: k for k, v in OUTPUT_CODES.items()}
NOT_IN_FLIGHT = frozenset({"OUT_MODE", "CTL_RATE_HZ"})  # not bumpless: refused while in control
SUFFIXES = ("", "_Y")  # the design of roll and pitch, and yaw's own (D16)
_SUFFIX_AXES = {"": "roll and pitch", "_Y": "yaw"}
PER_SAMPLE = frozenset(f"{n}{x}" for n in ("NDO_L", "MDL_A1", "MDL_A2", "CL_A1", "CL_A2") for x in SUFFIXES)
# a pole name → (form, index in the pair, suffix); meaningful only at one sampling time too
_POLE_PAIRS = {f"{form}_P{i + 1}{x}": (form, i, x) for form in ("MDL", "CL") for i in (0, 1) for x in SUFFIXES}
_COEFFS = {f"{form}_A{i + 1}{x}": (form, x) for form in ("MDL", "CL") for i in (0, 1) for x in SUFFIXES}
POLE_NAMES = frozenset(_POLE_PAIRS)
_AXES = ("R", "P", "Y")
MIN_POLE_RAD_S = 1e-3  # a slower "pole" is on the unit circle in float arithmetic at any link rate
UNIT_CIRCLE_MARGIN = 1e-9  # |z| of any root the loop relies on: at most 1 − this

Recipe = Callable[[AttitudeController], AttitudeController]


@dataclass(frozen=True, slots=True)
class Applied:
    """What an accepted change does: a new controller (and setup) for the loop, and the rest."""

    setup: OutputSetup
    recipe: Recipe  # the new controller, continuing from the one flying (same T)
    fresh: Callable[[], AttitudeController]  # the new controller from rest (a new T)
    rate_hz: float  # CTL_RATE_HZ: the ATTITUDE rate asked for
    design: AxisDesigns
    envelope: Envelope
    hover_thrust: float
    reference_offset_rad: tuple[float, float, float]
    stale_s: float
    telemetry_hz: float


def _real_poles(monic: tuple[float, float], ts: float) -> tuple[float, float] | None:
    """The pair of continuous poles (rad/s) of z² + a1 z + a2, if both roots are real and in (0, 1).

    By the quadratic formula, with a (numerically) double root taken as exactly −a1/2: a double pole —
    what the shipped designs use — would otherwise come back split by ~1e-6 (√ of the rounding error).
    """
    a1, a2 = monic
    disc = a1 * a1 - 4.0 * a2
    if disc < -1e-12:
        return None
    h = math.sqrt(max(disc, 0.0)) if disc > 1e-12 else 0.0
    roots = ((-a1 + h) / 2.0, (-a1 - h) / 2.0)
    if not all(0.0 < r < 1.0 for r in roots):
        return None
    return (math.log(roots[0]) / ts, math.log(roots[1]) / ts)  # slower pole first


def _monic(poles: tuple[float, float], ts: float) -> tuple[float, float]:
    z1, z2 = math.exp(poles[0] * ts), math.exp(poles[1] * ts)
    return (-(z1 + z2), z1 * z2)


def _specs(v: Mapping[str, float]) -> list[ParamSpec]:
    def f(name: str, default: float, lo: float, hi: float, kind: Kind = "float", description: str = "") -> ParamSpec:
        # what the service was started with is allowed even beyond the usual range (a --stale-s 10, a
        # hover thrust of 0.95): the table must never refuse to exist, only refuse changes
        return ParamSpec(name, default, min(lo, default), max(hi, default), kind, description)

    def design(x: str) -> list[ParamSpec]:
        axes = _SUFFIX_AXES[x]
        return [
            f(f"NDO_L{x}", v[f"NDO_L{x}"], 1e-6, 1.999999,
              description=f"NDO gain L per sample, {axes}, eq. (14); stable for 0 < L < 2"),
            f(f"MDL_A1{x}", v[f"MDL_A1{x}"], -3.0, 3.0,
              description=f"law's model A(z) = z^2 + a1 z + a2, {axes}: a1 (eqs. 25-26)"),
            f(f"MDL_A2{x}", v[f"MDL_A2{x}"], -3.0, 3.0, description=f"law's model, {axes}: a2"),
            f(f"CL_A1{x}", v[f"CL_A1{x}"], -3.0, 3.0,
              description=f"closed loop D_C(z) = z^2 + a1 z + a2, {axes}: a1 (eq. 28)"),
            f(f"CL_A2{x}", v[f"CL_A2{x}"], -3.0, 3.0, description=f"closed loop, {axes}: a2"),
            f(f"MDL_P1{x}", v[f"MDL_P1{x}"], -5000.0, 0.0,
              description=f"law's model pole 1, {axes}, rad/s (0: not two real poles)"),
            f(f"MDL_P2{x}", v[f"MDL_P2{x}"], -5000.0, 0.0, description=f"law's model pole 2, {axes}, rad/s"),
            f(f"CL_P1{x}", v[f"CL_P1{x}"], -5000.0, 0.0,
              description=f"closed-loop pole 1, {axes}, rad/s (0: not two real poles)"),
            f(f"CL_P2{x}", v[f"CL_P2{x}"], -5000.0, 0.0, description=f"closed-loop pole 2, {axes}, rad/s"),
            f(f"NDO_NTCH_HZ{x}", v[f"NDO_NTCH_HZ{x}"], 0.0, 500.0,
              description=f"notch on the d-hat the law uses, {axes}, Hz (0 off; D21), below the Nyquist rate"),
            f(f"NDO_NTCH_BW{x}", v[f"NDO_NTCH_BW{x}"], 0.0, 1000.0,
              description=f"that notch's bandwidth, {axes}, Hz (at most twice its frequency)"),
        ]

    specs = [
        *design(""),
        f("NDO_ON", v["NDO_ON"], 0, 1, "int32", "1: the law uses the NDO's estimate; 0: d-hat = 0 (without NDO)"),
        f("ATT_FILT_S", v["ATT_FILT_S"], 0.0, 10.0, description="attitude complementary filter, s (0 off; D14)"),
        f("ATT_BIAS_ON", v["ATT_BIAS_ON"], 0, 1, "int32", "1: the attitude filter learns the rates' bias (D14)"),
        f("NDO_BY_RATE", v["NDO_BY_RATE"], 0, 1, "int32", "1: the NDO compares the new rate alone (D22); 0: angle too"),
        *(f(f"TAU_{a}", v[f"TAU_{a}"], 0.002, 2.0, description=f"rate-loop time constant {a}, s") for a in _AXES),
        *(f(f"WN_{a}", v[f"WN_{a}"], 0.1, 300.0, description=f"attitude-loop omega_n {a}, rad/s") for a in _AXES),
        *(f(f"ZETA_{a}", v[f"ZETA_{a}"], 0.05, 5.0, description=f"attitude-loop zeta {a}") for a in _AXES),
        f("DELAY_S", v["DELAY_S"], 0.0, 0.5, description="predictor delay, roll and pitch, s (D13)"),
        *design("_Y"),
        f("DELAY_S_Y", v["DELAY_S_Y"], 0.0, 0.5, description="predictor delay, yaw, s (D13)"),
        f("RATE_LIM", v["RATE_LIM"], 0.05, 20.0, description="rates output: largest rate command, rad/s"),
        f("TILT_LIM_DEG", v["TILT_LIM_DEG"], 1.0, 79.0, description="attitude output: largest tilt command, deg"),
        f("U_LIM", v["U_LIM"], 0.01, 1e6, description="actuator output: channel limit, N (N m yaw)"),
        f("THR_HOVER", v["THR_HOVER"], 0.06, 0.94, description="hover thrust, normalized"),
        f("REF_ROLL", v["REF_ROLL"], -60.0, 60.0, description="reference roll offset, deg (inside the envelope)"),
        f("REF_PITCH", v["REF_PITCH"], -60.0, 60.0, description="reference pitch offset, deg"),
        f("REF_YAW", v["REF_YAW"], -180.0, 180.0, description="reference yaw offset from the held heading, deg"),
        f("ENV_TILT_DEG", v["ENV_TILT_DEG"], 1.0, 79.0, description="envelope: hand back beyond this tilt, deg"),
        f("ENV_RATE_DEG", v["ENV_RATE_DEG"], 5.0, 3000.0, description="envelope: largest body rate, deg/s"),
        f("ENV_ERR_DEG", v["ENV_ERR_DEG"], 1.0, 90.0, description="envelope: attitude error called divergence, deg"),
        f("STALE_S", v["STALE_S"], 0.05, 5.0, description="hand back after this long without ATTITUDE, s"),
        f("TLM_RATE_HZ", v["TLM_RATE_HZ"], 0.0, 100.0, description="controller internals on the wire, Hz (0 off)"),
        f("OUT_MODE", v["OUT_MODE"], 0, 2, "int32", "output: 0 rates, 1 attitude, 2 actuator (not in control)"),
        f("CTL_RATE_HZ", v["CTL_RATE_HZ"], 20.0, 1000.0, description="ATTITUDE rate to fly at, Hz (not in control)"),
        f("TUNE_HOLD", 0, 0, 1, "int32", "1: hold sets; 0: apply the held sets at once (or refuse them all)"),
    ]
    return specs


class Tuner:
    """The service's live parameters over one flight configuration.

    ``ts_s`` is the sampling time flown (the design is held at it); ``in_control`` says whether a
    change must be bumpless; ``initial`` overrides starting values that do not depend on the rate
    (a table carried to a new rate keeps what was tuned).
    """

    def __init__(
        self,
        pset: ParamSet,
        design: ControllerDesign | AxisDesigns,
        *,
        ts_s: float,
        output: str,
        flavour: Flavour,
        hover_thrust: float,
        envelope: Envelope,
        stale_s: float,
        rate_hz: float,
        in_control: Callable[[], bool],
        telemetry_hz: float = 10.0,
        attitude_filter_s: float | None = None,
        initial: Mapping[str, float] | None = None,
        law: Law = "paper",
        p_gain: Vec3 = (0.0, 0.0, 0.0),
    ) -> None:
        self.pset = pset
        self.law: Law = law
        self.p_gain: Vec3 = p_gain
        self.ts_s = ts_s
        self._in_control = in_control
        self._allowed_outputs = {output} if output == "actuator" else {"rates", "attitude"}
        designs = AxisDesigns.of(design)
        self._base_spec: dict[str, DesignSpec] = {"": designs.roll.spec, "_Y": designs.yaw.spec}
        self._rho1: dict[str, float] = {}
        self._unity_dc: dict[str, bool] = {}
        inner = pset.inner_loop
        sat = pset.limits.saturation[0]
        v: dict[str, float] = {}
        for x, spec in self._base_spec.items():
            r1, r2, r3 = spec.rho
            self._rho1[x] = r1
            self._unity_dc[x] = abs(spec.model_numerator - (r1 + r2 + r3)) <= 1e-9 * max(1.0, abs(spec.model_numerator))
            v |= {f"NDO_L{x}": spec.ndo_gain, f"MDL_A1{x}": r2 / r1, f"MDL_A2{x}": r3 / r1,
                  f"CL_A1{x}": spec.closed_loop_den[0], f"CL_A2{x}": spec.closed_loop_den[1],
                  f"NDO_NTCH_HZ{x}": spec.ndo_notch_hz, f"NDO_NTCH_BW{x}": spec.ndo_notch_bw_hz}
        delays = inner.delays_s if output != "actuator" else (0.0, 0.0, 0.0)
        v |= {
            "NDO_ON": 1,
            "ATT_FILT_S": pset.attitude_filter_s if attitude_filter_s is None else attitude_filter_s,
            "ATT_BIAS_ON": int(pset.rate_bias),
            "NDO_BY_RATE": int(pset.ndo_residual == "rate"),
            "DELAY_S": delays[0],
            "DELAY_S_Y": delays[2],
            "RATE_LIM": inner.rate_limit_rad_s,
            "TILT_LIM_DEG": math.degrees(inner.tilt_limit_rad),
            "U_LIM": sat if math.isfinite(sat) else 24.0,
            "THR_HOVER": hover_thrust,
            "REF_ROLL": 0.0,
            "REF_PITCH": 0.0,
            "REF_YAW": 0.0,
            "ENV_TILT_DEG": math.degrees(envelope.max_tilt_rad),
            "ENV_RATE_DEG": math.degrees(envelope.max_rate_rad_s),
            "ENV_ERR_DEG": math.degrees(envelope.divergence_error_rad),
            "STALE_S": stale_s,
            "TLM_RATE_HZ": telemetry_hz,
            "OUT_MODE": OUTPUT_CODES[output],
            "CTL_RATE_HZ": rate_hz,
        }
        for i, a in enumerate(_AXES):
            v[f"TAU_{a}"] = inner.tau_s[i]
            v[f"WN_{a}"] = inner.omega_n_rad_s[i]
            v[f"ZETA_{a}"] = inner.zeta[i]
        for k, val in (initial or {}).items():
            if k not in PER_SAMPLE and k in v:
                v[k] = val
        self._fill_poles(v)
        self.table = ParamTable(_specs(v), flavour, validator=self._validate)
        self._flown: dict[str, float] = {n: self.table[n] for n in self.table.names}
        self._held: dict[str, float] = {}
        self._pending: tuple[dict[str, float], Applied | None] | None = None
        self.reverted: list[str] = []  # set when a TUNE_HOLD release was refused: shown flown again
        self.build(self._flown)  # the starting point must be a design that flies
        # accepted sets: accept() here, then the listener (the live service) applies what changed
        self.listener: Callable[[str, float, Applied | None, list[str]], None] | None = None
        self.table.on_change(self._on_table_change)

    def _on_table_change(self, name: str, value: float) -> None:
        applied, dependents = self.accept(name)
        if self.listener is not None:
            self.listener(name, value, applied, dependents)

    # -- the two forms of the design ----------------------------------------------------------
    def _fill_poles(self, v: dict[str, float], forms: tuple[tuple[str, str], ...] | None = None) -> None:
        for form, x in forms or tuple((f, x) for f in ("MDL", "CL") for x in SUFFIXES):
            pair = _real_poles((v[f"{form}_A1{x}"], v[f"{form}_A2{x}"]), self.ts_s)
            v[f"{form}_P1{x}"], v[f"{form}_P2{x}"] = pair if pair is not None else (0.0, 0.0)

    def _with_change(self, name: str, value: float) -> dict[str, float]:
        """All values after setting ``name``, with the other form of the design following."""
        v = dict(self._flown)
        v.update(self._held)
        v[name] = float(value)
        if name in _POLE_PAIRS:
            form, i, x = _POLE_PAIRS[name]
            if not value <= -MIN_POLE_RAD_S:
                raise ParamError(f"{name}: a pole must be < 0 rad/s (stable; at most {1 / MIN_POLE_RAD_S:g} s slow), "
                                 f"got {value:g}")
            other = v[f"{form}_P{2 - i}{x}"]
            pair = [other, other] if other < 0 else [value, value]  # not two real poles before: a double pole
            pair[i] = value
            v[f"{form}_A1{x}"], v[f"{form}_A2{x}"] = _monic((pair[0], pair[1]), self.ts_s)
            v[f"{form}_P1{x}"], v[f"{form}_P2{x}"] = pair[0], pair[1]  # as set, not recomputed from the roots
            return v
        if name in _COEFFS:
            self._fill_poles(v, (_COEFFS[name],))
        return v

    # -- building what flies ------------------------------------------------------------------
    def build(self, v: Mapping[str, float]) -> Applied:
        """What the values fly; ParamError with the core's reason if they do not."""
        ts = self.ts_s
        output = _OUTPUT_NAMES[int(v["OUT_MODE"])]
        try:
            tilt, yaw = (self._axis_design(v, x) for x in SUFFIXES)
            design = AxisDesigns(tilt, tilt, yaw)
            inner = InnerLoopConfig(
                output=output,
                tau_s=(v["TAU_R"], v["TAU_P"], v["TAU_Y"]),
                omega_n_rad_s=(v["WN_R"], v["WN_P"], v["WN_Y"]),
                zeta=(v["ZETA_R"], v["ZETA_P"], v["ZETA_Y"]),
                rate_limit_rad_s=v["RATE_LIM"],
                tilt_limit_rad=math.radians(v["TILT_LIM_DEG"]),
                delay_s=v["DELAY_S"],
                yaw_delay_s=v["DELAY_S_Y"],
                rate_gain=self.pset.inner_loop.rate_gain,  # from the file (identified), not tuned live
            )
            setup = output_setup(
                output, inner, ts, vehicle=self.pset.controller_vehicle, u_scale=v["U_LIM"],
                u_limit=(v["U_LIM"],) * 3 if output == "actuator" else None, hover_thrust=v["THR_HOVER"],
            )
            kw = {
                "u_limit": setup.u_limit,
                "disturbance": "ndo" if v["NDO_ON"] else "none",
                "delay_samples": inner.delay_samples(ts) if output != "actuator" else 0,
                "attitude_filter_s": v["ATT_FILT_S"],
                "attitude_bias": bool(v["ATT_BIAS_ON"]),
                "ndo_residual": "rate" if v["NDO_BY_RATE"] else "angle",
                "law": self.law,
                "p_gain": self.p_gain,
            }
            check_law(self.law, output)
            AttitudeController(design, setup.model, **kw)  # type: ignore[arg-type]  # the core's checks
        except (ControlError, ValueError, UsageError) as exc:
            raise ParamError(str(exc).split("\n")[0]) from None
        env_tilt = math.radians(v["ENV_TILT_DEG"])
        ref = (math.radians(v["REF_ROLL"]), math.radians(v["REF_PITCH"]), math.radians(v["REF_YAW"]))
        if max(abs(ref[0]), abs(ref[1])) > 0.8 * env_tilt:
            raise ParamError(f"reference tilt beyond 80 % of the envelope's {v['ENV_TILT_DEG']:g}°")

        retune_kw = {k: x for k, x in kw.items() if k not in ("law", "p_gain")}  # the law never changes in flight

        def recipe(old: AttitudeController) -> AttitudeController:
            return old.retuned(design, setup.model, **retune_kw)  # type: ignore[arg-type]

        def fresh() -> AttitudeController:
            return AttitudeController(design, setup.model, **kw)  # type: ignore[arg-type]

        return Applied(
            setup=setup,
            recipe=recipe,
            fresh=fresh,
            rate_hz=v["CTL_RATE_HZ"],
            design=design,
            envelope=Envelope(env_tilt, math.radians(v["ENV_RATE_DEG"]), math.radians(v["ENV_ERR_DEG"])),
            hover_thrust=v["THR_HOVER"],
            reference_offset_rad=ref,
            stale_s=v["STALE_S"],
            telemetry_hz=v["TLM_RATE_HZ"],
        )

    def _axis_design(self, v: Mapping[str, float], x: str) -> ControllerDesign:
        """The design of roll and pitch (``x`` = "") or yaw (``x`` = "_Y") from the values ``v``."""
        r1 = self._rho1[x]
        rho = (r1, r1 * v[f"MDL_A1{x}"], r1 * v[f"MDL_A2{x}"])
        base = self._base_spec[x]
        b0 = sum(rho) if self._unity_dc[x] else base.model_numerator
        where = "" if not x else "yaw: "
        try:
            spec: DesignSpec = replace(base, ts_s=self.ts_s, rho=rho, closed_loop_den=(v[f"CL_A1{x}"], v[f"CL_A2{x}"]),
                                       ndo_gain=v[f"NDO_L{x}"], model_numerator=b0,
                                       ndo_notch_hz=v[f"NDO_NTCH_HZ{x}"], ndo_notch_bw_hz=v[f"NDO_NTCH_BW{x}"])
            design = design_controller(spec)
        except ControlError as exc:
            raise ParamError(f"{where}{exc}") from None
        pairs = (("model A(z)", v[f"MDL_A1{x}"], v[f"MDL_A2{x}"]),
                 ("closed loop D_C(z)", v[f"CL_A1{x}"], v[f"CL_A2{x}"]))
        for what, a1, a2 in pairs:
            radius = max(abs(r) for r in quadratic_roots(1.0, a1, a2))
            if radius > 1.0 - UNIT_CIRCLE_MARGIN:  # Jury's test passes a root on the circle, rounded
                raise ParamError(f"{where}{what} has a root at |z| = {radius:.12g}: on or outside the unit circle")
        return design

    # -- the table's validator and the caller's side --------------------------------------------
    def _validate(self, name: str, value: float) -> str | None:
        try:
            self._pending = self._check(name, value)
        except ParamError as exc:
            self._pending = None
            return str(exc).removeprefix(f"{name}: ")
        return None

    def _check(self, name: str, value: float) -> tuple[dict[str, float], Applied | None]:
        if name in NOT_IN_FLIGHT and self._in_control() and value != self._flown[name]:
            raise ParamError(f"{name}: cannot change while in control (not bumpless); hand back first")
        if name == "OUT_MODE" and _OUTPUT_NAMES[int(value)] not in self._allowed_outputs:
            raise ParamError(f"OUT_MODE: {_OUTPUT_NAMES[int(value)]} output is not available on this vehicle")
        if name == "TUNE_HOLD":
            v = dict(self._flown)
            v["TUNE_HOLD"] = value
            if value or not self._held:
                return v, None
            held, self._held = self._held, {}
            v.update(held)
            v["TUNE_HOLD"] = 0.0
            try:
                return v, self.build(v)
            except ParamError as exc:
                for n in held:  # all or nothing: the table shows the values flown again
                    self.table.store(n, self._flown[n])
                self.reverted = sorted(held)
                raise ParamError(f"TUNE_HOLD: held changes to {', '.join(sorted(held))} refused: {exc}") from None
        v = self._with_change(name, value)
        if self.table["TUNE_HOLD"]:
            return v, None
        return v, self.build(v)

    def accept(self, name: str) -> tuple[Applied | None, list[str]]:
        """After the table accepted a set of ``name``: what to apply (None while sets are held) and the
        other names whose value changed with it (the design's other form), already stored."""
        pending, self._pending = self._pending, None
        if pending is None:
            return None, []
        v, applied = pending
        dependents: list[str] = []
        for n in self.table.names:
            if n in (name, "TUNE_HOLD"):
                continue
            current = self._held.get(n, self._flown[n]) if applied is None else self._flown[n]
            if v[n] != current or (applied is not None and v[n] != self.table[n]):
                dependents.append(n)
        if applied is None:  # held: remember them all, show them, fly nothing yet
            if name != "TUNE_HOLD":
                for n in (name, *dependents):
                    self._held[n] = v[n]
        else:
            for n in self.table.names:
                if n != "TUNE_HOLD":
                    self._flown[n] = v[n]
        for n in dependents:
            self.table.store(n, v[n])
        return applied, dependents

    def flown_store(self, name: str, value: float) -> None:
        """Record a value that the service itself set back (a refused rate change)."""
        self._flown[name] = float(value)

    @property
    def flown(self) -> dict[str, float]:
        return dict(self._flown)

    def carried_to(self, rate_hz: float) -> Tuner:
        """This table at another sampling time: the design flown carried with z = e^{sT} (its continuous
        poles and NDO bandwidth kept), every rate-independent value kept as tuned."""
        v = self._flown
        applied = self.build(v)
        try:
            tilt, yaw = (design_controller(rediscretize(d.spec, 1.0 / rate_hz)) for d in (applied.design.roll,
                                                                                          applied.design.yaw))
            design = AxisDesigns(tilt, tilt, yaw)
        except ControlError as exc:
            raise ParamError(f"CTL_RATE_HZ: the design cannot fly at {rate_hz:.1f} Hz: {exc}") from None
        return Tuner(
            self.pset, design, ts_s=1.0 / rate_hz, output=_OUTPUT_NAMES[int(v["OUT_MODE"])],
            flavour=self.table.flavour, hover_thrust=v["THR_HOVER"], envelope=applied.envelope,
            stale_s=v["STALE_S"], rate_hz=rate_hz, in_control=self._in_control, telemetry_hz=v["TLM_RATE_HZ"],
            initial={k: x for k, x in v.items() if k != "CTL_RATE_HZ"}, law=self.law, p_gain=self.p_gain,
        )

    def apply_all(self, values: Mapping[str, float]) -> list[str]:
        """Set many values at once (held, then released: all applied or none, ParamError with the reason).
        Of a design pair given in both forms the poles are taken when they are two real poles (they are
        what a user edits), else the coefficients. Lines that say what changed."""
        table = self.table
        # a value as it came back through float32 or a file's 6 decimals (MAVProxy's "%f"; pymavlink's
        # own mindelta is 1e-6) is no change
        def same(k: str) -> bool:
            old, new = self._flown[k], values[k]
            return new == shortest_float32(old) or abs(new - old) <= 1e-6 + 1e-6 * abs(old)

        names = [k for k in values if k != "TUNE_HOLD" and not (k in table and same(k))]
        for form in ("MDL", "CL"):  # one form per pair: the poles when they are real poles, else the coefficients
            for x in SUFFIXES:
                poles = [values.get(f"{form}_P1{x}", 0.0), values.get(f"{form}_P2{x}", 0.0)]
                kind = "A" if all(p < 0 for p in poles) else "P"
                drop = {f"{form}_{kind}1{x}", f"{form}_{kind}2{x}"}
                names = [k for k in names if k not in drop]
        unknown = [k for k in names if k not in table]
        if unknown:
            raise ParamError(f"no parameter(s) {', '.join(sorted(unknown))}")
        before = self.flown
        table.set("TUNE_HOLD", 1)
        try:
            for k in names:
                table.set(k, values[k])
            table.set("TUNE_HOLD", 0)
        except ParamError:
            self._held.clear()
            for k in table.names:  # nothing of it stays, not even in the table's view
                table.store(k, before[k])
            table.store("TUNE_HOLD", 0)
            raise
        return [f"{k}: {before[k]:g} -> {table[k]:g}" for k in names if table[k] != before[k]]



def offline_tuner(pset: ParamSet, output: str, rate_hz: float, flavour: Flavour) -> Tuner:
    """The table `offboard run` would serve for ``pset`` at ``rate_hz``, without a vehicle (params export/import)."""
    from offboard.service.modes import flight_controller

    ts = 1.0 / rate_hz
    hover = 0.5
    _, ctl = flight_controller(pset, output, ts, hover)
    return Tuner(pset, ctl.design, ts_s=ts, output=output, flavour=flavour, hover_thrust=hover,
                 envelope=Envelope(), stale_s=0.5, rate_hz=rate_hz, in_control=lambda: False)

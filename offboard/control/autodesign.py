"""Choosing the design for an identified inner loop, per axis group (pure, no I/O).

`offboard identify` measures each axis' loop (τ or ω_n/ζ, gain, delay, fit residual); this module picks the
poles the paper leaves to the designer (closed loop, model A(z), NDO) for what was measured, by one rule
(docs/paper-decisions.md, D17):

* The poles are a ladder in one bandwidth ω (rad/s): closed loop double pole −ω, model A(z) double pole −2ω
  (the ratio of the generic presets: −4/−8), NDO pole −r·ω with r from the noise rule below.
* A candidate is **kept** only if the loop returns to rest (the controller's own code, :mod:`.margins`) with
  the NDO **and without it**, on the identified loop with
  – the delay the predictor assumes, and that delay plus a margin of max(2 samples, 50 % of it);
  – the loop's τ (or 1/ω_n) 30 % faster and 40 % slower than identified;
  – the identified gain K (rates: the model carries it; ArduCopter's yaw answered 1.5–1.8×) and K = 1.
* The NDO's pole is capped by the noise the fit left: the observer turns a rate residual σ_r (rad/s) into a
  command noise of about σ_r·(τ/T)·√(L/(2−L)) (L = 1 − e^{−rωT}: its gain); the fastest r in [0.02, 10] whose
  predicted command noise is at most σ_r itself is taken (the observer may add at most the noise the command
  already carries): the bound solved for L (:func:`ndo_ratio`). PX4 SIH showed why (2026-12-21): yaw's τ is
  42 samples, and with r = 5 the observer made its hover 4× noisier than without it (yaw RMS 0.11° against
  0.03°); with r = 0.5 (predicted 3.6 σ_r; measured: the yaw-rate command's noise 2.0 against 1.34 °/s
  without) still 2× (yaw RMS 0.21° against 0.11°). A slow loop with a noisy fit gets an observer that only
  follows slow disturbances. Until 2026-12-22 r was the next value below the bound on a grid (5, 4, 3, 2, 1,
  0.5, 0.2, …): PX4 SIH's roll loop got 0.2 where the bound allows 0.48 — the grid, not the rule, decided
  (docs/disturbance.md has the flights that show what it cost).
* and, on the identified loop itself (τ, K, the predicted delay), the return from an offset overshoots at most
  15 points more than the same design does on its ideal loop (no delay, K = 1; the matched design's own is
  ~24 %), NDO on and off: a stable loop can still ring, and this keeps the damping the design was stated with.
* The fastest ω on the ladder that is kept wins; none kept → :class:`DesignError` (identify writes nothing).
* What the fit leaves out these checks cannot see: identify then flies the design in still air with and
  without its NDO and slows an observer that holds worse than none (:mod:`.still_air`, D19). The ratio's cap
  was 5 until that check existed; ArduCopter's noise rule allows 8.8, and its 20 Hz gyro filter does not.

Roll and pitch share one design, chosen for the slower of the two (their loops differ by < 10 % on PX4 and
ArduPilot); yaw is chosen apart (D16).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

from offboard.control.design import AxisDesigns, ControllerDesign, DesignSpec, design_controller
from offboard.control.errors import ControlError, DesignError
from offboard.control.margins import Source, axis_overshoot, axis_return_from_offset
from offboard.control.model import AttitudeLoopModel, PlantModel, RateLoopModel, Vec3

__all__ = [
    "LADDER_RAD_S",
    "NDO_RATIO_RANGE",
    "AxisLoop",
    "Choice",
    "candidate_spec",
    "choose_axis",
    "combine",
    "ndo_ratio",
    "slowed_observer",
    "slower",
]

LADDER_RAD_S = (16.0, 12.0, 10.0, 8.0, 6.0, 5.0, 4.0, 3.0, 2.5, 2.0, 1.5, 1.2, 1.0, 0.8, 0.6, 0.5)
NDO_RATIO_RANGE = (0.02, 10.0)  # the NDO pole is r·ω with r in this range (5 before the still-air check, D19)
TAU_SPREAD = (0.7, 1.0, 1.4)
DELAY_MARGIN_FRACTION = 0.5
NOISE_RATIO = 1.0
MAX_EXTRA_OVERSHOOT = 0.15
Output = Literal["rates", "attitude"]


@dataclass(frozen=True, slots=True)
class AxisLoop:
    """One axis group's identified loop: ``tau_s`` (rates) or ``omega_n_rad_s``/``zeta`` (attitude), its gain,
    the delay and the rate residual of the fit (rad/s RMS)."""

    output: Output
    delay_s: float
    gain: float = 1.0
    tau_s: float = math.nan
    omega_n_rad_s: float = math.nan
    zeta: float = math.nan
    residual: float = 0.0

    @property
    def time_constant_s(self) -> float:
        """τ (rates) or 1/ω_n (attitude): what the spread of :data:`TAU_SPREAD` scales."""
        return self.tau_s if self.output == "rates" else 1.0 / self.omega_n_rad_s

    def model(self, ts_s: float, scale: float = 1.0, gain: float | None = None) -> PlantModel:
        """The loop at ``ts_s`` (time constant × ``scale``); rates: with ``gain`` (default the identified K),
        which the controller's model carries too; attitude: no gain (AttitudeLoopModel says why)."""
        if self.output == "rates":
            return RateLoopModel(self.tau_s * scale, ts_s, self.gain if gain is None else gain)
        return AttitudeLoopModel(self.omega_n_rad_s / scale, self.zeta, ts_s)


@dataclass(frozen=True, slots=True)
class Choice:
    """What was chosen for one axis group, and why (the file's ``[identification.design]`` record)."""

    bandwidth_rad_s: float
    ndo_ratio: float
    design: ControllerDesign
    predicted_samples: int
    checked_delay_samples: int
    predicted_command_noise: float
    rejected: tuple[str, ...]  # the faster rungs and why each was refused
    slowed_from: tuple[float, ...] = ()  # the NDO ratios the still-air flight found worse than none (D19)
    capped_at: float | None = None  # the base set's cap on the ratio, where it bound (D20)

    def record(self) -> dict[str, Any]:
        rule = ("fastest rung of the ladder that returns to rest with and without the NDO on the identified "
                "loop, tau -30/+40 %, the identified gain, and the delay + max(2 samples, 50 %); the NDO the "
                "fastest ratio whose predicted command noise is at most the fit's residual (D17)")
        if self.capped_at is not None:
            rule += (f"; the NDO capped at x{self.capped_at:g} its loop by the base set ([identify] ndo_ratio_max: "
                     "the fastest flown under a disturbance without a limit cycle, D20)")
        if self.slowed_from:
            flown = ", ".join(f"-{r * self.bandwidth_rad_s:g}" for r in self.slowed_from)
            rule += (f"; then slowed: the observer at {flown} rad/s flew worse than none in still air "
                     "([[identification.still_air]], D19)")
        return {
            "closed_loop_poles_rad_s": [-self.bandwidth_rad_s] * 2,
            "model_poles_rad_s": [-2.0 * self.bandwidth_rad_s] * 2,
            "ndo_pole_rad_s": round(-self.ndo_ratio * self.bandwidth_rad_s, 6),
            "predicted_samples": self.predicted_samples,
            "checked_delay_samples": self.checked_delay_samples,
            "predicted_command_noise": round(self.predicted_command_noise, 5),
            "rule": rule,
            "refused": list(self.rejected),
        }


def candidate_spec(base: DesignSpec, omega: float, ratio: float, ts_s: float) -> DesignSpec:
    """The ladder's rung ω with NDO ratio ``ratio``, in the base's numerator and pre-controller forms, with its
    notch on d̂."""
    return DesignSpec.from_poles(
        ts_s=ts_s,
        model_poles_rad_s=[-2.0 * omega, -2.0 * omega],
        closed_loop_poles_rad_s=[-omega, -omega],
        ndo_pole_rad_s=-ratio * omega,
        rho1=base.rho[0],
        model_numerator="unity_dc",
        precontroller=base.precontroller,
        ndo_notch_hz=base.ndo_notch_hz,  # the base's notch on d̂ (D21) is checked with the poles it will fly with
        ndo_notch_bw_hz=base.ndo_notch_bw_hz,
    )


class _Gained:
    """A plant whose loop answers ``gain`` × the command (the identified K; the model assumes 1)."""

    __slots__ = ("_base", "_g")

    def __init__(self, base: PlantModel, gain: float) -> None:
        self._base = base
        g = base.g
        self._g: Vec3 = (g[0] * gain, g[1] * gain, g[2] * gain)

    @property
    def ts_s(self) -> float:
        return self._base.ts_s

    @property
    def g(self) -> Vec3:
        return self._g

    def f(self, x1: Vec3, x2: Vec3, omega_r_rad_s: float) -> Vec3:
        return self._base.f(x1, x2, omega_r_rad_s)


def _noise(loop: AxisLoop, ratio: float, omega: float, ts_s: float) -> float:
    """The command noise the NDO adds from the fit's rate residual (module docstring), rad/s or rad."""
    gain = 1.0 - math.exp(-ratio * omega * ts_s)
    return loop.residual * (loop.time_constant_s / ts_s) * math.sqrt(gain / (2.0 - gain))


def ndo_ratio(loop: AxisLoop, omega: float, ts_s: float) -> float:
    """The fastest NDO ratio r (pole −r·ω) whose predicted command noise is at most NOISE_RATIO·σ_r (module
    docstring): (τ/T)·√(L/(2−L)) ≤ NOISE_RATIO ⇔ L ≤ 2q²/(1 + q²), q = NOISE_RATIO·T/τ; r = −ln(1 − L)/(ωT),
    rounded down to two significant figures, within :data:`NDO_RATIO_RANGE`."""
    lo, hi = NDO_RATIO_RANGE
    q = NOISE_RATIO * ts_s / loop.time_constant_s
    l_max = 2.0 * q * q / (1.0 + q * q)
    if loop.residual <= 0.0 or l_max >= 1.0:
        return hi
    r = -math.log1p(-l_max) / (omega * ts_s)
    if r >= hi:
        return hi
    if r <= lo:
        return lo
    scale = 10.0 ** (math.floor(math.log10(r)) - 1)
    return max(lo, math.floor(r / scale + 1e-9) * scale)


def _plant(loop: AxisLoop, ts_s: float, scale: float, gain: float) -> PlantModel:
    """The loop the commands drive in a check: time constant × ``scale``, answering ``gain`` × the command."""
    if loop.output == "rates":
        return loop.model(ts_s, scale, gain)
    return _Gained(loop.model(ts_s, scale), gain)


def _kept(design: ControllerDesign, loop: AxisLoop, ts_s: float, predicted: int, extra: int) -> str | None:
    """None if the candidate returns to rest in every checked case, else the first case that did not."""
    model = loop.model(ts_s)  # what the controller believes: the identified loop (rates: its gain too)
    gains = (1.0,) if abs(loop.gain - 1.0) < 1e-3 else (loop.gain, 1.0)  # the fit's K, or none at all
    src: Source
    samples = max(3000, round(25.0 / (design_bandwidth(design) * ts_s)))
    # the cases most likely to fail first (NDO on, faster loop, longest delay): a refused rung costs one run
    over: dict[str, float] = {}  # the overshoot on the identified loop, where a decay run already flew it
    for src in ("ndo", "none"):
        what = "NDO on" if src == "ndo" else "NDO off"
        for scale in sorted(TAU_SPREAD):
            for k in gains:
                plant = _plant(loop, ts_s, scale, k)
                for n in (predicted + extra, predicted):
                    ok, shoot = axis_return_from_offset(design, model, n, source=src, predicted_samples=predicted,
                                                        samples=samples, plant=plant)
                    if not ok[0]:
                        return f"does not return to rest with {what}, time constant x{scale:g}, gain {k:g}, delay {n}"
                    if scale == 1.0 and k == loop.gain and n == predicted:
                        over[src] = shoot[0]
    own = axis_overshoot(design, model, 0, source="none", samples=samples)[0]  # the design's own, ideal case
    for src in ("ndo", "none"):
        what = "NDO on" if src == "ndo" else "NDO off"
        if src not in over:
            over[src] = axis_overshoot(design, model, predicted, source=src, predicted_samples=predicted,
                                       samples=samples, plant=_plant(loop, ts_s, 1.0, loop.gain))[0]
        if over[src] > own + MAX_EXTRA_OVERSHOOT:
            return (f"overshoots {over[src] * 100:.0f} % with {what} on the identified loop (its own, ideal: "
                    f"{own * 100:.0f} %; at most {MAX_EXTRA_OVERSHOOT * 100:.0f} points more)")
    return None


def design_bandwidth(design: ControllerDesign) -> float:
    """The slowest closed-loop pole's rate, rad/s (how long the decay check has to run)."""
    return min(-math.log(abs(z)) / design.ts_s for z in design.closed_loop_poles)


def choose_axis(loop: AxisLoop, base: DesignSpec, ts_s: float,
                ladder: Sequence[float] = LADDER_RAD_S, ratio_max: float | None = None) -> Choice:
    """The fastest rung kept for ``loop`` at ``ts_s`` (module docstring); DesignError if none is. ``ratio_max``:
    the base set's cap on the NDO ratio (``[identify] ndo_ratio_max``, flown under disturbances: D20)."""
    predicted = round(loop.delay_s / ts_s)
    extra = max(2, math.ceil(DELAY_MARGIN_FRACTION * predicted))
    rejected: list[str] = []
    for omega in ladder:
        ratio = ndo_ratio(loop, omega, ts_s)
        cap = ratio_max if ratio_max is not None and ratio > ratio_max else None
        ratio = ratio if cap is None else cap
        try:
            design = design_controller(candidate_spec(base, omega, ratio, ts_s))
        except ControlError as exc:
            rejected.append(f"-{omega:g} rad/s: {exc}")
            continue
        why = _kept(design, loop, ts_s, predicted, extra)
        if why is None:
            return Choice(omega, ratio, design, predicted, predicted + extra, _noise(loop, ratio, omega, ts_s),
                          tuple(rejected), capped_at=cap)
        rejected.append(f"-{omega:g} rad/s (NDO x{ratio:g}): {why}")
    raise DesignError(
        f"no design on the ladder ({ladder[0]:g} … {ladder[-1]:g} rad/s) has margin on this loop "
        f"({_describe(loop)}): {rejected[-1] if rejected else 'empty ladder'}"
    )


def slowed_observer(choice: Choice, loop: AxisLoop, base: DesignSpec, ts_s: float, factor: float) -> Choice:
    """``choice`` with its NDO ratio × ``factor`` (same closed loop and model), checked like a rung; the
    still-air check (:mod:`.still_air`) asks for it when the observer flew worse than none. DesignError if
    the ratio would leave :data:`NDO_RATIO_RANGE` or the slower observer is not kept."""
    ratio = float(f"{choice.ndo_ratio * factor:.2g}")  # two significant figures, like ndo_ratio()
    if not NDO_RATIO_RANGE[0] <= ratio < choice.ndo_ratio:
        raise DesignError(f"the observer cannot be slowed below NDO x{choice.ndo_ratio:g}")
    omega = choice.bandwidth_rad_s
    design = design_controller(candidate_spec(base, omega, ratio, ts_s))
    why = _kept(design, loop, ts_s, choice.predicted_samples, choice.checked_delay_samples - choice.predicted_samples)
    if why is not None:
        raise DesignError(f"-{omega:g} rad/s with NDO x{ratio:g}: {why}")
    return replace(choice, ndo_ratio=ratio, design=design, predicted_command_noise=_noise(loop, ratio, omega, ts_s),
                   slowed_from=(*choice.slowed_from, choice.ndo_ratio))


def _describe(loop: AxisLoop) -> str:
    core = (f"tau {loop.tau_s * 1000:.0f} ms" if loop.output == "rates"
            else f"omega_n {loop.omega_n_rad_s:.2f} rad/s, zeta {loop.zeta:.2f}")
    return f"{core}, gain {loop.gain:.2f}, delay {loop.delay_s * 1000:.0f} ms"


def combine(tilt: Choice, yaw: Choice) -> AxisDesigns:
    return AxisDesigns(tilt.design, tilt.design, yaw.design)


def slower(a: AxisLoop, b: AxisLoop) -> AxisLoop:
    """Roll's and pitch's shared loop: the slower time constant, the longer delay, the larger gain error and
    residual of the two."""
    pick = a if a.time_constant_s >= b.time_constant_s else b
    gain = a.gain if abs(a.gain - 1.0) >= abs(b.gain - 1.0) else b.gain
    return replace(pick, delay_s=max(a.delay_s, b.delay_s), gain=gain, residual=max(a.residual, b.residual))


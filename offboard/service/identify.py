"""`offboard identify`: fly doublets on one axis at a time, fit the autopilot's inner loop, write a design.

With the vehicle airborne (``--engage --arm --takeoff``, or attached when the pilot switches to
OFFBOARD / GUIDED_NOGPS), each axis in turn gets doublets — ``+A`` then ``−A`` for the same time, so
the attitude comes back — of 0.2–0.4 s with rests between, the other axes held at zero rate (rates
output) or level / the held heading (attitude output); the law flies level between axes; then the
vehicle is handed back to its hold mode. The first half of each axis' doublets is fitted, the second
half checks the fit (:mod:`offboard.control.identify`): a fit whose variance accounted for on the check
half is below ``min_vaf`` is refused. The result is a parameter file for `offboard run --params`:
the base design with the identified ``[inner_loop]`` and an ``[identification]`` record, checked by
the core's stability checks before it is written (atomically).

The identified delays become ``[inner_loop] delay_s`` (roll and pitch: the longer of the two) and
``yaw_delay_s``: the controller's predictor acts on the state that delay ahead
(:class:`~offboard.control.controller.AttitudeController`). τ (rates) and ω_n / ζ (attitude) are flown per
axis; an axis not identified keeps the base design's values. The poles are chosen for what was measured,
roll and pitch together and yaw apart (:mod:`offboard.control.autodesign`, D17): the file's ``[design]`` and
``[design.yaw]``, with the reason under ``[identification.design]``; no design with margin, nothing written.
Then, still airborne, the design is flown in still air with its NDO and without it (``--still-check``
seconds each; :mod:`offboard.control.still_air`): an observer that makes the hold worse than none is slowed and
flown again — the fit's margins cannot see what the fit leaves out (ArduCopter's gyro low-pass). The tries are
recorded under ``[[identification.still_air]]``.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import math
import multiprocessing
import os
import time
import tomllib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from offboard.control.autodesign import AxisLoop, Choice, choose_axis, slowed_observer, slower
from offboard.control.design import DesignSpec
from offboard.control.errors import DesignError
from offboard.control.identify import LoopFit, fit_first_order, fit_second_order
from offboard.control.model import Vec3
from offboard.control.params import ParamSet, parse_param_set, resolve_param_path
from offboard.control.still_air import BACKOFF, MAX_TRIES, StillAirTry, hold_of, mode_of
from offboard.errors import IdentificationError, UsageError
from offboard.service.flight import Excitation, ExcitationLog
from offboard.service.gyro_filter import read_gyro_lowpass
from offboard.service.modes import flight_controller
from offboard.service.rate import RATE_TOLERANCE
from offboard.service.supervisor import RunConfig, Supervisor
from offboard.worker_pool import parent_bound_pool

__all__ = ["IdentifyConfig", "doublets", "run_identification"]

AXES = ("roll", "pitch", "yaw")
MODEL_READING = {  # [interpretation] model of the file written: the reading of eqs. (8)-(9) its output flies
    "rates": "rates output: f, g of the first-order rate-loop model (architecture.md), the law (24) unchanged",
    "attitude": "attitude output: f, g of the second-order attitude-loop model, omega_n and zeta (architecture.md), "
                "the law (24) unchanged",
}
DOUBLET_S = (0.3, 0.2, 0.4, 0.25, 0.35, 0.3)  # the first three are fitted, the last three check
REST_S = 1.0
LEAD_S = 0.5


@dataclass(frozen=True, kw_only=True)
class IdentifyConfig:
    run: RunConfig
    axes: tuple[int, ...] = (0, 1, 2)
    amplitude: float = math.radians(10.0)  # rates: rad/s; attitude: rad
    out: Path = Path("identified.toml")
    min_vaf: float = 0.9
    still_s: float = 5.0  # each still-air window of the check (with the NDO, then without); 0: no check


def doublets(amplitude: float) -> tuple[Excitation, float, float]:
    """(signal, split_s, duration_s): the doublet train of one axis; ``split_s`` starts the check half."""
    edges: list[tuple[float, float, float]] = []  # (start, half-length, amplitude)
    t = LEAD_S
    split = 0.0
    for i, d in enumerate(DOUBLET_S):
        if i == len(DOUBLET_S) // 2:
            split = t - REST_S / 2
        edges.append((t, d, amplitude))
        t += 2 * d + REST_S
    total = t

    def signal(s: float) -> float | None:
        if s >= total:
            return None
        for start, d, a in edges:
            if start <= s < start + d:
                return a
            if start + d <= s < start + 2 * d:
                return -a
        return 0.0

    return signal, split, total


async def _excite(sup: Supervisor, cfg: IdentifyConfig, logs: dict[int, tuple[ExcitationLog, float]]) -> None:
    loop = sup.loop
    assert loop is not None
    unit = "deg/s" if cfg.run.output == "rates" else "deg"
    for axis in cfg.axes:
        signal, split, total = doublets(cfg.amplitude)
        log: ExcitationLog = []
        done = asyncio.Event()
        loop.excite(axis, signal, log, done.set)
        amp = math.degrees(cfg.amplitude)
        print(f"identifying {AXES[axis]}: doublets of ±{amp:g} {unit}, {total:.1f} s", flush=True)
        deadline = time.monotonic() + total + 5.0
        while not done.is_set():
            sup.mission_check()
            if time.monotonic() > deadline:
                raise IdentificationError(f"{AXES[axis]}: the excitation did not finish (is ATTITUDE streaming?)")
            await asyncio.sleep(0.05)
        if not log:
            raise IdentificationError(f"{AXES[axis]}: nothing was logged")
        logs[axis] = (log, log[0][0] / 1000.0 + split)
        t_end = time.monotonic() + REST_S  # the law holds the vehicle level before the next axis
        while time.monotonic() < t_end:
            sup.mission_check()
            await asyncio.sleep(0.05)


def _fit(output: str, log: ExcitationLog, split_s: float) -> LoopFit:
    t = [row[0] / 1000.0 for row in log]
    keep = [0] + [i for i in range(1, len(t)) if t[i] > t[i - 1]]  # one row per time_boot_ms
    ts, u, y = [t[i] for i in keep], [log[i][1] for i in keep], [log[i][2] for i in keep]
    fit = fit_first_order if output == "rates" else fit_second_order
    return fit(ts, u, y, split_s=split_s)


def _describe(axis: int, f: LoopFit) -> str:
    model = (f"tau {f.tau_s * 1000:.1f} ms" if f.order == 1
             else f"omega_n {f.omega_n_rad_s:.2f} rad/s, zeta {f.zeta:.2f}")
    return (f"{AXES[axis]:<6}{model}, gain {f.gain:.3f}, delay {f.delay_s * 1000:.0f} ms; "
            f"VAF fit {f.vaf_fit:.3f}, check {f.vaf_check:.3f} ({f.samples} samples)")


def _axis_delay(base: ParamSet, fits: dict[int, LoopFit], axis: int) -> float:
    """The axis' identified delay; for an axis not identified, the longest delay measured on the others (the
    link's and the estimator's share of it is every axis'), else the base file's."""
    if axis in fits:
        return fits[axis].delay_s
    return max((f.delay_s for f in fits.values()), default=base.inner_loop.delays_s[axis])


def _loop(output: str, fits: dict[int, LoopFit], base: ParamSet, axis: int) -> AxisLoop:
    """The loop the design is chosen for: the fit, or the base file's loop with the delay measured on the
    others for an axis not identified."""
    inner = base.inner_loop
    fit = fits.get(axis)
    if fit is None:
        return AxisLoop(output, _axis_delay(base, fits, axis), tau_s=inner.tau_s[axis],  # type: ignore[arg-type]
                        omega_n_rad_s=inner.omega_n_rad_s[axis], zeta=inner.zeta[axis])
    return AxisLoop(output, fit.delay_s, fit.gain, tau_s=fit.tau_s, omega_n_rad_s=fit.omega_n_rad_s,  # type: ignore[arg-type]
                    zeta=fit.zeta, residual=0.0 if math.isnan(fit.residual_rms) else fit.residual_rms)


def design_loops(base: ParamSet, output: str, fits: dict[int, LoopFit]) -> dict[str, AxisLoop]:
    """The loops the designs are chosen for: roll and pitch's (the slower of the two) and yaw's."""
    return {"roll_pitch": slower(_loop(output, fits, base, 0), _loop(output, fits, base, 1)),
            "yaw": _loop(output, fits, base, 2)}


def axis_base(base: ParamSet, name: str) -> DesignSpec:
    """The base design an axis group's choice is checked with and inherits (its pre-controller, ρ1, notch on d̂):
    yaw's own ``[design.yaw]`` where the base has one (D16), the base's ``[design]`` otherwise."""
    return base.yaw_design_spec if name == "yaw" and base.yaw_design_spec is not None else base.design_spec


def choose_designs(base: ParamSet, output: str, fits: dict[int, LoopFit], rate_hz: float) -> dict[str, Choice]:
    """Roll and pitch's design (for the slower of the two) and yaw's, chosen for the identified loops at the rate
    measured (:mod:`offboard.control.autodesign`); IdentificationError if either has no design with margin."""
    ts = 1.0 / rate_hz
    out: dict[str, Choice] = {}
    for name, loop in design_loops(base, output, fits).items():
        try:
            out[name] = choose_axis(loop, axis_base(base, name), ts, ratio_max=base.ndo_ratio_max)
        except DesignError as exc:
            raise IdentificationError(f"{name.replace('_', ' and ')}: {exc}; nothing written") from None
    return out


def design_file(base: ParamSet, output: str, fits: dict[int, LoopFit], rate_hz: float, flavour: str,
                out: Path, choices: dict[str, Choice] | None = None, *,
                gyro_lowpass_hz: float | None = None,
                still_air: list[StillAirTry] | None = None) -> dict[str, Any]:
    """The base file's TOML with the identified inner loop, the design chosen for it per axis group (D17) and
    the record of the fits and the choice (validated)."""
    src = resolve_param_path(base.name) if base.path is None else base.path
    raw: dict[str, Any] = tomllib.loads(src.read_text(encoding="utf-8"))
    choices = choices or choose_designs(base, output, fits, rate_hz)
    inner = dict(raw.get("inner_loop", {}))
    inner["output"] = output
    if output == "rates":
        tau = list(base.inner_loop.tau_s)
        for axis, f in fits.items():
            tau[axis] = round(f.tau_s, 5)
        inner["tau_s"] = tau
        gain = list(base.inner_loop.rate_gain)
        for axis, f in fits.items():
            gain[axis] = round(min(5.0, max(0.2, f.gain)), 4)
        inner["rate_gain"] = gain  # the model carries K: the law cancels what the loop really answers
    else:
        inner.pop("att_gain", None)
        wn, zeta = list(base.inner_loop.omega_n_rad_s), list(base.inner_loop.zeta)
        for axis, f in fits.items():  # axes not identified keep the base design's values
            wn[axis], zeta[axis] = round(f.omega_n_rad_s, 4), round(f.zeta, 4)
        inner["omega_n_rad_s"], inner["zeta"] = wn, zeta
    inner["delay_s"] = round(max(_axis_delay(base, fits, 0), _axis_delay(base, fits, 1)), 4)  # the longer one
    inner["yaw_delay_s"] = round(_axis_delay(base, fits, 2), 4)
    raw["inner_loop"] = inner
    # The file states the rate it was identified and checked at (a design chosen at 250 Hz may have no margin at
    # the base's 100 Hz), so `offboard run --params FILE` asks for that rate; within the service's tolerance
    # the base's own period is kept (PX4's 99.9 Hz stays 10 ms).
    ts = base.design_spec.ts_s
    if abs(rate_hz * ts - 1.0) > RATE_TOLERANCE:
        ts = round(1.0 / rate_hz, 6)
    if "controller" in raw:
        raw["controller"] = dict(raw["controller"]) | {"ts_s": ts}
    design: dict[str, Any] = {"ts_s": ts}
    for name, c in choices.items():
        poles = {"model_poles_rad_s": [-2.0 * c.bandwidth_rad_s] * 2,
                 "closed_loop_poles_rad_s": [-c.bandwidth_rad_s] * 2,
                 "ndo_pole_rad_s": round(-c.ndo_ratio * c.bandwidth_rad_s, 6)}
        spec, tilt = axis_base(base, name), base.design_spec
        # the base's notch on d̂ (D21), pre-controller and ρ1 for this group: the choice was checked with them.
        # [design.yaw] inherits [design]'s keys, so yaw states its own where they differ (a notch of 0 is none)
        if spec.ndo_notch_hz or (name == "yaw" and tilt.ndo_notch_hz):
            poles |= {"ndo_notch_hz": spec.ndo_notch_hz, "ndo_notch_bw_hz": spec.ndo_notch_bw_hz}
        if name == "roll_pitch":
            design |= poles | {"model_numerator": "unity_dc", "precontroller": spec.precontroller}
            if spec.rho[0] != 1.0:
                design["rho1"] = spec.rho[0]
        else:
            if spec.precontroller != tilt.precontroller:
                poles["precontroller"] = spec.precontroller
            if spec.rho[0] != tilt.rho[0]:
                poles["rho1"] = spec.rho[0]
            design["yaw"] = poles
    raw["design"] = design
    raw["interpretation"] = dict(raw.get("interpretation", {})) | {"model": MODEL_READING[output]}  # the output's
    raw["name"] = out.stem
    raw["description"] = (f"{base.name} on the {output} loop identified on a {flavour} vehicle at {rate_hz:.0f} Hz, "
                          "poles chosen for it per axis group")
    record: dict[str, Any] = {
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "autopilot": flavour,
        "output": output,
        "attitude_rate_hz": round(rate_hz, 2),
    }
    if gyro_lowpass_hz is not None:  # the autopilot's gyro filter the loop was flown with (gyro_filter.py)
        record["gyro_lowpass_hz"] = round(gyro_lowpass_hz, 3)
    for axis, f in fits.items():
        entry = {"gain": round(f.gain, 4), "delay_s": round(f.delay_s, 4), "vaf_fit": round(f.vaf_fit, 4),
                 "vaf_check": round(f.vaf_check, 4), "samples": f.samples,
                 "residual_rms": round(f.residual_rms, 5)}
        if f.order == 1:
            entry["tau_s"] = round(f.tau_s, 5)
        else:
            entry |= {"omega_n_rad_s": round(f.omega_n_rad_s, 4), "zeta": round(f.zeta, 4)}
        record[AXES[axis]] = entry
    record["design"] = {name: c.record() for name, c in choices.items()}
    if still_air:  # the designs flown in still air, in order; the last is the one written (still_air.py)
        record["still_air"] = [t.record() for t in still_air]
    raw["identification"] = record
    parse_param_set(raw, out)  # the core's checks: a design that cannot fly is not written
    return raw


def _write_atomically(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("wb") as f:
            tomli_w.dump(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror}") from None


STILL_SETTLE_S = 1.0  # after each switch (design, NDO off), before a still-air window counts


async def _hold(sup: Supervisor, seconds: float) -> list[Vec3]:
    """The hold's errors over ``seconds`` of the autopilot's clock, after :data:`STILL_SETTLE_S`."""
    loop = sup.loop
    assert loop is not None
    errors: list[Vec3] = []
    start: list[int] = []
    done = asyncio.Event()

    def tap(t_ms: int, err: Vec3) -> None:
        if not start:
            start.append(t_ms)
        age_s = (t_ms - start[0]) / 1000.0
        if age_s >= STILL_SETTLE_S + seconds:
            done.set()
        elif age_s >= STILL_SETTLE_S:
            errors.append(err)

    loop.error_tap = tap
    try:
        deadline = time.monotonic() + 3.0 * (STILL_SETTLE_S + seconds) + 5.0  # a SITL slower than real time
        while not done.is_set():
            sup.mission_check()
            if time.monotonic() > deadline:
                raise IdentificationError("the still-air check did not finish (is ATTITUDE streaming?)")
            await asyncio.sleep(0.05)
    finally:
        loop.error_tap = None
    if not errors:
        raise IdentificationError("the still-air check received no attitude (is ATTITUDE streaming?)")
    return errors


async def _fly_still(sup: Supervisor, flown: ParamSet, chosen: dict[str, Choice], seconds: float) -> StillAirTry:
    """Fly ``flown`` (the file as it would be written) in still air with its NDO, then without it. Applied like a
    ground station's parameter sets: checked, bumpless, and served (the table shows what flies)."""
    loop, live = sup.loop, sup.live
    assert loop is not None and live is not None
    _, ctl = flight_controller(flown, sup.config.output, loop.controller.ts_s, loop.vertical.hover_thrust)
    tuner = sup.tuner_for(flown, ctl.design)
    live.apply(tuner.build(tuner.flown))
    live.replace_tuner(tuner)
    with_ndo = await _hold(sup, seconds)
    tuner.apply_all({"NDO_ON": 0})
    without = await _hold(sup, seconds)
    tilt, yaw = chosen["roll_pitch"], chosen["yaw"]
    rate = sup.measured_rate_hz or 1.0 / loop.controller.ts_s
    return StillAirTry(-tilt.ndo_ratio * tilt.bandwidth_rad_s, -yaw.ndo_ratio * yaw.bandwidth_rad_s,
                       hold_of(with_ndo), hold_of(without), mode_of(with_ndo, without, rate))


def _describe_try(t: StillAirTry) -> str:
    r = t.record()
    text = (f"still air, NDO {r['ndo_pole_rad_s']:g} / yaw {r['yaw_ndo_pole_rad_s']:g} rad/s: tilt RMS "
            f"{r['tilt_rms_deg']:.4f} deg ({r['tilt_rms_no_ndo_deg']:.4f} without the NDO), yaw "
            f"{r['yaw_rms_deg']:.4f} deg ({r['yaw_rms_no_ndo_deg']:.4f}): {r['verdict']}")
    m = t.mode
    if m is not None and m.excited:  # what the fit cannot hold, measured (still_air.py); a notch is the user's call
        text += (f"; the observer excites a {m.freq_hz:.1f} Hz mode of the loop below ({100 * m.share:.0f} % of the "
                 f"tilt power, {min(m.excess, 999.0):.0f}x the power there without it): a notch on d-hat there is "
                 "[design] ndo_notch_hz / ndo_notch_bw_hz (D21)")
    return text


async def _still_air_check(sup: Supervisor, cfg: IdentifyConfig, fits: dict[int, LoopFit],
                           chosen: dict[str, Choice], lowpass_hz: float | None,
                           pool: ProcessPoolExecutor) -> list[StillAirTry]:
    """Fly the chosen design in still air, with and without its NDO; slow an observer that flew worse than none
    and fly again (:mod:`offboard.control.still_air`). ``chosen`` ends as the design to write; the margin
    checks of a slower observer run in ``pool``, off the control loop's event loop."""
    assert sup.spec is not None and sup.measured_rate_hz is not None
    base, rate, output = sup.pset, sup.measured_rate_hz, cfg.run.output
    loops = design_loops(base, output, fits)
    tries: list[StillAirTry] = []
    for _ in range(MAX_TRIES):
        raw = design_file(base, output, fits, rate, sup.spec.name, cfg.out, chosen, gyro_lowpass_hz=lowpass_hz)
        print(f"flying the design in still air: {cfg.still_s:g} s with the NDO, {cfg.still_s:g} s without",
              flush=True)
        t = await _fly_still(sup, parse_param_set(raw, cfg.out), chosen, cfg.still_s)
        tries.append(t)
        print(_describe_try(t), flush=True)
        if not (t.tilt_worse or t.yaw_worse):
            return tries
        for name, worse in (("roll_pitch", t.tilt_worse), ("yaw", t.yaw_worse)):
            if not worse:
                continue
            try:
                chosen[name] = await asyncio.get_running_loop().run_in_executor(
                    pool, slowed_observer, chosen[name], loops[name], axis_base(base, name), 1.0 / rate,
                    BACKOFF)
            except DesignError as exc:
                raise IdentificationError(
                    f"{name.replace('_', ' and ')}: the observer flew worse than none in still air and {exc}: "
                    "nothing written"
                ) from None
    raise IdentificationError(
        f"the observer flew worse than none in still air with each of {MAX_TRIES} designs (the last: "
        f"{_describe_try(tries[-1])}): nothing written; fly calmer air, or --still-check 0 to skip the check"
    )


def fits_of(output: str, logs: dict[int, tuple[ExcitationLog, float]]) -> dict[int, LoopFit]:
    """Each axis' fit (seconds of CPU: the mission runs it in a worker process)."""
    return {axis: _fit(output, log, split) for axis, (log, split) in logs.items()}


def _check_fits(cfg: IdentifyConfig, fits: dict[int, LoopFit]) -> None:
    """Print each axis' fit; IdentificationError if any is too poor."""
    for axis, f in fits.items():
        print(_describe(axis, f), flush=True)
        if abs(f.gain - 1.0) > 0.1:
            print(f"{AXES[axis]}: gain {f.gain:.2f} is not 1: the loop may be saturating or the setpoint "
                  "clamped — a smaller --amplitude keeps it linear", flush=True)
    poor = [AXES[a] for a, f in fits.items() if not f.acceptable(cfg.min_vaf)]
    if poor:
        raise IdentificationError(
            f"fit too poor on {', '.join(poor)} (VAF on the check doublets < {cfg.min_vaf:g}): nothing written; "
            "fly calmer air, a larger --amplitude, or check the output mode"
        )


def _print_choices(choices: dict[str, Choice]) -> None:
    for name, c in choices.items():
        print(f"design {name.replace('_', ' and ')}: closed loop -{c.bandwidth_rad_s:g} rad/s (double), model "
              f"-{2 * c.bandwidth_rad_s:g}, NDO -{c.ndo_ratio * c.bandwidth_rad_s:g}; margin to "
              f"{c.checked_delay_samples} samples of delay ({len(c.rejected)} faster refused)", flush=True)


def run_identification(pset: ParamSet, cfg: IdentifyConfig, serve: Callable[[Supervisor], int],
                       report: Callable[[dict[str, Any]], None] | None = None) -> int:
    """Fly the excitation (through ``serve``, the process's signal-handling runner), fit, choose the design, fly
    it in still air with and without its NDO (``cfg.still_s`` > 0), write the file; ``report`` gets the fits
    and the choice as plain data (``--json``)."""
    if cfg.run.output not in ("rates", "attitude"):
        raise UsageError("offboard identify flies --output rates or attitude (the loops under them)")
    logs: dict[int, tuple[ExcitationLog, float]] = {}
    fits: dict[int, LoopFit] = {}
    chosen: dict[str, Choice] = {}
    tries: list[StillAirTry] = []
    lowpass: list[float | None] = [None]

    async def mission(sup: Supervisor) -> None:
        assert sup.spec is not None and sup.measured_rate_hz is not None
        lowpass[0] = await read_gyro_lowpass(sup.session, sup.spec.name)  # recorded with the fit (gyro_filter.py)
        await _excite(sup, cfg, logs)
        if len(logs) != len(cfg.axes):
            return
        # the autopilot holds the vehicle while the design is computed: the base design flies only the
        # doublets' rests, as before (a base far off the vehicle — the bridge with a 100 ms delay — rang into
        # an oscillation in the seconds the computation takes)
        held = await sup.pause("computing the design")
        # the fits and the margin checks take seconds of CPU: in another process, so this one keeps the
        # link (heartbeats, standby setpoints) alive meanwhile (1.5 s per fit, 5 s of checks on 2 cores)
        run = asyncio.get_running_loop().run_in_executor
        pool = parent_bound_pool(1, multiprocessing.get_context("spawn"))  # not left behind by a SIGKILL
        try:
            fits.update(await run(pool, fits_of, cfg.run.output, logs))
            _check_fits(cfg, fits)
            # no --params: the autopilot's own preset, picked at the handshake, is the file's base
            chosen.update(await run(pool, choose_designs, sup.pset, cfg.run.output, fits, sup.measured_rate_hz))
            _print_choices(chosen)
            if sup.stop_requested:
                raise IdentificationError("stopped before the end: nothing written")
            if cfg.still_s <= 0:
                return
            why_not = await sup.resume_control(held)
            if why_not is not None:
                print(f"still-air check skipped: {why_not}; fly the file with offboard run and compare NDO_ON 1 "
                      "and 0 in still air before you rely on it", flush=True)
                return
            tries.extend(await _still_air_check(sup, cfg, fits, chosen, lowpass[0], pool))
        finally:  # not waiting for a computation a stop request abandoned (Ctrl-C while the autopilot holds)
            pool.shutdown(wait=False, cancel_futures=True)

    sup = Supervisor(pset, cfg.run, mission=mission)
    code = serve(sup)
    if code != 0 or len(logs) != len(cfg.axes) or not chosen:
        what = "every axis was flown" if len(logs) != len(cfg.axes) else "the design was chosen"
        raise IdentificationError(f"stopped before {what}: nothing written")
    assert sup.spec is not None and sup.measured_rate_hz is not None
    if len(tries) > 1:  # an observer was slowed: what is written
        _print_choices(chosen)
    data = design_file(sup.pset, cfg.run.output, fits, sup.measured_rate_hz, sup.spec.name, cfg.out, chosen,
                       gyro_lowpass_hz=lowpass[0], still_air=tries)
    _write_atomically(cfg.out, data)
    if report is not None:
        report({"file": str(cfg.out), "output": cfg.run.output, "identification": data["identification"],
                "design": data["design"], "inner_loop": data["inner_loop"]})
    print(f"wrote {cfg.out}: fly it with offboard run --params {cfg.out} --output {cfg.run.output}", flush=True)
    return 0

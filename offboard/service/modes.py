"""One factory: output mode → the model of the loop below us, the MAVLink encoder, the command limits.

The architecture's table (shared/design/architecture.md): the law (24), the pre-controller and
the NDO are written once; only the model of what sits under ``u`` changes.

| mode       | u                          | model                                  | message                     |
|------------|----------------------------|----------------------------------------|-----------------------------|
| actuator   | moment channels (N, N·m)   | rigid body, Appendix A                 | SET_ACTUATOR_CONTROL_TARGET |
| rates      | Euler-rate setpoint, rad/s | rate loop, Ξ̈ = (u − Ξ̇)/τ               | SET_ATTITUDE_TARGET mask 128 |
| attitude   | Euler-angle setpoint, rad  | attitude loop, 2nd order (ω_n, ζ)      | SET_ATTITUDE_TARGET mask 7   |
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.control.controller import AttitudeController, Law
from offboard.control.errors import DesignError, ParameterError
from offboard.control.model import AttitudeLoopModel, PlantModel, RateLoopModel, TorqueModel, Vec3
from offboard.control.params import InnerLoopConfig, ParamSet
from offboard.control.vehicle import VehicleParams
from offboard.errors import UsageError
from offboard.service.output import ActuatorOutput, AttitudeOutput, OutputEncoder, RatesOutput

__all__ = ["LAW_OUTPUT", "OUTPUT_MODES", "OutputSetup", "check_law", "flight_controller", "output_setup"]

OUTPUT_MODES = ("actuator", "rates", "attitude")
LAW_OUTPUT = {"p": "rates", "autopilot": "attitude"}  # the output mode each baseline flies


def check_law(law: str, output: str) -> None:
    """UsageError unless ``law`` can fly in ``output`` mode (the P loop sends rates, the autopilot's own loop
    takes attitude setpoints)."""
    need = LAW_OUTPUT.get(law)
    if need is not None and output != need:
        raise UsageError(f"--law {law} flies --output {need} (got --output {output})")


@dataclass(frozen=True, slots=True)
class OutputSetup:
    name: str
    model: PlantModel
    encoder: OutputEncoder
    u_limit: Vec3  # what the controller may ask for, per axis (its anti-windup knows it)


def output_setup(
    name: str,
    inner: InnerLoopConfig,
    ts_s: float,
    *,
    vehicle: VehicleParams | None = None,
    u_scale: float = 24.0,
    u_limit: Vec3 | None = None,
    hover_thrust: float = 0.5,
) -> OutputSetup:
    """The model, encoder and limits of output mode ``name`` at sampling time ``ts_s``.

    ``vehicle`` (the controller's belief) and ``u_scale`` (the channel value sent as ±1) are for
    ``actuator`` only; ``u_limit`` overrides the mode's default limits.
    """
    if name == "rates":
        lim = inner.rate_limit_rad_s
        return OutputSetup(
            name,
            RateLoopModel(inner.tau_s, ts_s, inner.rate_gain),
            RatesOutput(lim, hover_thrust=hover_thrust),
            u_limit or (lim, lim, lim),
        )
    if name == "attitude":
        tilt = inner.tilt_limit_rad
        return OutputSetup(
            name,
            AttitudeLoopModel(inner.omega_n_rad_s, inner.zeta, ts_s),
            AttitudeOutput(tilt, hover_thrust=hover_thrust),
            u_limit or (tilt, tilt, math.inf),
        )
    if name == "actuator":
        if vehicle is None:
            raise UsageError("actuator output needs the vehicle's parameters ([vehicle] in the parameter file)")
        return OutputSetup(
            name,
            TorqueModel(vehicle, ts_s),
            ActuatorOutput(u_scale, hover_thrust=hover_thrust),
            u_limit or (u_scale, u_scale, u_scale),
        )
    raise UsageError(f"output mode must be one of {', '.join(OUTPUT_MODES)}, got {name!r}")


def flight_controller(
    pset: ParamSet, output: str, ts_s: float, hover_thrust: float, *, law: Law = "paper",
    p_gain: Vec3 = (0.0, 0.0, 0.0), ndo: bool = True,
) -> tuple[OutputSetup, AttitudeController]:
    """The setup and the controller ``pset`` flies in ``output`` mode at ``ts_s`` (DesignError if it cannot);
    ``law``/``p_gain``: a baseline instead of the paper's law (:mod:`offboard.control.baseline`)."""
    check_law(law, output)
    sat = pset.limits.saturation[0]
    setup = output_setup(
        output, pset.inner_loop, ts_s, vehicle=pset.controller_vehicle,
        u_scale=sat if math.isfinite(sat) else 24.0, hover_thrust=hover_thrust,
    )
    try:
        ctl = AttitudeController(
            pset.design_at(ts_s),
            setup.model,
            u_limit=setup.u_limit,
            d_hat_bound_rad_s2=pset.limits.d_hat_bound_rad_s2,
            delay_samples=pset.inner_loop.delay_samples(ts_s) if output != "actuator" else 0,
            attitude_filter_s=pset.attitude_filter_s,
            attitude_bias=pset.rate_bias,
            ndo_residual=pset.ndo_residual,
            law=law,
            p_gain=p_gain,
            disturbance="ndo" if ndo else "none",
        )
    except (DesignError, ParameterError) as exc:
        raise DesignError(f"the design cannot fly at {1.0 / ts_s:.1f} Hz: {exc}") from None
    return setup, ctl

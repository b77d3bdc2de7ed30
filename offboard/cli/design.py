"""`offboard design`: print a parameter set's design (poles, pre-controller, checks, delay margins)."""

from __future__ import annotations

import argparse
import json

from offboard.cli.common import EXIT_OK, Subparsers, positive_float

__all__ = ["add_parser", "run"]


def add_parser(sub: Subparsers) -> None:
    des = sub.add_parser("design", help="print a parameter set's design (poles, pre-controller, checks)")
    des.add_argument("--params", default="paper")
    des.add_argument("--ts", type=positive_float)
    des.add_argument("--output", choices=["actuator", "rates", "attitude"],
                     help="the loop below (default: the file's [inner_loop] output, else actuator): sets the model "
                     "the delay margin is computed on")


def run(args: argparse.Namespace) -> int:
    from offboard.control.margins import axis_delay_margins
    from offboard.control.params import load_param_set
    from offboard.service.modes import output_setup

    pset = load_param_set(args.params)
    design = pset.design_at(args.ts)
    output = args.output or pset.inner_loop.output or "actuator"
    model = output_setup(output, pset.inner_loop, design.ts_s, vehicle=pset.controller_vehicle).model
    summary = design.summary()
    n_max = 30
    predicted = pset.inner_loop.delay_samples(design.ts_s) if output != "actuator" else (0, 0, 0)
    per_axis = {
        src: axis_delay_margins(design, model, source=src, n_max=n_max, predicted_samples=predicted)
        for src in ("ndo", "none")
    }

    def worst(ms: tuple[int | None, ...]) -> int | None:
        return None if any(m is None for m in ms) else min(m for m in ms if m is not None)

    margins = {k: worst(v) for k, v in per_axis.items()}
    summary["delay_margin"] = {
        "output": output,
        "note": f"largest command delay (samples) from which the loop on its own model still returns to rest; "
        f"{n_max} means at least {n_max}; the predictor assumes predicted_samples ([inner_loop] delay_s, "
        "yaw_delay_s); samples/seconds: the worst axis, per_axis: roll, pitch, yaw",
        "predicted_samples": list(predicted),
        "samples": {"ndo": margins["ndo"], "no_ndo": margins["none"]},
        "seconds": {k: (None if v is None else round(v * design.ts_s, 6)) for k, v in
                    (("ndo", margins["ndo"]), ("no_ndo", margins["none"]))},
        "per_axis": {"ndo": list(per_axis["ndo"]), "no_ndo": list(per_axis["none"])},
    }
    print(json.dumps(summary, indent=2))
    return EXIT_OK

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
    from offboard.control.margins import delay_margin
    from offboard.control.params import load_param_set
    from offboard.service.modes import output_setup

    pset = load_param_set(args.params)
    design = pset.design_at(args.ts)
    output = args.output or pset.inner_loop.output or "actuator"
    model = output_setup(output, pset.inner_loop, design.ts_s, vehicle=pset.controller_vehicle).model
    summary = design.summary()
    n_max = 30
    predicted = pset.inner_loop.delay_samples(design.ts_s) if output != "actuator" else 0
    margins = {
        src: delay_margin(design, model, source=src, n_max=n_max, predicted_samples=predicted)
        for src in ("ndo", "none")
    }
    summary["delay_margin"] = {
        "output": output,
        "note": f"largest command delay (samples) from which the loop on its own model still returns to rest; "
        f"{n_max} means at least {n_max}; the predictor assumes predicted_samples ([inner_loop] delay_s)",
        "predicted_samples": predicted,
        "samples": {"ndo": margins["ndo"], "no_ndo": margins["none"]},
        "seconds": {k: (None if v is None else round(v * design.ts_s, 6)) for k, v in
                    (("ndo", margins["ndo"]), ("no_ndo", margins["none"]))},
    }
    print(json.dumps(summary, indent=2))
    return EXIT_OK

"""`offboard sweep report`: the maps and the summary, drawn from runs.parquet alone.

Per design (params) and variant, along each swept axis: the fraction of runs that stayed stable at each
value, the range of values over which every run was stable (the stability margin along that axis), and
the worst case found (largest peak error among stable runs; every diverged run). Figures (PNG): the
stability region over the first two axes, the peak error over them, and the NDO / no-NDO peak ratio.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from offboard.campaign.config import AXES

__all__ = ["draw_maps", "summarize"]


def _rows(table: Any) -> list[dict[str, Any]]:
    return table.to_pylist()  # type: ignore[no-any-return]


def _variants(cols: list[str]) -> list[str]:
    return [c.removesuffix("_stable") for c in cols if c.endswith("_stable")]


def summarize(table: Any) -> dict[str, Any]:
    cols = list(table.column_names)
    axes = [c for c in cols if c in AXES]
    rows = [r for r in _rows(table) if r.get("error") is None]
    out: dict[str, Any] = {"runs": table.num_rows, "failed": table.num_rows - len(rows), "axes": axes, "designs": {}}
    for params in sorted({r["params"] for r in rows}):
        mine = [r for r in rows if r["params"] == params]
        d: dict[str, Any] = {}
        for v in _variants(cols):
            along: dict[str, Any] = {}
            for a in axes:
                by: dict[float, list[bool]] = defaultdict(list)
                for r in mine:
                    by[float(r[a])].append(bool(r[f"{v}_stable"]))
                values = sorted(by)
                frac = {x: sum(by[x]) / len(by[x]) for x in values}
                all_stable = [x for x in values if frac[x] == 1.0]
                first_unstable_above = next((x for x in values if all_stable and x > max(all_stable)
                                             and frac[x] < 1.0), None)
                first_unstable_below = next((x for x in reversed(values) if all_stable and x < min(all_stable)
                                             and frac[x] < 1.0), None)
                along[a] = {
                    "stable_fraction": {repr(x): round(frac[x], 4) for x in values},
                    "all_stable_from": min(all_stable) if all_stable else None,
                    "all_stable_to": max(all_stable) if all_stable else None,
                    "first_unstable_above": first_unstable_above,
                    "first_unstable_below": first_unstable_below,
                }
            stable = [r for r in mine if r[f"{v}_stable"]]
            worst = max(stable, key=lambda r: r[f"{v}_peak_deg"] or 0.0, default=None)
            d[v] = {
                "stable_fraction": round(len(stable) / len(mine), 4) if mine else None,
                "along": along,
                "worst_stable": None if worst is None else {
                    "run_id": worst["run_id"], "peak_deg": worst[f"{v}_peak_deg"], **{a: worst[a] for a in axes}},
                "diverged_runs": [r["run_id"] for r in mine if not r[f"{v}_stable"]][:50],
            }
        out["designs"][params] = d
    return out


def draw_maps(table: Any, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols = list(table.column_names)
    axes = [c for c in cols if c in AXES]
    rows = [r for r in _rows(table) if r.get("error") is None]
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    variants = _variants(cols)
    if not axes or not rows:
        return written
    ax_x = axes[0]
    ax_y = axes[1] if len(axes) > 1 else None
    for params in sorted({r["params"] for r in rows}):
        mine = [r for r in rows if r["params"] == params]
        xs = sorted({float(r[ax_x]) for r in mine})
        ys = sorted({float(r[ax_y]) for r in mine}) if ax_y else [0.0]

        def grid(value: Any, rs: list[dict[str, Any]] = mine, xs_: list[float] = xs,
                 ys_: list[float] = ys) -> np.ndarray:
            g = np.full((len(ys_), len(xs_)), math.nan)
            acc: dict[tuple[int, int], list[float]] = defaultdict(list)
            for r in rs:
                i = ys_.index(float(r[ax_y])) if ax_y else 0
                j = xs_.index(float(r[ax_x]))
                x = value(r)
                if x is not None and not (isinstance(x, float) and math.isnan(x)):
                    acc[(i, j)].append(float(x))
            for (i, j), vals in acc.items():
                g[i, j] = sum(vals) / len(vals)
            return g

        panels = [(f"stable fraction — {v}", grid(lambda r, v=v: float(bool(r[f"{v}_stable"]))), "RdYlGn")
                  for v in variants]
        panels += [(f"peak error (deg) — {v}", grid(lambda r, v=v: r[f"{v}_peak_deg"]), "viridis") for v in variants]
        if "ndo" in variants and "no_ndo" in variants:
            def ratio(r: dict[str, Any]) -> float | None:
                a, b = r["no_ndo_peak_deg"], r["ndo_peak_deg"]
                return a / b if a is not None and b else None
            panels.append(("no-NDO / NDO peak ratio", grid(ratio), "magma"))
        fig, axs = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
        for axp, (title, g, cmap) in zip(axs[0], panels, strict=True):
            im = axp.imshow(g, origin="lower", aspect="auto", cmap=cmap,
                            extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))
            axp.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], rotation=45, fontsize=7)
            axp.set_yticks(range(len(ys)), [f"{y:g}" for y in ys] if ax_y else [""], fontsize=7)
            axp.set_xlabel(ax_x)
            if ax_y:
                axp.set_ylabel(ax_y)
            axp.set_title(title, fontsize=9)
            fig.colorbar(im, ax=axp, shrink=0.8)
        fig.suptitle(f"{params}: over {ax_x}" + (f" × {ax_y}" if ax_y else ""))
        fig.tight_layout()
        path = out / f"map_{params.replace('/', '_')}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written

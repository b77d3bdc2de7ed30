"""Figures laid out like the paper's Figs. 3–5: one PNG per Euler angle.

Rows: angle, angle rate, real vs estimated disturbance, control signal. Columns: (a) 0–5 s,
(b) 5–8 s, (c) 8–end, the three phases of the Sec. VI disturbance schedule. The three
variants are overlaid with the paper's line styles.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offboard.experiments.experiment import ExperimentResult
from offboard.experiments.metrics import AXES

__all__ = ["write_figures"]

_STYLE = {
    "ndo": {"color": "tab:blue", "linestyle": "-.", "label": "with NDO"},
    "no_ndo": {"color": "black", "linestyle": "--", "label": "without NDO"},
    "full_info": {"color": "tab:red", "linestyle": "--", "label": "without NDO, full disturbance information"},
}
_SYMBOL = {"roll": ("φ", "2"), "pitch": ("θ", "3"), "yaw": ("ψ", "4")}
_U_UNIT = {"roll": "N", "pitch": "N", "yaw": "N·m"}


def write_figures(
    result: ExperimentResult, out_dir: str | Path, prefix: str = "fig", where: str = "offline"
) -> list[Path]:
    """Write ``{prefix}_roll.png``, ``_pitch.png``, ``_yaw.png`` into ``out_dir``; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dur = result.scenario.duration_s
    phases = [(0.0, min(5.0, dur), "(a)"), (5.0, min(8.0, dur), "(b)"), (8.0, dur, "(c)")]
    phases = [p for p in phases if p[1] > p[0]]
    unit = {"torque": "N·m", "acceleration": "rad/s²", "channel": "N"}[result.scenario.disturbance_unit]
    paths: list[Path] = []
    for axis, name in enumerate(AXES):
        sym, idx = _SYMBOL[name]
        fig, axes = plt.subplots(4, len(phases), figsize=(4.2 * len(phases), 9.5), squeeze=False)
        for col, (lo, hi, tag) in enumerate(phases):
            for vname, tr in result.traces.items():
                sel = (tr.t_s >= lo) & (tr.t_s <= hi)
                if not sel.any():
                    continue
                t = tr.t_s[sel]
                st = _STYLE[vname]
                axes[0][col].plot(t, tr.error_deg[sel, axis], lw=1.0, **st)
                axes[1][col].plot(t, np.degrees(tr.euler_rate_rad_s[sel, axis]), lw=1.0, **st)
                if vname == "ndo":
                    axes[2][col].plot(t, tr.d_true[sel, axis], color="tab:red", lw=1.2, label=f"real d{idx}")
                    axes[2][col].plot(
                        t, tr.d_hat[sel, axis], color="tab:blue", linestyle="-.", lw=1.0, label=f"estimated d̂{idx}"
                    )
                axes[3][col].plot(t, tr.u[sel, axis], lw=1.0, **st)
            axes[0][col].set_title(f"{tag} {lo:g}–{hi:g} s")
            axes[3][col].set_xlabel("t (s)")
        axes[0][0].set_ylabel(f"{sym} (deg)")
        axes[1][0].set_ylabel(f"d{sym}/dt (deg/s)")
        axes[2][0].set_ylabel(f"d{idx} ({unit})")
        axes[3][0].set_ylabel(f"u{idx} ({_U_UNIT[name]})")
        for row in axes:
            for a in row:
                a.grid(True, alpha=0.3)
        axes[0][-1].legend(fontsize=7, loc="best")
        axes[2][-1].legend(fontsize=7, loc="best")
        fig.suptitle(f"{name} — {result.pset.name} (T = {result.scenario.ts_s * 1e3:g} ms, {where})")
        fig.tight_layout()
        path = out / f"{prefix}_{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths

"""PNG plots a person can read: neck growth with regimes, calibration ensembles, comparisons."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

REGIME_COLOURS = {1: "#c7e9c0", 2: "#fdd0a2", 3: "#c6dbef"}
REGIME_NAMES = {1: "1 adhesive (JKR)", 2: "2 visco-elastic", 3: "3 viscous"}


def _shade_regimes(ax, t: np.ndarray, regime: np.ndarray) -> None:
    start = 0
    for k in range(1, len(t) + 1):
        if k == len(t) or regime[k] != regime[start]:
            r = int(regime[start])
            if r in REGIME_COLOURS:
                ax.axvspan(t[start], t[min(k, len(t) - 1)], color=REGIME_COLOURS[r], alpha=0.6, lw=0,
                           label=f"regime {REGIME_NAMES[r]}")
            start = k
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(unique.values(), unique.keys(), loc="lower right", fontsize=8)


def plot_curve(curve, path: Path, *, times: dict | None = None, data=None) -> None:
    """a/R against t with the regimes shaded and the characteristic times marked."""
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    _shade_regimes(ax, curve.time_s, curve.regime)
    ax.plot(curve.time_s, curve.neck_ratio, "k-", lw=1.8, label="DEM (LIGGGHTS)")
    if data is not None:
        ax.plot(data.time_s, data.neck_ratio, "o", color="C3", label=f"measured {data.label}")
    if times:
        if times.get("t_vis_s") is not None:
            ax.axvline(times["t_vis_s"], color="C0", ls="--", lw=1)
            ax.annotate(f"t_vis = {times['t_vis_s']:.3g} s", (times["t_vis_s"], 0.05), fontsize=8, color="C0")
        if times.get("t_neck_ratio_1_s") is not None:
            ax.axhline(1.0, color="grey", ls=":", lw=1)
            ax.annotate(f"a/R = 1 at {times['t_neck_ratio_1_s']:.3g} s", (times["t_neck_ratio_1_s"], 1.02),
                        fontsize=8)
    p = curve.params
    ax.set_title(f"R = {p.radius * 1e6:.4g} µm, C1 = {p.fluidity:.4g}, δc = {p.separation_distance:.4g} m, "
                 f"{p.formulation}", fontsize=9)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("neck ratio a/R [-]")
    ax.set_xlim(curve.time_s[0], curve.time_s[-1])
    ax.set_ylim(0, max(1.35, float(np.nanmax(curve.neck_ratio)) * 1.05))
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(unique.values(), unique.keys(), loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

"""PNG plots a person can read: neck growth with regimes, calibration ensembles, comparisons."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sinterflow.fileio import save_figure  # noqa: E402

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
    save_figure(fig, path)
    plt.close(fig)


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, quantiles) -> np.ndarray:
    """Quantiles along axis 0 of values (N, T) with sample weights (N,)."""
    order = np.argsort(values, axis=0)
    out = np.empty((len(quantiles), values.shape[1]))
    for j in range(values.shape[1]):
        v = values[order[:, j], j]
        w = np.cumsum(weights[order[:, j]])
        w = w / w[-1]
        out[:, j] = np.interp(quantiles, w, v)
    return out


def plot_parameter_space(values, weights, names, lower, upper, log_scale, path: Path, *, title: str = "") -> None:
    """Samples in the (δc, C1) plane coloured by posterior weight."""
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    x = values[:, 0]
    y = values[:, 1] if values.shape[1] > 1 else np.zeros_like(x)
    sizes = 15 + 285 * np.asarray(weights) / max(float(np.max(weights)), 1e-300)  # area grows with the weight
    sc = ax.scatter(x, y, c=weights, cmap="viridis", s=sizes, edgecolors="k", linewidths=0.3)
    best = int(np.argmax(weights))
    ax.plot(x[best], y[best], "r*", ms=14, label="most probable")
    fig.colorbar(sc, ax=ax, label="posterior weight [-]")
    units = {"separation_distance": "δc [m]", "fluidity": "C1 [1/(Pa s)]"}
    ax.set_xlabel(units.get(names[0], names[0]))
    if len(names) > 1:
        ax.set_ylabel(units.get(names[1], names[1]))
        if log_scale[1]:
            ax.set_yscale("log")
        ax.set_ylim(lower[1], upper[1])
    if log_scale[0]:
        ax.set_xscale("log")
    ax.set_xlim(lower[0], upper[0])
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_ensemble(curves: list[list[dict]], weights: np.ndarray, observations, path: Path, *, title: str = "") -> None:
    """Observed curve(s) against the ensemble: weighted median and 90 % credible band."""
    datasets = observations.datasets
    fig, axes = plt.subplots(1, len(datasets), figsize=(7 * len(datasets), 4.5), dpi=120, squeeze=False)
    for j, (ax, data) in enumerate(zip(axes[0], datasets)):
        t = np.asarray(curves[0][j]["time_s"])
        ensemble = np.array([np.interp(t, c[j]["time_s"], c[j]["a_over_R"]) for c in curves])
        for row in ensemble:
            ax.plot(t, row, color="grey", lw=0.4, alpha=0.3)
        q = weighted_quantiles(ensemble, weights, [0.05, 0.5, 0.95])
        ax.fill_between(t, q[0], q[2], color="C0", alpha=0.35, label="90 % credible band")
        ax.plot(t, q[1], color="C0", lw=2, label="weighted median")
        ax.plot(data.time_s, data.neck_ratio, "o", color="C3", label=f"measured {data.label}")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("neck ratio a/R [-]")
        ax.set_xlim(0, t[-1])
        ax.set_ylim(0, 1.4)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_prediction(curves, datasets, path: Path, *, rmse: dict, title: str = "") -> None:
    """Posterior-mean DEM prediction against each measured curve."""
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    for j, (curve, data) in enumerate(zip(curves, datasets)):
        colour = f"C{j}"
        ax.plot(curve.time_s, curve.neck_ratio, "-", color=colour, lw=2,
                label=f"DEM, R = {data.radius * 1e6:.4g} µm (RMSE {rmse[data.label]:.3f})")
        ax.plot(data.time_s, data.neck_ratio, "o", color=colour, mfc="none", label=f"measured {data.label}")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("neck ratio a/R [-]")
    ax.set_ylim(0, 1.4)
    ax.set_xlim(0, max(c.time_s[-1] for c in curves))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_particle_run(run, path: Path) -> None:
    """Many-particle run: every contact's a/R against t (with the mean) and the edge lengths' shrinkage."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5), dpi=120)
    c = run.contacts
    ratio = np.where(c.in_contact, run.neck_ratio, np.nan)
    shown = np.linspace(0, len(ratio) - 1, min(len(ratio), 300)).astype(int) if len(ratio) else []
    for m in shown:
        ax.plot(run.time_s, ratio[m], color="0.6", lw=0.5)
    initial = c.in_contact[:, 0]
    with np.errstate(all="ignore"):
        mean = np.nanmean(ratio[initial], axis=0)
    ax.plot(run.time_s, mean, "k-", lw=1.8, label=f"mean of the {int(initial.sum())} initial contacts")
    if (~initial).any():
        ax.plot([], [], color="0.6", lw=0.5, label=f"grey: each contact ({len(ratio)} in all)")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("neck ratio a/D = sqrt(δ/D) [-] (a/R for equal spheres)")
    ax.set_title(f"{len(run.particles)} particles ({run.particles.source})", fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    lengths = run.edge_lengths()
    for axis, name in enumerate("xyz"):
        if not run.particles.periodic[axis] and lengths[0, axis] > 0:
            bx.plot(run.time_s, 100.0 * (lengths[0, axis] - lengths[:, axis]) / lengths[0, axis], label=name)
    bx.set_xlabel("time t [s]")
    bx.set_ylabel("linear shrinkage (L0 - L)/L0 [%] (centre extent)")
    bx.legend(loc="lower right", fontsize=8)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

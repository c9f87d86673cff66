"""PNG plots a person can read: neck growth with regimes, calibration ensembles, comparisons."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sinterflow.fileio import save_figure  # noqa: E402
from sinterflow.ticklabels import use_plain_log_labels  # noqa: E402

use_plain_log_labels()  # log-axis labels as plain text, not mathtext (ticklabels: about a third of a figure's time)


def weighted_quantiles(values, weights, quantiles):
    """Weighted quantiles (calibration.posterior's; imported on use so that a pair's plot needs no filter code)."""
    from sinterflow.calibration.posterior import weighted_quantiles as quantile_function

    return quantile_function(values, weights, quantiles)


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
    growing = curve.params.mass_conservation
    ax.plot(curve.time_s, curve.neck_ratio, "k-", lw=1.8,
            label="DEM (LIGGGHTS), a/R = sqrt(δ/R0)" if growing else "DEM (LIGGGHTS)")
    if growing:
        ax.axhline(2.0 ** (1.0 / 3.0), color="C2", ls=":", lw=0.8, label="one sphere: 2^(1/3)")
        ax.plot(curve.time_s, curve.geometric_neck_ratio, "--", color="C2", lw=1.5,
                label="geometric neck a_geo/R0 (growing radii)")
        ax.plot(curve.time_s, curve.particle_radii[:, 0] / curve.params.radius, ":", color="C1", lw=1.5,
                label="particle radius R1/R10")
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


def plot_temperature(csv_path: Path, curve, path: Path) -> None:
    """The temperature program (T and the fluidity factor) above the neck ratio it drives, against time."""
    lines = [ln for ln in Path(csv_path).read_text().splitlines() if ln and not ln.startswith("#")]
    names = lines[0].split(",")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    col = {n: data[:, i] for i, n in enumerate(names)}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), dpi=120, sharex=True)
    if "temperature_K" in col:
        top.plot(col["time_s"], col["temperature_K"], "C3-", lw=1.5)
        top.set_ylabel("temperature T [K]", color="C3")
        twin = top.twinx()
        twin.semilogy(col["time_s"], col["fluidity_factor"], "C0--", lw=1.2)
        twin.set_ylabel("C1(t)/C1_ref [-]", color="C0")
    else:
        top.semilogy(col["time_s"], col["fluidity_factor"], "C0-", lw=1.5)
        top.set_ylabel("C1(t)/C1_ref [-]")
    top.grid(alpha=0.3)
    bottom.plot(curve.time_s, curve.neck_ratio, "k-", lw=1.8)
    bottom.set_xlabel("time t [s]")
    bottom.set_ylabel("neck ratio a/R [-]")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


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
    units = AXIS_LABELS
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
    save_figure(fig, path)
    plt.close(fig)


AXIS_LABELS = {"separation_distance": "δc [m]", "fluidity": "C1 [1/(Pa s)]", "activation_energy": "E_a [J/mol]",
               "wlf_c1": "C1_WLF [-]", "wlf_c2": "C2_WLF [K]", "cooling_time": "τ [s]",
               "heat_transfer_coefficient": "h [W/(m² K)]", "absorbed_energy": "E [J]", "pulse_duration": "t_p [s]"}
FIGURE_FORMATS = ("pdf", "svg")


def save_all(fig, stem: Path, formats=()) -> list[Path]:
    """Save fig as stem.png and as stem.<fmt> for each extra format (pdf, svg); close it; return the paths."""
    paths = [Path(f"{stem}.png")] + [Path(f"{stem}.{fmt}") for fmt in formats if fmt != "png"]
    for path in paths:
        save_figure(fig, path)
    plt.close(fig)
    return paths


def _axis_values(values: np.ndarray, log: bool) -> np.ndarray:
    return np.log10(values) if log else values


def corner_figure(values, weights, names, lower, upper, log_scale, *, title: str = "", bins: int = 30):
    """Corner plot of the weighted posterior: marginal histograms with 5/50/95 % lines, joint 2-D histograms."""
    d = len(names)
    fig, axes = plt.subplots(d, d, figsize=(3.2 * d + 0.8, 3.2 * d), dpi=120, squeeze=False)
    for i in range(d):
        xi = _axis_values(values[:, i], log_scale[i])
        lo_i, hi_i = _axis_values(np.array([lower[i], upper[i]]), log_scale[i])
        q = weighted_quantiles(xi, weights, [0.05, 0.5, 0.95])
        span = max(q[2] - q[0], 1e-12)
        # show the posterior with some margin, clipped to the prior box
        lim_i = (max(lo_i, q[0] - 1.5 * span), min(hi_i, q[2] + 1.5 * span))
        for j in range(d):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            xj = _axis_values(values[:, j], log_scale[j])
            lo_j, hi_j = _axis_values(np.array([lower[j], upper[j]]), log_scale[j])
            qj = weighted_quantiles(xj, weights, [0.05, 0.5, 0.95])
            span_j = max(qj[2] - qj[0], 1e-12)
            lim_j = (max(lo_j, qj[0] - 1.5 * span_j), min(hi_j, qj[2] + 1.5 * span_j))
            if i == j:
                ax.hist(xi, bins=np.linspace(*lim_i, bins + 1), weights=weights, color="C0", alpha=0.7)
                for value, style in zip(q, (":", "-", ":")):
                    ax.axvline(value, color="k", ls=style, lw=1)
                ax.set_yticks([])
                ax.set_xlim(lim_i)
                ax.set_title(f"{names[i]}: 5/50/95 % = " + ", ".join(
                    f"{10 ** v if log_scale[i] else v:.3g}" for v in q), fontsize=8)
            else:
                ax.hist2d(xj, xi, bins=[np.linspace(*lim_j, bins + 1), np.linspace(*lim_i, bins + 1)],
                          weights=weights, cmap="Blues")
                ax.set_xlim(lim_j)
                ax.set_ylim(lim_i)
            if i == d - 1:
                ax.set_xlabel(("log10 " if log_scale[j] else "") + AXIS_LABELS.get(names[j], names[j]))
            if j == 0 and i > 0:
                ax.set_ylabel(("log10 " if log_scale[i] else "") + AXIS_LABELS.get(names[i], names[i]))
    fig.suptitle(f"{title}\nposterior (noise model in calibration.json); box: the prior", fontsize=9)
    fig.tight_layout()
    return fig


def evolution_figure(summaries: list[dict], names, log_scale=None, *, title: str = ""):
    """Per iteration: the posterior's median and 90 % interval, and the search's mean ± std, of every parameter."""
    log_scale = log_scale or [False] * len(names)
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.2 * (len(names) + 1), 3.8), dpi=120, squeeze=False)
    k = np.array([s["iteration"] for s in summaries])
    for ax, name, log in zip(axes[0], names, log_scale):
        p = [s["posterior"]["parameters"][name] for s in summaries]
        median = np.array([x["q50"] for x in p])
        ax.errorbar(k - 0.08, median, yerr=[median - np.array([x["q05"] for x in p]),
                                            np.array([x["q95"] for x in p]) - median],
                    fmt="o-", color="C0", capsize=3, label="posterior median, 90 % interval")
        search = [s["search"]["parameters"][name] for s in summaries]
        if log and all("log10_mean" in x for x in search):
            centre = np.array([10 ** x["log10_mean"] for x in search])
            factor = np.array([10 ** x["log10_std"] for x in search])
            bars, label = [centre - centre / factor, centre * factor - centre], "search (filter σ) log mean ± std"
        else:
            centre = np.array([x["mean"] for x in search])
            std = np.array([x["std"] for x in search])
            bars, label = [std, std], "search (filter σ) mean ± std"
        ax.errorbar(k + 0.08, centre, yerr=bars, fmt="s-", color="C1", capsize=3, label=label)
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("iteration")
        ax.set_ylabel(AXIS_LABELS.get(name, name))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    ax = axes[0][-1]
    ax.semilogy(k, [s["posterior"]["ess"] for s in summaries], "o-", color="C0", label="posterior ESS [samples]")
    ax.semilogy(k, [s["convergence"]["ess_needed"] for s in summaries], "--", color="grey", label="ESS needed")
    ax.semilogy(k, [s["search"]["sigma"] for s in summaries], "s-", color="C1", label="search σ [-]")
    ax.set_xlabel("iteration")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    # fixed margins: tight_layout measured every log-axis tick label (0.6 s of the figure's 1.2 s)
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.13, top=0.90, wspace=0.30)
    return fig


def band_figure(bands: list[dict], datasets, *, rmse: dict, title: str = "", log_log: bool = False):
    """Measured points, the posterior-mean curve, the 90 % credible and predictive bands (optionally log-log)."""
    fig, axes = plt.subplots(1, len(bands), figsize=(7 * len(bands), 4.5), dpi=120, squeeze=False)
    for ax, band, data in zip(axes[0], bands, datasets):
        t = np.asarray(band["time_s"])
        show = t > 0 if log_log else np.ones_like(t, dtype=bool)
        ax.fill_between(t[show], band["predictive"][0][show], band["predictive"][2][show], color="C0", alpha=0.15,
                        label="90 % predictive band (with noise)")
        ax.fill_between(t[show], band["credible"][0][show], band["credible"][2][show], color="C0", alpha=0.4,
                        label="90 % credible band (parameters only)")
        ax.plot(t[show], band["mean_curve"][show], "k-", lw=1.8,
                label=f"DEM at the posterior mean (RMSE {rmse[data.label]:.3f})")
        td, yd = np.asarray(data.time_s), np.asarray(data.neck_ratio)
        keep = td > 0 if log_log else np.ones_like(td, dtype=bool)
        err = getattr(data, "neck_ratio_err", None)
        ax.errorbar(td[keep], yd[keep], yerr=None if err is None else np.asarray(err)[keep], fmt="o", color="C3",
                    mfc="none", label=f"measured {data.label}, R = {data.radius * 1e6:.4g} µm")
        if log_log:
            ax.set_xscale("log")
            ax.set_yscale("log")
            # guide slopes of the visco-elastic (t^1/7) and viscous (t^1/2) stages, through the mean curve
            tt = t[show]
            for slope, frac, style in ((1 / 7, 0.0, "--"), (1 / 2, 0.45, "-.")):
                t0 = tt[0] * (tt[-1] / tt[0]) ** frac
                y0 = float(np.interp(t0, tt, band["mean_curve"][show]))
                guide = np.array([t0, t0 * 6]) if frac == 0.0 else np.array([t0 / 3, t0 * 3])
                ax.plot(guide, y0 * (guide / t0) ** slope, style, color="grey", lw=1.2,
                        label=f"slope {'1/7' if slope < 0.2 else '1/2'}")
            ax.set_ylim(max(0.05, float(np.nanmin(band["credible"][0][show])) * 0.8), 1.5)
        else:
            ax.set_xlim(0, t[-1])
            ax.set_ylim(0, 1.4)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("neck ratio a/R [-]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig

"""The `make paper` report: tables (CSV + Markdown), figures and report.md beside the paper's values.

It only reads what the campaign's targets wrote under the paper directory:
cal/<config>-<formulation>/ (calibrations), sim/<config>/ and sim/<config>-paper/ (simulations with the
paper's Table 4/5 values), frenkel/<config>.json, predict/pa12_virgin-<formulation>/ and timings.csv.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import threading
from pathlib import Path

import numpy as np

from sinterflow import materials
from sinterflow.config import load_config, read_curve
from sinterflow.errors import ConfigError
from sinterflow.fileio import save_figure
from sinterflow.paths import CONFIGS_DIR
from sinterflow.physics import analytic
from sinterflow.plots import plt

MICRO = 1e6
LABELS = {("PA12", "virgin"): "PA12 virgin", ("PA12", "aged1"): "PA12 first aged",
          ("PA12", "aged2"): "PA12 second aged", ("PS", "virgin"): "PS", ("PEEK", "virgin"): "PEEK 450PF",
          ("PEK", "virgin"): "PEK HP3"}


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _read_csv_curve(path: Path) -> tuple[np.ndarray, np.ndarray]:
    rows = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    header = rows[0].split(",")
    it, iy = header.index("time_s"), header.index("a_over_R")
    data = np.array([[float(r.split(",")[it]), float(r.split(",")[iy])] for r in rows[1:]])
    return data[:, 0], data[:, 1]


def _pct(value: float | None, ref: float | None) -> float | None:
    if value is None or ref is None or ref == 0:
        return None
    return 100.0 * (value - ref) / ref


def _fmt(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def write_table(rows: list[dict], columns: list[tuple[str, str]], stem: Path, *, units_note: str) -> str:
    """Write stem.csv (header + units line) and stem.md; return the Markdown text."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    with open(stem.with_suffix(".csv"), "w", newline="") as handle:
        handle.write(f"# {units_note}\n")
        writer = csv.writer(handle)
        writer.writerow([key for key, _ in columns])
        for row in rows:
            writer.writerow(["" if row.get(k) is None else row.get(k) for k, _ in columns])
    lines = ["| " + " | ".join(title for _, title in columns) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(k)) for k, _ in columns) + " |")
    text = "\n".join(lines) + "\n"
    stem.with_suffix(".md").write_text(f"<!-- {units_note} -->\n" + text)
    return text


class Campaign:
    """What one paper directory holds."""

    def __init__(self, root: Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise ConfigError("does not exist.", path=self.root, fix="run `make paper` first.")
        self.calibrations = {}
        for path in sorted((self.root / "cal").glob("*/calibration.json")):
            name, _, formulation = path.parent.name.rpartition("-")
            data = _load(path)
            data["dir"] = path.parent
            data["config_name"] = name
            self.calibrations[(name, formulation)] = data
        self.simulations = {}
        for path in sorted((self.root / "sim").glob("*/summary.json")):
            data = _load(path)
            data["dir"] = path.parent
            self.simulations[path.parent.name] = data
        self.frenkel = {p.stem: _load(p) for p in sorted((self.root / "frenkel").glob("*.json"))}
        self.predictions = {p.parent.name.rpartition("-")[2]: _load(p)
                            for p in sorted((self.root / "predict").glob("*/prediction.json"))}
        self.config_names = sorted({name for name, _ in self.calibrations})
        if not self.calibrations and not self.simulations:
            raise ConfigError("holds no calibration or simulation results.", path=self.root,
                              fix="run `make paper` (or the reduced campaign in the Makefile's comment) first.")

    def config(self, name: str):
        return load_config(CONFIGS_DIR / f"{name}.yaml")


# ------------------------------------------------------------------------------------------- tables


def parameter_rows(c: Campaign) -> list[dict]:
    rows = []
    for (name, formulation), cal in sorted(c.calibrations.items()):
        radius = cal["data"][0]["radius_m"]
        pub = materials.published(cal["material"], cal["state"], radius)
        p = cal["parameters"]
        dc, c1 = p["separation_distance"], p["fluidity"]
        row = {"config": name, "material": cal["material"], "state": cal["state"], "radius_um": radius * MICRO,
               "formulation": formulation, "separation_distance_um": dc["mean"] * MICRO,
               "separation_distance_cv_percent": dc["cv_percent"], "fluidity": c1["mean"],
               "fluidity_cv_percent": c1["cv_percent"], "rmse": next(iter(cal["rmse"].values())),
               "iterations": cal["iterations"], "stopped_by": cal["stopped_by"]["criterion"],
               "converged": cal.get("converged"),
               "noise_std": next(iter(cal.get("noise", {}).values()), {}).get("std")}
        if formulation == "consistent":
            # stage 3 of the consistent law, (a/R)^2 = 8 C1 γ t / R, equals Frenkel's 3γt/(2ηR) for η = 3/(16 C1)
            row["equivalent_viscosity_Pa_s"] = 3.0 / (16.0 * c1["mean"])
        if pub is not None and formulation == "reference":
            row.update({"paper_separation_distance_um": pub["separation_distance"] * MICRO,
                        "paper_separation_distance_cv_percent": pub["separation_distance_cv_percent"],
                        "paper_fluidity": pub["fluidity"], "paper_fluidity_cv_percent": pub["fluidity_cv_percent"],
                        "separation_distance_diff_percent": _pct(dc["mean"], pub["separation_distance"]),
                        "fluidity_diff_percent": _pct(c1["mean"], pub["fluidity"])})
        paper_sim = c.simulations.get(f"{name}-paper")
        if paper_sim is not None:
            row["rmse_with_paper_parameters"] = _rmse_of_simulation(paper_sim, cal)
        rows.append(row)
    return rows


def _rmse_of_simulation(sim: dict, cal: dict) -> float | None:
    t, y = _read_csv_curve(sim["dir"] / "curve.csv")
    data = read_curve(Path(cal["data"][0]["file"]), radius=cal["data"][0]["radius_m"])
    return analytic.neck_ratio_rmse(data.time_s, data.neck_ratio, t, y)


def time_rows(c: Campaign) -> list[dict]:
    rows = []

    def add(source: str, material: str, state: str, radius: float, formulation: str, times: dict) -> None:
        reported = materials.reported_times(material, state, radius) or {}
        row = {"source": source, "material": material, "state": state, "radius_um": radius * MICRO,
               "formulation": formulation, "t_vis_s": times.get("t_vis_s"),
               "neck_ratio_at_t_vis": times.get("neck_ratio_at_t_vis"),
               "t_neck_ratio_1_s": times.get("t_neck_ratio_1_s"), "t_full_merging_s": times.get("t_full_merging_s"),
               "time_resolution_s": times.get("time_resolution_s"),
               "paper_t_vis_s": reported.get("t_vis"), "paper_neck_ratio_at_t_vis": reported.get("neck_ratio_at_t_vis"),
               "paper_t_neck_ratio_1_s": reported.get("t_neck_ratio_1"),
               "paper_t_full_merging_s": reported.get("t_full_merging")}
        row["t_vis_diff_percent"] = _pct(row["t_vis_s"], row["paper_t_vis_s"])
        row["t_neck_ratio_1_diff_percent"] = _pct(row["t_neck_ratio_1_s"], row["paper_t_neck_ratio_1_s"])
        row["t_full_merging_diff_percent"] = _pct(row["t_full_merging_s"], row["paper_t_full_merging_s"])
        rows.append(row)

    for (name, formulation), cal in sorted(c.calibrations.items()):
        times = next(iter(cal["characteristic_times"].values()))
        add(f"calibrated ({name})", cal["material"], cal["state"], cal["data"][0]["radius_m"], formulation, times)
    for name, sim in sorted(c.simulations.items()):
        cfg = c.config(name.removesuffix("-paper"))
        source = "paper's Table 4/5 values" + (f" ({name.removesuffix('-paper')})" if name.endswith("-paper") else
                                               f" ({name})")
        add(source, cfg.material, cfg.state, sim["parameters"]["radius"], sim["parameters"]["formulation"], sim)
    return rows


def frenkel_rows(c: Campaign) -> list[dict]:
    rows = []
    for name, fit in sorted(c.frenkel.items()):
        for curve in fit["curves"]:
            by = curve.get("by_method", {"least_squares": curve["fits"]})
            row = {"config": name, "material": fit["material"], "state": fit["state"], "curve": curve["label"],
                   "radius_um": curve["radius_m"] * MICRO, "paper_viscosity_Pa_s": fit["paper_viscosity_Pa_s"]}
            for method, fits in by.items():
                short = "ls" if method == "least_squares" else "maxov"
                for model in ("original", "modified", "modified_rescaled"):
                    if model in fits:
                        row[f"eta_{model}_{short}_Pa_s"] = fits[model]["viscosity"]
                        row[f"rmse_{model}_{short}"] = fits[model]["rmse"]
            row["eta_modified_ls_diff_percent"] = _pct(row.get("eta_modified_ls_Pa_s"), row["paper_viscosity_Pa_s"])
            row["eta_modified_rescaled_ls_diff_percent"] = _pct(row.get("eta_modified_rescaled_ls_Pa_s"),
                                                                row["paper_viscosity_Pa_s"])
            cal = c.calibrations.get((name, "consistent"))
            if cal is not None:
                row["consistent_equivalent_viscosity_Pa_s"] = 3.0 / (16.0 * cal["parameters"]["fluidity"]["mean"])
            rows.append(row)
    return rows


def frenkel_rows_without_data(c: Campaign) -> list[dict]:
    """Materials without measured curves: Frenkel models fitted to the DEM curve run with the paper's values."""
    rows = []
    for name, sim in sorted(c.simulations.items()):
        if name.endswith("-paper"):
            continue
        cfg = c.config(name)
        t, y = _read_csv_curve(sim["dir"] / "curve.csv")
        radius, gamma = sim["parameters"]["radius"], sim["parameters"]["surface_tension"]
        # up to the end of growth: the plateau adds nothing to a viscosity fit
        end = int(np.argmax(y >= 0.999 * y[-1])) + 1
        row = {"config": name, "material": cfg.material, "state": cfg.state,
               "curve": f"{name}: DEM curve with the paper's values (no data)", "radius_um": radius * MICRO,
               "paper_viscosity_Pa_s": materials.frenkel_viscosity(cfg.material, cfg.state)}
        for key, model, form in (("original", "original", "published"), ("modified", "modified", "published"),
                                 ("modified_rescaled", "modified", "rescaled")):
            fit = analytic.fit_frenkel_viscosity(t[:end], y[:end], radius, gamma, model=model, form=form)
            row[f"eta_{key}_ls_Pa_s"] = fit["viscosity"]
            row[f"rmse_{key}_ls"] = fit["rmse"]
        row["eta_modified_ls_diff_percent"] = _pct(row["eta_modified_ls_Pa_s"], row["paper_viscosity_Pa_s"])
        row["eta_modified_rescaled_ls_diff_percent"] = _pct(row["eta_modified_rescaled_ls_Pa_s"],
                                                            row["paper_viscosity_Pa_s"])
        rows.append(row)
    return rows


def prediction_rows(c: Campaign) -> list[dict]:
    by_label: dict[str, dict] = {}
    for formulation, pred in sorted(c.predictions.items()):
        for curve in pred["curves"]:
            row = by_label.setdefault(curve["label"], {"curve": curve["label"], "radius_um": curve["radius_m"] * MICRO,
                                                       "points": curve["points"]})
            row[f"rmse_{formulation}"] = curve["rmse"]
            # fraction of the curve's points inside the 90 % posterior-predictive band (with noise) and the
            # 90 % credible band of the model curve (parameter uncertainty only)
            row[f"inside_90_predictive_{formulation}"] = curve.get("inside_90_predictive")
            row[f"inside_90_credible_{formulation}"] = curve.get("inside_90_credible")
    return list(by_label.values())


# ------------------------------------------------------------------------------------------- figures


def figure_material(c: Campaign, name: str, path: Path) -> None:
    """Data, DEM curves (both formulations), both Frenkel fits (the paper's Figs. 10-15)."""
    cfg = c.config(name)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    data = None
    for formulation, style in (("consistent", "-"), ("reference", "--")):
        cal = c.calibrations.get((name, formulation))
        if cal is None:
            continue
        t, y = _read_csv_curve(cal["dir"] / "prediction.csv")
        ax.plot(t, y, style, color="k", lw=2, label=f"DEM, {formulation} (RMSE {next(iter(cal['rmse'].values())):.3f})")
        data = read_curve(Path(cal["data"][0]["file"]), radius=cal["data"][0]["radius_m"])
    paper_sim = c.simulations.get(f"{name}-paper")
    if paper_sim is not None:
        t, y = _read_csv_curve(paper_sim["dir"] / "curve.csv")
        ax.plot(t, y, ":", color="C2", lw=2, label="DEM, paper's Table 4/5 values (reference)")
    fit = c.frenkel.get(name)
    if fit and fit["curves"] and data is not None:
        fits = fit["curves"][0]["fits"]
        tt = np.linspace(0, data.time_s[-1], 300)
        gamma = cfg.material_values["surface_tension"]
        eta_o, eta_m = fits["original"]["viscosity"], fits["modified"]["viscosity"]
        ax.plot(tt, analytic.frenkel_neck_ratio(tt, data.radius, gamma, eta_o), color="C0",
                label=f"Frenkel, η = {eta_o:.3g} Pa s")
        ax.plot(tt, analytic.modified_frenkel_neck_ratio(tt, data.radius, gamma, eta_m), color="C1",
                label=f"modified Frenkel, η = {eta_m:.3g} Pa s")
    if data is not None:
        ax.plot(data.time_s, data.neck_ratio, "o", color="C3", label=f"measured ({data.label})")
        ax.set_xlim(0, data.time_s[-1] * 1.05)
    ax.set_ylim(0, 1.4)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("neck ratio a/R [-]")
    ax.set_title(f"{LABELS.get((cfg.material, cfg.state), name)}, R = {cfg.radius * MICRO:.4g} µm", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def _pa12_curves(c: Campaign, formulation: str) -> list[tuple[str, np.ndarray, np.ndarray, float, float]]:
    """(label, t, a/R, R, γ) of virgin, first and second aged PA12 in one formulation."""
    out = []
    for name, state in (("pa12_virgin", "virgin"), ("pa12_aged1", "aged1"), ("pa12_aged2", "aged2")):
        cal = c.calibrations.get((name, formulation))
        if cal is not None:
            t, y = _read_csv_curve(cal["dir"] / "prediction.csv")
            out.append((LABELS[("PA12", state)] + " (calibrated)", t, y, cal["data"][0]["radius_m"],
                        c.config(name).material_values["surface_tension"]))
        elif name in c.simulations and c.simulations[name]["parameters"]["formulation"] == formulation:
            sim = c.simulations[name]
            t, y = _read_csv_curve(sim["dir"] / "curve.csv")
            out.append((LABELS[("PA12", state)] + " (Table 5)", t, y, sim["parameters"]["radius"],
                        sim["parameters"]["surface_tension"]))
    return out


def figure_ageing(c: Campaign, path: Path) -> None:
    """Virgin, first-aged and second-aged PA12 side by side (reference and consistent formulation)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), dpi=120)
    for ax, formulation in zip(axes, ("reference", "consistent")):
        for j, (label, t, y, _, _) in enumerate(_pa12_curves(c, formulation)):
            ax.plot(t, y, color=f"C{j}", lw=2, label=label)
        for j, name in enumerate(("pa12_virgin", "pa12_aged1")):
            cal = c.calibrations.get((name, formulation))
            if cal is not None:
                d = read_curve(Path(cal["data"][0]["file"]), radius=cal["data"][0]["radius_m"])
                ax.plot(d.time_s, d.neck_ratio, "o", ms=4, mfc="none", color=f"C{j}", label=f"measured {d.label}")
        ax.set_title(f"PA12 ageing, {formulation} formulation", fontsize=10)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("neck ratio a/R [-]")
        ax.set_ylim(0, 1.4)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def figure_stress_rate(c: Campaign, path: Path) -> None:
    """Fig. 17: sintering stress at the neck tip σt = 2Rγ/a² against the contact-radius growth rate da/dt."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), dpi=120)
    for ax, formulation in zip(axes, ("reference", "consistent")):
        for j, (label, t, y, radius, gamma) in enumerate(_pa12_curves(c, formulation)):
            a = y * radius
            rate = np.gradient(a, t)
            # the growing neck only: once merging has ended the rate is numerical noise around zero
            keep = (t > 0) & (a > 0) & (rate > 1e-3 * np.max(rate))
            stress = 2.0 * radius * gamma / a[keep] ** 2
            ax.loglog(rate[keep], stress, "-", color=f"C{j}", lw=1.8, label=label)
        ax.set_xlabel("rate of contact-radius growth da/dt [m/s]")
        ax.set_ylabel("sintering stress σt = 2Rγ/a² [Pa]")
        ax.set_title(f"Fig. 17 analogue, {formulation} formulation", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def figure_simulated_material(c: Campaign, name: str, frenkel: list[dict], path: Path) -> None:
    """A material without data: the DEM curve with the paper's values and both Frenkel models beside it."""
    sim = c.simulations[name]
    cfg = c.config(name)
    t, y = _read_csv_curve(sim["dir"] / "curve.csv")
    radius, gamma = sim["parameters"]["radius"], sim["parameters"]["surface_tension"]
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    ax.plot(t, y, "k-", lw=2, label="DEM, paper's Table 4/5 values (reference)")
    row = next((r for r in frenkel if r["config"] == name), None)
    paper_eta = materials.frenkel_viscosity(cfg.material, cfg.state)
    tt = np.linspace(0, t[-1], 400)
    if paper_eta is not None:
        ax.plot(tt, analytic.frenkel_neck_ratio(tt, radius, gamma, paper_eta), color="C0", ls="--",
                label=f"Frenkel, paper's η = {paper_eta:.4g} Pa s")
        ax.plot(tt, analytic.modified_frenkel_neck_ratio(tt, radius, gamma, paper_eta), color="C1", ls="--",
                label=f"modified Frenkel, paper's η = {paper_eta:.4g} Pa s")
    if row is not None:
        ax.plot(tt, analytic.modified_frenkel_neck_ratio(tt, radius, gamma, row["eta_modified_ls_Pa_s"]),
                color="C1", label=f"modified Frenkel fitted to the DEM, η = {row['eta_modified_ls_Pa_s']:.3g} Pa s")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("neck ratio a/R [-]")
    ax.set_ylim(0, 1.4)
    ax.set_xlim(0, t[-1])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"{LABELS.get((cfg.material, cfg.state), name)}, R = {radius * MICRO:.3g} µm (no measured curve)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def figure_simulations(c: Campaign, path: Path) -> None:
    """The materials without data, simulated with the paper's Table 4/5 values."""
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    j = 0
    for name, sim in sorted(c.simulations.items()):
        if name.endswith("-paper"):
            continue
        cfg = c.config(name)
        t, y = _read_csv_curve(sim["dir"] / "curve.csv")
        ax.plot(t, y, color=f"C{j}", lw=2, label=f"{LABELS.get((cfg.material, cfg.state), name)} "
                f"(t_vis = {_fmt(sim.get('t_vis_s'))} s)")
        j += 1
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("neck ratio a/R [-]")
    ax.set_ylim(0, 1.4)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Materials without measured curves: paper's Table 4/5 values, reference formulation", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


# ------------------------------------------------------------------------------------------- text


def _paragraph(c: Campaign, name: str, params: list[dict], times: list[dict], frenkel: list[dict]) -> str:
    cfg = c.config(name)
    label = LABELS.get((cfg.material, cfg.state), name)
    parts = [f"### {label} (R = {cfg.radius * MICRO:.4g} µm)\n"]
    ref = next((r for r in params if r["config"] == name and r["formulation"] == "reference"), None)
    con = next((r for r in params if r["config"] == name and r["formulation"] == "consistent"), None)
    if ref is not None:
        text = (f"Reference formulation: δc = {ref['separation_distance_um']:.3g} µm ± "
                f"{ref['separation_distance_cv_percent']:.2g} % and C1 = {ref['fluidity']:.3g} ± "
                f"{ref['fluidity_cv_percent']:.2g} % (posterior mean ± CV), RMSE {ref['rmse']:.3f} in a/R")
        if ref.get("paper_fluidity") is not None:
            text += (f"; the paper reports δc = {ref['paper_separation_distance_um']:.3g} µm and C1 = "
                     f"{ref['paper_fluidity']:.3g}, i.e. differences of "
                     f"{ref['separation_distance_diff_percent']:+.0f} % "
                     f"and {ref['fluidity_diff_percent']:+.0f} %")
        if ref.get("rmse_with_paper_parameters") is not None:
            text += (f". The paper's own values, run in this engine, give RMSE "
                     f"{ref['rmse_with_paper_parameters']:.3f} against the same points")
        parts.append(text + ".")
        big = ref.get("fluidity_diff_percent")
        if big is not None and abs(big) > 10:
            text = (" The reference formulation's rates are not dimensionally consistent, so δc and C1 absorb "
                    "every numerical choice of the set-up (k1, f̂a = 0.0016 k1, the fluid limit) and the data "
                    "used; its posterior is a narrow valley in (δc, C1), so moderate set-up differences move C1 by "
                    "tens of per cent.")
            if cfg.material == "PA12":
                text += (" The paper calibrated on its own drivers and on the spline-interpolated curve (the "
                         "reference drivers' comments give C1 = 1.71 for another set-up with R = 35 µm), while "
                         "sinterflow fits the measured points themselves.")
            parts.append(text)
    if con is not None:
        parts.append(f" Consistent formulation: δc = {con['separation_distance_um']:.3g} µm ± "
                     f"{con['separation_distance_cv_percent']:.2g} %, C1 = {con['fluidity']:.3g} 1/(Pa s) ± "
                     f"{con['fluidity_cv_percent']:.2g} %, RMSE {con['rmse']:.3f}; its stage-3 law equals Frenkel's "
                     f"for an equivalent viscosity 3/(16 C1) = {con['equivalent_viscosity_Pa_s']:.3g} Pa s.")
        if con["separation_distance_cv_percent"] > 10:
            parts.append(" δc is only weakly identified: it acts through the visco-elastic stage alone "
                         "(t < t_vis), which few measured points cover.")
    fr = next((r for r in frenkel if r["config"] == name), None)
    if fr is not None:
        text = (f" Frenkel fits (least squares): original η = {_fmt(fr.get('eta_original_ls_Pa_s'))} Pa s (RMSE "
                f"{_fmt(fr.get('rmse_original_ls'))}), modified η = {_fmt(fr.get('eta_modified_ls_Pa_s'))} Pa s "
                f"(RMSE {_fmt(fr.get('rmse_modified_ls'))}; the rescaled modified Frenkel model, whose early-time "
                f"limit is Frenkel's law, needs {_fmt(fr.get('eta_modified_rescaled_ls_Pa_s'))} Pa s)")
        if fr.get("paper_viscosity_Pa_s"):
            text += f"; the paper gives {fr['paper_viscosity_Pa_s']:.4g} Pa s"
        parts.append(text + ".")
    for row in times:
        if row["source"] == f"calibrated ({name})" and row["formulation"] == "reference":
            parts.append(f" Characteristic times (reference, calibrated): t_vis = {_fmt(row['t_vis_s'])} s "
                         f"(paper {_fmt(row['paper_t_vis_s'])} s), a/R = 1 at {_fmt(row['t_neck_ratio_1_s'])} s "
                         f"(paper {_fmt(row['paper_t_neck_ratio_1_s'])} s), full merging at "
                         f"{_fmt(row['t_full_merging_s'])} s (paper {_fmt(row['paper_t_full_merging_s'])} s).")
    if cfg.material == "PS":
        parts.append(" The PS curves come from a non-isothermal, laser-heated pair (the temperature, and with it "
                     "the viscosity, changes during the measurement) and level off near a/R ≈ 1.08; as in the paper, "
                     "the plasticity depth is set so that merging ends at a/R = 1.1. An isothermal law with "
                     "constant C1 cannot follow both the very fast early rise and the late plateau, which bounds "
                     "the RMSE in either formulation. The paper's 'full consolidation' times (0.11 s and 0.27 s) "
                     "are closest to sinterflow's time to a/R = 1; its own full-merging time is the moment δp "
                     "reaches the fluid limit (to 1e-6), which comes later.")
    if cfg.state == "aged1":
        parts.append(" Only a spline-interpolated first-aged curve exists (its dip at 16.3–17.0 s is an artefact "
                     "of the source), so this calibration fits a smoothed curve, not measurements.")
    return "".join(parts) + "\n"


def _stress_paragraph(c: Campaign) -> str:
    """What eq. 19 gives along a simulated curve: the t = 0 artefact and the fall with the growing neck."""
    for name, sim in sorted(c.simulations.items()):
        path = sim["dir"] / "curve.csv"
        if not path.is_file():
            continue
        rows = [ln.split(",") for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
        if "sintering_stress_Pa" not in rows[0] or len(rows) < 4:
            continue
        it, ia, isg = (rows[0].index(k) for k in ("time_s", "a_over_R", "sintering_stress_Pa"))
        t, a, s = (np.array([float(r[i]) for r in rows[1:]]) for i in (it, ia, isg))
        falling = bool(np.all(np.diff(s[1:]) <= 1e-9 * s[1]))
        return ("## Sintering stress (eq. 19)\n\n"
                f"σt = 2Rγ/a² depends on the neck radius alone. Along the `{name}` curve it is {s[0]:.3g} Pa in the "
                f"t = 0 row, {s[1]:.3g} Pa at the first output (t = {t[1]:.3g} s) and {s[-1]:.3g} Pa at the end "
                f"(a/R = {a[-1]:.3f}). The t = 0 row is an artefact: the engine starts the pair from a small "
                "numerical overlap, whose neck is far smaller than the JKR neck that the first collision times "
                "establish, and eq. 19 diverges as a → 0. From then on eq. 19 "
                + ("only falls" if falling else "falls overall") + " as the neck grows (∝ 1/a²). That conflicts "
                "with the paper's narrative of Fig. 17, in which the sintering stress increases with time and "
                "peaks at the maximum contact radius: eq. 19 as printed cannot give that; Fig. 17 here plots "
                "eq. 19 as defined.\n")
    return ""


def _frenkel_sentence(frenkel: list[dict], name: str) -> str:
    row = next((r for r in frenkel if r["config"] == name), None)
    if row is None:
        return ""
    text = (f" Fitted to this DEM curve, the modified Frenkel model needs η = {row['eta_modified_ls_Pa_s']:.3g} Pa s "
            f"(original Frenkel {row['eta_original_ls_Pa_s']:.3g} Pa s)")
    if row.get("paper_viscosity_Pa_s"):
        text += f"; the paper gives η = {row['paper_viscosity_Pa_s']:.4g} Pa s"
    return text + "."


def draw_in_two_processes(drawings) -> None:
    """Call every drawing (a function that writes one figure file), every second one in a forked child, so that
    two cores draw the report's figures (about 2.5 s of matplotlib in one process).  The files are written
    atomically whichever process draws them, and the same bytes either way (tested).  Where fork is missing, or
    the child fails, this process draws the child's share itself, so that a failing figure raises its own error
    here.  When this process's own share fails or is interrupted, the child is stopped (SIGTERM: it removes the
    temporary of a figure it is writing) and reaped before the error goes on."""
    drawings = list(drawings)
    mine, theirs = drawings[0::2], drawings[1::2]
    pid = os.fork() if theirs and hasattr(os, "fork") and threading.active_count() == 1 else None
    if pid == 0:    # the child: draw and leave without the parent's exit handlers
        status = 1
        try:
            signal.signal(signal.SIGTERM, _leave_at_once)
            for draw in theirs:
                draw()
            status = 0
        finally:
            os._exit(status)
    failed = True
    try:
        for draw in mine:
            draw()
        if pid is not None:
            _, status = os.waitpid(pid, 0)
            pid, failed = None, status != 0
    except BaseException:
        # this share failed, or a signal came here or while waiting for the child: stop the child and reap it
        if pid is not None:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            os.waitpid(pid, 0)
        raise
    if failed:
        for draw in theirs:
            draw()


def _leave_at_once(signum, frame) -> None:
    """A drawing child's SIGTERM: remove the temporary of the figure being written, and end."""
    from sinterflow.fileio import remove_pending_temporaries

    remove_pending_temporaries()
    os._exit(128 + signum)


def build_report(root: str | Path) -> Path:
    """Write tables/, figures/ and report.md under root; return the report's path."""
    c = Campaign(Path(root))
    tables, figures = c.root / "tables", c.root / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    params = parameter_rows(c)
    times = time_rows(c)
    frenkel = frenkel_rows(c) + frenkel_rows_without_data(c)
    preds = prediction_rows(c)
    units = "units: radius_um and separation_distance_um in µm, fluidity in 1/(Pa s), viscosities in Pa s, " \
            "times in s, rmse in a/R, differences in %"
    md_params = write_table(params, [
        ("config", "config"), ("formulation", "formulation"), ("radius_um", "R [µm]"),
        ("separation_distance_um", "δc [µm]"), ("separation_distance_cv_percent", "CV δc [%]"),
        ("paper_separation_distance_um", "paper δc [µm]"), ("separation_distance_diff_percent", "Δδc [%]"),
        ("fluidity", "C1 [1/(Pa s)]"), ("fluidity_cv_percent", "CV C1 [%]"), ("paper_fluidity", "paper C1"),
        ("fluidity_diff_percent", "ΔC1 [%]"), ("equivalent_viscosity_Pa_s", "3/(16 C1) [Pa s]"),
        ("rmse", "RMSE"), ("rmse_with_paper_parameters", "RMSE, paper values"), ("iterations", "iterations"),
        ("stopped_by", "stopped by"), ("converged", "converged"), ("noise_std", "noise std [a/R]"),
        ("paper_separation_distance_cv_percent", "paper CV δc [%]"),
        ("paper_fluidity_cv_percent", "paper CV C1 [%]"), ("material", "material"), ("state", "state")],
        tables / "parameters", units_note=units)
    md_times = write_table(times, [
        ("source", "source"), ("formulation", "formulation"), ("radius_um", "R [µm]"), ("t_vis_s", "t_vis [s]"),
        ("paper_t_vis_s", "paper t_vis [s]"), ("t_vis_diff_percent", "Δ [%]"),
        ("neck_ratio_at_t_vis", "a/R at t_vis"), ("paper_neck_ratio_at_t_vis", "paper a/R at t_vis"),
        ("t_neck_ratio_1_s", "t(a/R=1) [s]"), ("paper_t_neck_ratio_1_s", "paper [s]"),
        ("t_neck_ratio_1_diff_percent", "Δ [%]"), ("t_full_merging_s", "full merging [s]"),
        ("paper_t_full_merging_s", "paper [s]"), ("t_full_merging_diff_percent", "Δ [%]"),
        ("time_resolution_s", "resolution [s]"), ("material", "material"), ("state", "state")],
        tables / "times", units_note=units)
    md_frenkel = write_table(frenkel, [
        ("curve", "curve"), ("radius_um", "R [µm]"), ("eta_original_ls_Pa_s", "η Frenkel [Pa s]"),
        ("rmse_original_ls", "RMSE"), ("eta_modified_ls_Pa_s", "η modified [Pa s]"), ("rmse_modified_ls", "RMSE"),
        ("eta_modified_rescaled_ls_Pa_s", "η rescaled modified (x3/2) [Pa s]"),
        ("eta_original_maxov_Pa_s", "η Frenkel, max overlap"), ("eta_modified_maxov_Pa_s", "η modified, max overlap"),
        ("paper_viscosity_Pa_s", "paper η [Pa s]"), ("eta_modified_ls_diff_percent", "Δ modified [%]"),
        ("eta_modified_rescaled_ls_diff_percent", "Δ rescaled [%]"),
        ("consistent_equivalent_viscosity_Pa_s", "DEM 3/(16 C1) [Pa s]"), ("material", "material"),
        ("state", "state")], tables / "frenkel", units_note=units)
    md_preds = write_table(preds, [("curve", "curve"), ("radius_um", "R [µm]"), ("points", "points"),
                                   ("rmse_consistent", "RMSE consistent"), ("rmse_reference", "RMSE reference"),
                                   ("inside_90_predictive_consistent", "in 90 % predictive band, consistent"),
                                   ("inside_90_predictive_reference", "in 90 % predictive band, reference"),
                                   ("inside_90_credible_consistent", "in 90 % credible band, consistent"),
                                   ("inside_90_credible_reference", "in 90 % credible band, reference")],
                           tables / "prediction", units_note=units)
    figure_files, drawings = [], []
    for name in c.config_names:
        drawings.append(lambda name=name: figure_material(c, name, figures / f"{name}.png"))
        figure_files.append((f"{name}.png", f"data, DEM and Frenkel fits: {name}"))
    if any(n.startswith("pa12") for n in c.config_names) or "pa12_aged2" in c.simulations:
        drawings += [lambda: figure_ageing(c, figures / "pa12_ageing.png"),
                     lambda: figure_stress_rate(c, figures / "fig17_stress_vs_rate.png")]
        figure_files += [("pa12_ageing.png", "virgin / first aged / second aged PA12"),
                         ("fig17_stress_vs_rate.png", "sintering stress against contact-radius growth rate")]
    if any(not n.endswith("-paper") for n in c.simulations):
        drawings.append(lambda: figure_simulations(c, figures / "no_data_materials.png"))
        figure_files.append(("no_data_materials.png", "materials without data, paper's values"))
        for name in sorted(n for n in c.simulations if not n.endswith("-paper")):
            drawings.append(lambda name=name: figure_simulated_material(c, name, frenkel, figures / f"{name}.png"))
            figure_files.append((f"{name}.png", f"DEM with the paper's values and Frenkel models: {name}"))
    draw_in_two_processes(drawings)
    timings = (c.root / "timings.csv").read_text() if (c.root / "timings.csv").is_file() else ""
    lines = ["# sinterflow: the paper's results reproduced\n",
             "Alvarez et al. (2021), DEM sintering of virgin and aged polymer powders, reproduced with sinterflow on "
             "LIGGGHTS. Every number below is read from the files of this directory (`cal/`, `sim/`, `frenkel/`, "
             "`predict/`); tables are also in `tables/*.csv`. SI units; δc in µm and R in µm in the tables.\n",
             "## Materials\n"]
    for name in c.config_names:
        lines.append(_paragraph(c, name, params, times, frenkel))
    for name, sim in sorted(c.simulations.items()):
        if name.endswith("-paper"):
            continue
        cfg = c.config(name)
        row = next((r for r in times if r["source"].endswith(f"({name})")), {})
        lines.append(f"### {LABELS.get((cfg.material, cfg.state), name)} (no measured curve)\n"
                     f"Simulated with the paper's values (reference formulation, δc = "
                     f"{sim['parameters']['separation_distance'] * MICRO:.3g} µm, "
                     f"C1 = {sim['parameters']['fluidity']:.3g}, "
                     f"R = {sim['parameters']['radius'] * MICRO:.3g} µm): t_vis = {_fmt(row.get('t_vis_s'))} s "
                     f"(paper {_fmt(row.get('paper_t_vis_s'))} s), a/R = 1 at {_fmt(row.get('t_neck_ratio_1_s'))} s "
                     f"(paper {_fmt(row.get('paper_t_neck_ratio_1_s'))} s), full merging at "
                     f"{_fmt(row.get('t_full_merging_s'))} s."
                     + _frenkel_sentence(frenkel, name)
                     + (" Table 2 has no PEK HP3 row; PEEK 450PF's E, γ and C0 are used." if cfg.material == "PEK"
                        else "") + "\n")
    lines += ["## Calibrated parameters beside the paper's Tables 4 and 5\n", md_params,
              "\nThe paper's Tables 4 and 5 hold reference-formulation values; the consistent formulation's C1 is a "
              "true fluidity, compared through its equivalent viscosity 3/(16 C1) with the Frenkel fits below.\n",
              "## Characteristic times\n",
              "t_vis is the 2 → 3 regime switch, located between outputs from the visco-elastic power law (the "
              "switch happens at a known neck ratio); a/R = 1 is interpolated; full merging is the first output at "
              "which δp reaches the fluid limit (to 1e-6), so it is resolved to the output interval.\n", md_times,
              "## Frenkel viscosities\n", md_frenkel,
              "\n'Modified Frenkel' is the published model (Pokluda, Bellehumeur and Vlachopoulos 1997) with the rate "
              "the specification prints; at early times it grows as (γt/(ηR))^(1/2), 2/3 of Frenkel's (a/R)². The "
              "'rescaled modified Frenkel' model multiplies that rate by 3/2 so that it reduces to Frenkel's law at "
              "early times; it gives the same curves at 3/2 of the viscosity.\n"]
    if preds:
        lines += ["## Predictive check: PA12 virgin curves from their radius alone\n",
                  "Calibrated on Exp91D only; every other measured PA12 virgin curve is predicted at the posterior "
                  "mean with its own radius (RMSE over its t > 0 points), and the fraction of its points inside the "
                  "90 % posterior-predictive band (parameter uncertainty plus the measurement noise estimated on "
                  "Exp91D) and inside the 90 % credible band of the model curve (parameter uncertainty only).\n",
                  md_preds]
    lines.append(_stress_paragraph(c))
    lines.append("## Figures\n")
    lines += [f"![{caption}](figures/{file})\n" for file, caption in figure_files]
    if timings:
        rows = [r.split(",") for r in timings.strip().splitlines()[1:]]
        lines.append("## Campaign wall time per target\n\n| target | wall time [s] |\n|---|---|\n"
                     + "".join(f"| {Path(t).parent.name}/{Path(t).name} | {w} |\n" for t, w in rows))
    path = c.root / "report.md"
    path.write_text("\n".join(lines))
    return path

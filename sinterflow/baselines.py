"""Analytic baselines beside the DEM: Frenkel viscosity fits and predictions from a calibration."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from sinterflow import materials
from sinterflow.config import DataSet, load_config, read_curve
from sinterflow.fileio import atomic_write_text, write_json
from sinterflow.physics import analytic


def fit_frenkel(data: DataSet, surface_tension: float, *, method: str = "least_squares") -> dict:
    """η [Pa s] of the original, the modified (published) and the rescaled modified Frenkel model (spec §6)."""
    t, y = np.asarray(data.time_s), np.asarray(data.neck_ratio)
    fits = {"original": analytic.fit_frenkel_viscosity(t, y, data.radius, surface_tension, model="original",
                                                       method=method),
            "modified": analytic.fit_frenkel_viscosity(t, y, data.radius, surface_tension, model="modified",
                                                       method=method, form="published"),
            "modified_rescaled": analytic.fit_frenkel_viscosity(t, y, data.radius, surface_tension,
                                                                model="modified", method=method, form="rescaled")}
    for key, form in (("modified", "published"), ("modified_rescaled", "rescaled")):
        fits[key]["name"] = analytic.MODIFIED_FRENKEL_NAMES[form]
    fits["original"]["name"] = "Frenkel"
    return {"data": str(data.path), "label": data.label, "radius_m": data.radius,
            "surface_tension_N_per_m": surface_tension, "method": method,
            "units": {"viscosity": "Pa s", "rmse": "1 (a/R)"}, "fits": fits}


def fit_frenkel_for_config(config_path: Path, *, method: str = "least_squares",
                           materials_file: Path | None = None) -> dict:
    """Frenkel fits for every measured curve of a config, with the paper's value beside them.

    method "both" gives {"least_squares": ..., "max_overlap": ...} per curve.
    """
    cfg = load_config(config_path, materials_file=materials_file)
    paper = None if cfg.custom_material else materials.frenkel_viscosity(cfg.material, cfg.state)
    if cfg.calibration is None:
        return {"config": str(config_path), "material": cfg.material, "state": cfg.state, "curves": [],
                "paper_viscosity_Pa_s": paper}
    gamma = cfg.material_values["surface_tension"]
    return {"config": str(config_path), "material": cfg.material, "state": cfg.state,
            "paper_viscosity_Pa_s": paper,
            "curves": [fit_frenkel(d, gamma, method=method) if method != "both" else _both_methods(d, gamma)
                       for d in cfg.calibration.data]}


def _both_methods(data: DataSet, surface_tension: float) -> dict:
    """The least-squares fits as 'fits', and both methods under 'by_method'."""
    by_method = {m: fit_frenkel(data, surface_tension, method=m) for m in ("least_squares", "max_overlap")}
    return {**by_method["least_squares"],
            "by_method": {m: fit["fits"] for m, fit in by_method.items()}}


def predict_from_calibration(calibration_dir: Path, data_files: list[Path], output_dir: Path, *,
                             engine=None) -> dict:
    """Simulate other measured curves from their radius alone at a calibration's posterior mean."""
    from sinterflow.plots import plot_prediction
    from sinterflow.simulate import simulate_many

    calibration_dir, output_dir = Path(calibration_dir), Path(output_dir)
    result = json.loads((calibration_dir / "calibration.json").read_text())
    cfg = load_config(result["config_file"])
    mean = {name: value["mean"] for name, value in result["parameters"].items()}
    datasets = [read_curve(Path(f)) for f in data_files]
    params = [cfg.pair(radius=d.radius, formulation=result["formulation"], **mean) for d in datasets]
    t_end = max(cfg.t_end, max(d.time_s[-1] for d in datasets))
    output_dir.mkdir(parents=True, exist_ok=True)
    curves = simulate_many(params, t_end=t_end, output_interval=cfg.output_interval, run_dir=output_dir / "engine",
                           engine=engine)
    rows, rmse = [], {}
    for data, curve in zip(datasets, curves):
        rmse[data.label] = analytic.neck_ratio_rmse(data.time_s, data.neck_ratio, curve.time_s, curve.neck_ratio)
        rows.append({"label": data.label, "file": str(data.path), "radius_m": data.radius, "rmse": rmse[data.label],
                     "points": int(sum(t > 0 for t in data.time_s)),
                     "calibrated_on": [d["label"] for d in result["data"]]})
    plot_prediction(curves, datasets, output_dir / "prediction.png", rmse=rmse,
                    title=f"{cfg.material} {cfg.state}: prediction from radius alone ({result['formulation']})")
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")  # quotes a label with a comma, quote or newline
    writer.writerow(["dataset", "time_s", "a_over_R"])
    for data, curve in zip(datasets, curves):
        writer.writerows([data.label, f"{t:.10g}", f"{v:.10g}"] for t, v in zip(curve.time_s, curve.neck_ratio))
    atomic_write_text(output_dir / "prediction.csv", "# sinterflow prediction at the posterior mean of "
                      f"{calibration_dir}\n# units: time_s [s], a_over_R [1]\n" + table.getvalue())
    summary = {"calibration": str(calibration_dir), "formulation": result["formulation"], "parameters": mean,
               "units": {"separation_distance": "m", "fluidity": "1/(Pa s)", "rmse": "1 (a/R)"}, "curves": rows}
    write_json(output_dir / "prediction.json", summary)
    return summary

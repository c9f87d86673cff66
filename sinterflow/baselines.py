"""Analytic baselines beside the DEM: Frenkel viscosity fits and predictions from a calibration."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sinterflow import materials
from sinterflow.config import DataSet, load_config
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

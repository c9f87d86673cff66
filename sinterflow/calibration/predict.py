"""Posterior-predictive bands of a/R(t): from a calibration's own samples, and for new curves (`sinterflow predict`).

Two bands, named apart:
* credible band (``credible_q05/q50/q95``): the 5/50/95 % quantiles of the model curve a/R(t; θ) over the
  posterior of θ: parameter uncertainty only, no measurement noise;
* predictive band (``predictive_q05/q50/q95``): the same plus measurement noise drawn from the noise model
  (unknown noise: s drawn from its posterior s² | θ, y ~ Inv-Gamma(n/2, SSR/2); known: the file's errors), i.e.
  where a new measured point is expected to fall.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from sinterflow.calibration import posterior as post
from sinterflow.config import DataSet, load_config, read_curve
from sinterflow.errors import ConfigError
from sinterflow.fileio import atomic_write_text, write_json

NUM_PREDICTIVE_DRAWS = 4000
NUM_PREDICT_SAMPLES = 40      # posterior draws simulated by `sinterflow predict` (one engine launch)
COLUMNS = ("credible_q05", "credible_q50", "credible_q95", "predictive_q05", "predictive_q50", "predictive_q95")


def _band(grid: np.ndarray, ensemble: np.ndarray, weights: np.ndarray, noise_std: np.ndarray,
          rng: np.random.Generator) -> dict:
    """Credible and predictive quantiles on grid from an ensemble (N, T), weights (N,), noise std (N, T)."""
    credible = post.weighted_quantiles(ensemble, weights, post.QUANTILES)
    draws = rng.choice(len(weights), size=NUM_PREDICTIVE_DRAWS, p=weights / weights.sum())
    noisy = ensemble[draws] + noise_std[draws] * rng.standard_normal((len(draws), len(grid)))
    predictive = np.quantile(noisy, post.QUANTILES, axis=0)
    return {"time_s": grid, "credible": credible, "predictive": predictive}


def _noise_std_draws(ssr_column: np.ndarray, points: int, rng: np.random.Generator) -> np.ndarray:
    """One draw of s per sample from s² | θ, y ~ Inv-Gamma(n/2, SSR/2), shape (N,)."""
    return np.sqrt(ssr_column / (2.0 * rng.gamma(points / 2.0, 1.0, size=len(ssr_column))))


def calibration_bands(mean_curves, sample_curves, weights, ssr, noise: post.NoiseModel, observations, *,
                      seed: int) -> list[dict]:
    """Per calibration data set: the posterior-mean curve and both bands from the pooled, weighted samples."""
    rng = np.random.default_rng([seed, 9])
    keep = weights > 1e-12 * np.max(weights)        # negligible weights change no quantile
    w = weights[keep] / weights[keep].sum()
    bands = []
    for g, (grid, mean_curve) in enumerate(mean_curves):
        ensemble = np.array([np.interp(grid, per[g][0], per[g][1]) for per, k in zip(sample_curves, keep) if k])
        err = noise.errors[g]
        if err is None:
            std = _noise_std_draws(ssr[keep, g], noise.num_points[g], rng)[:, np.newaxis] * np.ones(len(grid))
        else:
            std = np.tile(np.interp(grid, observations.times[g], err), (len(w), 1))
        band = _band(grid, ensemble, w, std, rng)
        band.update({"label": noise.labels[g], "mean_curve": np.asarray(mean_curve)})
        bands.append(band)
    return bands


def band_coverage(bands: list[dict], observations) -> dict:
    """Per data set: the fraction of measured points inside the 90 % credible and predictive bands."""
    out = {}
    for band, t, y in zip(bands, observations.times, observations.values):
        out[band["label"]] = _inside(band, np.asarray(t), np.asarray(y))
    return out


def _inside(band: dict, t: np.ndarray, y: np.ndarray) -> dict:
    """Fractions of points (t, y) inside the 90 % credible and predictive bands of band."""
    grid = band["time_s"]
    result = {"points": int(len(t))}
    for name in ("credible", "predictive"):
        low = np.interp(t, grid, band[name][0])
        high = np.interp(t, grid, band[name][2])
        result[f"inside_90_{name}"] = float(np.mean((y >= low) & (y <= high)))
    return result


def noise_line(noise: dict) -> str:
    """A header line naming the noise level of each data set."""
    parts = []
    for label, entry in noise.items():
        std = entry.get("std")
        parts.append(f"{label}: {entry['kind']} noise std {'n/a' if std is None else f'{std:.4g}'}")
    return "# noise (a/R, in the predictive band only): " + "; ".join(parts)


def write_band_csv(path: Path, bands: list[dict], labels: list[str], *, title: str, parameters_line: str,
                   noise_line: str) -> None:
    """prediction.csv: t, the posterior-mean curve, the credible and the predictive 5/50/95 % band."""
    several = len(bands) > 1
    lines = [f"# {title}",
             "# units: time_s [s], a_over_R and every band [1]; a_over_R is the curve at the posterior mean: "
             + parameters_line,
             "# credible_*: quantiles of the model curve over the posterior (parameter uncertainty, no noise); "
             "predictive_*: the same with measurement noise added",
             noise_line]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")  # quotes a label that holds a comma or a quote
    writer.writerow((["dataset"] if several else []) + ["time_s", "a_over_R", *COLUMNS])
    for label, band in zip(labels, bands):
        for j, t in enumerate(band["time_s"]):
            values = [band["mean_curve"][j], *band["credible"][:, j], *band["predictive"][:, j]]
            writer.writerow(([label] if several else []) + [f"{t:.10g}"] + [f"{v:.10g}" for v in values])
    atomic_write_text(path, "\n".join(lines) + "\n" + table.getvalue())


# ------------------------------------------------------------------------------------------ sinterflow predict


def load_calibration(calibration_dir: Path) -> dict:
    """calibration.json of a finished calibration, or the one-paragraph error when it is missing or unusable."""
    path = Path(calibration_dir) / "calibration.json"
    if not path.is_file():
        raise ConfigError("holds no calibration.json.", path=calibration_dir,
                          fix="run `sinterflow calibrate` into it first.")
    try:
        result = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"is not a readable calibration result ({'empty file' if not path.stat().st_size else exc}).",
                          path=path, fix="run `sinterflow calibrate ... --resume` into its directory to write it "
                                         "again (the samples on disk are kept).") from None
    missing = [k for k in ("parameters", "formulation", "config_file", "noise") if not isinstance(result, dict)
               or k not in result]
    if missing:
        raise ConfigError(f"lacks {', '.join(missing)} (written by another sinterflow version, or damaged).",
                          path=path, fix="re-run `sinterflow calibrate ... --resume` into its directory.")
    if not (Path(calibration_dir) / "posterior.csv").is_file():
        raise ConfigError("has no posterior.csv beside calibration.json.", path=calibration_dir,
                          fix="re-run `sinterflow calibrate ... --resume` into it.")
    return result


def read_posterior_samples(calibration_dir: Path) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """(names, values (M, d), weights (M,), SSR (M, G)) of posterior.csv."""
    lines = [ln for ln in (Path(calibration_dir) / "posterior.csv").read_text().splitlines()
             if ln and not ln.startswith("#")]
    header = lines[0].split(",")
    table = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    names = header[2:header.index("weight")]
    w = header.index("weight")
    return names, table[:, 2:w], table[:, w], table[:, w + 2:]


class _RunCurve:
    """The two columns of a pair's curve that a prediction reads, from a worker's plain-data result."""

    def __init__(self, data: dict):
        self.time_s = np.asarray(data["time_s"], dtype=float)
        self.neck_ratio = np.asarray(data["a_over_R"], dtype=float)


def _simulate_on_workers(params: list, per: int, *, t_end: float, output_interval: float, run_dir: Path, engine,
                         jobs: int, timeout_s: float) -> list:
    """The curves of params (per sets for each measured curve) in one engine launch per measured curve, on jobs
    local worker processes, while this process imports matplotlib for the figure.  A pair's curve does not depend
    on its launch (tests/test_engine.py), so the curves are those of one process, bit for bit (tested)."""
    import importlib
    import threading

    from sinterflow.engine.profile import find_engine
    from sinterflow.executors import LocalExecutor, run_chunk

    engine = engine or find_engine()
    tasks = [{"key": j, "params": [q.to_dict() for q in params[j * per:(j + 1) * per]], "t_end": t_end,
              "output_interval": output_interval, "engine": engine.to_dict(), "timeout_s": timeout_s,
              "run_dir": str((run_dir / f"curve_{j:03d}").resolve())} for j in range(len(params) // per)]
    executor = LocalExecutor(min(jobs, len(tasks)))
    curves: list = [None] * len(params)
    try:
        executor.start()             # every worker forked before the import thread starts
        loader = threading.Thread(target=importlib.import_module, args=("sinterflow.plots",), daemon=True)
        loader.start()
        for result in executor.run(run_chunk, tasks):
            j = result["key"]
            curves[j * per:(j + 1) * per] = [_RunCurve(c) for c in result["curves"]]
        loader.join()
    finally:
        executor.close()
    return curves


def predict_from_calibration(calibration_dir: Path, data_files: list[Path], output_dir: Path, *,
                             engine=None, figure_formats: tuple[str, ...] = (), log_log: bool = False,
                             jobs: int = 1) -> dict:
    """Predict other measured curves from their radius alone: posterior-mean curve and 5/50/95 % bands.

    jobs > 1 runs the measured curves' launches on that many local processes (the same curves bit for bit)."""
    from sinterflow.simulate import _import_plots_in_background, simulate_many

    calibration_dir, output_dir = Path(calibration_dir), Path(output_dir)
    result = load_calibration(calibration_dir)
    cfg = load_config(result["config_file"])
    names, values, weights, ssr = read_posterior_samples(calibration_dir)
    mean = {name: result["parameters"][name]["mean"] for name in names}
    datasets: list[DataSet] = [read_curve(Path(f)) for f in data_files]
    rng = np.random.default_rng([int(result.get("config", {}).get("calibration", {}).get("seed", 0)), 17])
    draws = rng.choice(len(weights), size=NUM_PREDICT_SAMPLES, p=weights / weights.sum())
    sets = [mean] + [dict(zip(names, map(float, values[i]))) for i in draws]
    t_end = max(cfg.t_end, max(d.time_s[-1] for d in datasets))
    params = [cfg.pair(radius=d.radius, formulation=result["formulation"], horizon=t_end, **s)
              for d in datasets for s in sets]
    output_dir.mkdir(parents=True, exist_ok=True)
    if jobs > 1 and len(datasets) > 1:
        curves = _simulate_on_workers(params, len(sets), t_end=t_end, output_interval=cfg.output_interval,
                                      run_dir=output_dir / "engine", engine=engine, jobs=jobs,
                                      timeout_s=cfg.timeout_s)
    else:
        loader = _import_plots_in_background(True)     # matplotlib for the figure, while the engine runs
        curves = simulate_many(params, t_end=t_end, output_interval=cfg.output_interval,
                               run_dir=output_dir / "engine", engine=engine, timeout_s=cfg.timeout_s)
        loader.join()
    from sinterflow import plots
    # measurement noise of a new curve: the level estimated on the calibration data (its first data set)
    first = next(iter(result["noise"].values()))
    if first["kind"] == "known":
        noise_std = np.full(NUM_PREDICT_SAMPLES, first["std"])
    else:
        noise_std = _noise_std_draws(ssr[draws, 0], int(first["points"]), rng)
    bands, rows, rmse = [], [], {}
    per = len(sets)
    for j, data in enumerate(datasets):
        block = curves[j * per:(j + 1) * per]
        grid = np.asarray(block[0].time_s)
        ensemble = np.array([np.interp(grid, c.time_s, c.neck_ratio) for c in block[1:]])
        band = _band(grid, ensemble, np.full(len(ensemble), 1.0 / len(ensemble)),
                     noise_std[:, np.newaxis] * np.ones(len(grid)), rng)
        band.update({"label": data.label, "mean_curve": np.asarray(block[0].neck_ratio)})
        bands.append(band)
        t, y = np.asarray(data.time_s), np.asarray(data.neck_ratio)
        keep = t > 0
        rmse[data.label] = float(np.sqrt(np.mean((np.interp(t[keep], grid, band["mean_curve"]) - y[keep]) ** 2)))
        rows.append({"label": data.label, "file": str(data.path), "radius_m": data.radius, "rmse": rmse[data.label],
                     **_inside(band, t[keep], y[keep]), "calibrated_on": [d["label"] for d in result["data"]]})
    title = f"{cfg.material} {cfg.state}: prediction from radius alone ({result['formulation']})"
    plots.save_all(plots.band_figure(bands, datasets, rmse=rmse, title=title), output_dir / "prediction",
                   figure_formats)
    if log_log:
        plots.save_all(plots.band_figure(bands, datasets, rmse=rmse, title=title, log_log=True),
                       output_dir / "prediction_loglog", figure_formats)
    write_band_csv(output_dir / "prediction.csv", bands, [d.label for d in datasets],
                   title=f"sinterflow prediction from the posterior of {calibration_dir}",
                   parameters_line=", ".join(f"{n} = {mean[n]!r}" for n in names)
                   + f" (bands from {NUM_PREDICT_SAMPLES} posterior draws)",
                   noise_line=noise_line({"calibration data": first}))
    summary = {"calibration": str(calibration_dir), "formulation": result["formulation"], "parameters": mean,
               "posterior_draws": NUM_PREDICT_SAMPLES,
               "band_note": "inside_90_credible: points inside the 5-95 % band of the model curve (parameter "
                            "uncertainty only); inside_90_predictive: inside the band with measurement noise",
               "units": {"separation_distance": "m", "fluidity": "1/(Pa s)", "rmse": "1 (a/R)"}, "curves": rows}
    write_json(output_dir / "prediction.json", summary)
    return summary

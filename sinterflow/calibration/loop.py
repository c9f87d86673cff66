"""The iterative calibration: samples → engine → weights → mixture → next samples, all state on disk.

Every iteration lives in DIR/iter_K/.  Files are written atomically (temporary name, then rename), a
sample's result file exists only once its curve is complete, and an iteration counts as done only when
its posterior.json exists (written last).  Samples are a deterministic function of the seed and of the
previous iteration's files, and the filter always reads its inputs back from disk, so a resumed run
repeats an uninterrupted one exactly (bayesian-filter.md section 6).
"""

from __future__ import annotations

import csv
import io
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from sinterflow.calibration import sampling, smc
from sinterflow.calibration.store import CalibrationStore, fingerprint
from sinterflow.config import Config, DataSet, ParameterBox
from sinterflow.engine.profile import Engine, find_engine
from sinterflow.errors import ConfigError, EngineError
from sinterflow.executors import LocalExecutor, run_chunk
from sinterflow.fileio import atomic_write_text as atomic_write
from sinterflow.fileio import write_json
from sinterflow.physics.analytic import neck_ratio_rmse

PARAMETER_UNITS = {"separation_distance": "m", "fluidity": "1/(Pa s)"}


@dataclass(frozen=True)
class Observations:
    """The measured points the filter compares with: per data set, and concatenated."""

    datasets: tuple[DataSet, ...]
    times: tuple[np.ndarray, ...]       # per data set, the times used [s]
    values: tuple[np.ndarray, ...]      # per data set, a/R at those times
    t_end: float

    @property
    def observed(self) -> np.ndarray:
        return np.concatenate(self.values)

    @classmethod
    def from_datasets(cls, datasets: tuple[DataSet, ...], skip_zero_time: bool) -> Observations:
        times, values = [], []
        for data in datasets:
            t = np.asarray(data.time_s)
            y = np.asarray(data.neck_ratio)
            keep = t > 0 if skip_zero_time else np.ones_like(t, dtype=bool)
            if not np.any(keep):
                raise ConfigError("has no data point after t = 0.", path=data.path,
                                  fix="add measured points at t > 0.")
            times.append(t[keep])
            values.append(y[keep])
        t_end = max(float(t[-1]) for t in times)
        return cls(datasets, tuple(times), tuple(values), t_end)


def interpolate_curves(curves: list[dict], observations: Observations) -> np.ndarray:
    """Simulated a/R at the observed times of every data set, concatenated."""
    parts = []
    for curve, t in zip(curves, observations.times):
        parts.append(np.interp(t, np.asarray(curve["time_s"]), np.asarray(curve["a_over_R"])))
    return np.concatenate(parts)


class Progress:
    """Iteration, samples done, ESS and σ: one updating line on a terminal, log lines otherwise."""

    def __init__(self, stream=None, enabled: bool = True):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.enabled = enabled
        self._last = 0.0

    def update(self, text: str, *, final: bool = False) -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r\033[K" + text + ("\n" if final else ""))
            self.stream.flush()
        elif final or time.monotonic() - self._last > 5.0:
            self.stream.write(text + "\n")
            self.stream.flush()
            self._last = time.monotonic()


class Calibration:
    """GrainLearning-style iterative Bayesian calibration of δc and C1 on the LIGGGHTS engine."""

    def __init__(self, config: Config, output_dir: str | Path, *, formulation: str | None = None,
                 executor=None, engine: Engine | None = None, resume: bool = False, chunk_size: int = 10,
                 progress: Progress | None = None, num_samples: int | None = None,
                 max_iterations: int | None = None, restart_if_changed: bool = False):
        if config.calibration is None:
            raise ConfigError("has no 'calibration' section.", path=config.path, field="calibration",
                              fix="add calibration: {data: [...], parameters: {...}} (see configs/pa12_virgin.yaml).")
        self.config = config
        overrides = {k: v for k, v in (("num_samples", num_samples), ("max_iterations", max_iterations))
                     if v is not None}
        for key, value in overrides.items():
            if value < (2 if key == "num_samples" else 1):
                raise ConfigError(f"must be at least {2 if key == 'num_samples' else 1}, got {value}.",
                                  field=f"--{key.replace('_', '-')}", fix="give a larger value.")
        self.settings = replace(config.calibration, **overrides)
        labels = unique_labels([d.label for d in self.settings.data])
        self.settings = replace(self.settings, data=tuple(replace(d, label=label)
                                                           for d, label in zip(self.settings.data, labels)))
        self.restart_if_changed = restart_if_changed
        self.formulation = formulation or config.formulation
        if self.formulation not in self.settings.boxes:
            raise ConfigError(f"gives no parameter boxes for the {self.formulation} formulation.", path=config.path,
                              field=f"calibration.parameters.{self.formulation}",
                              fix=f"add calibration.parameters.{self.formulation}: {{fluidity: {{param_min: .., "
                                  "param_max: ..}}, ...}}.")
        self.boxes: tuple[ParameterBox, ...] = self.settings.parameters(self.formulation)
        self.names = [b.name for b in self.boxes]
        self.lower = [b.param_min for b in self.boxes]
        self.upper = [b.param_max for b in self.boxes]
        self.log_scale = [b.log_scale for b in self.boxes]
        self.observations = Observations.from_datasets(self.settings.data, self.settings.skip_zero_time)
        self.output_dir = Path(output_dir)
        self.executor = executor or LocalExecutor(1)
        self.engine = engine or find_engine()
        self.resume = resume
        self.chunk_size = max(1, chunk_size)
        self.progress = progress or Progress()
        self.t_end = max(config.t_end, self.observations.t_end)
        self.engine_runs = 0
        self.store = CalibrationStore(self.output_dir)

    # ------------------------------------------------------------------ set-up and locking

    def _fingerprint(self) -> dict:
        return fingerprint(self.config, self.settings, self.formulation, self.boxes, self.engine,
                           _settings_dict(self.settings))

    def _prepare(self) -> None:
        self.store.open(self._fingerprint(),
                        {"config_file": str(self.config.path), "settings": _settings_dict(self.settings),
                         "boxes": [asdict(b) for b in self.boxes]},
                        resume=self.resume, restart_if_changed=self.restart_if_changed, config_path=self.config.path,
                        say=lambda text: self.progress.update(text, final=True))

    def _release(self) -> None:
        self.store.close()

    # ------------------------------------------------------------------ samples

    def _iter_dir(self, k: int) -> Path:
        return self.store.iter_dir(k)

    def _generate_samples(self, k: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """(unit samples, proposal densities, proposal_used) of iteration k, deterministic."""
        n = self.settings.num_samples
        if k == 0:
            return sampling.halton(n, len(self.names)), sampling.uniform_density(n), False
        mixture = sampling.GaussianMixture.from_dict(self.store.load_mixture(k - 1)["mixture"])
        rng = np.random.default_rng([self.settings.seed, k])
        unit, density = sampling.draw_from_mixture(mixture, n, rng=rng, inside_box=self.settings.inside_box)
        return unit, density, True

    def _samples(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(values, unit, proposal, proposal_used); saved once, then read back from the store."""
        if not self.store.has_samples(k):
            unit, proposal, used = self._generate_samples(k)
            values = sampling.to_box(unit, self.lower, self.upper, self.log_scale)
            self.store.save_samples(k, self.names, PARAMETER_UNITS, values, unit, proposal, used)
        return self.store.load_samples(k, self.names)

    def _pair_dicts(self, values: np.ndarray) -> list[list[dict]]:
        """Per sample, per data set: the PairParameters as dicts."""
        out = []
        for row in values:
            overrides = dict(zip(self.names, (float(v) for v in row)))
            out.append([self.config.pair(radius=d.radius, formulation=self.formulation, **overrides).to_dict()
                        for d in self.settings.data])
        return out

    def _run_samples(self, k: int, values: np.ndarray) -> None:
        """Simulate every sample of iteration k that has no complete result file yet."""
        directory = self._iter_dir(k)
        n = len(values)
        pending = self.store.pending(k, n)
        done = n - len(pending)
        if not pending:
            return
        pairs = self._pair_dicts(values)
        jobs = getattr(self.executor, "jobs", 1)
        size = max(1, min(self.chunk_size, math.ceil(len(pending) / jobs)))
        tasks = []
        for start in range(0, len(pending), size):
            members = pending[start:start + size]
            flat = [p for i in members for p in pairs[i]]
            tasks.append({"key": members, "params": flat, "t_end": self.t_end,
                          "output_interval": self.config.output_interval, "engine": self.engine.to_dict(),
                          "timeout_s": self.config.timeout_s,
                          "run_dir": str((directory / "engine" / f"chunk_{members[0]:04d}").resolve())})
        self.progress.update(self._status(k, done, n))
        for result in self.executor.run(run_chunk, tasks):
            per = len(self.settings.data)
            for j, i in enumerate(result["key"]):
                curves = result["curves"][j * per:(j + 1) * per]
                record = {"sample": i, "parameters": dict(zip(self.names, map(float, values[i]))),
                          "units": {**PARAMETER_UNITS, "time_s": "s", "a_over_R": "1"},
                          "curves": [{"dataset": d.label, "radius_m": d.radius, **c}
                                     for d, c in zip(self.settings.data, curves)]}
                self.store.save_result(k, i, record)
                done += 1
            self.engine_runs += len(result["key"]) * len(self.settings.data)
            self.progress.update(self._status(k, done, n))

    def _status(self, k: int, done: int, n: int, ess: float | None = None, sigma: float | None = None) -> str:
        text = f"iteration {k + 1}/{self.settings.max_iterations}  samples {done}/{n}"
        if ess is not None:
            text += f"  ESS {ess:.3f}  sigma {sigma:.4g}"
        return text

    def _load_simulations(self, k: int, n: int) -> tuple[np.ndarray, list[list[dict]]]:
        matrix, curves = [], []
        for i in range(n):
            record = self.store.load_result(k, i)
            values = interpolate_curves(record["curves"], self.observations)
            if not np.all(np.isfinite(values)):
                raise EngineError(f"sample {i} of iteration {k} has non-finite simulated values.",
                                  run_dir=self._iter_dir(k), fix="delete that sample file and resume.")
            matrix.append(values)
            curves.append(record["curves"])
        return np.array(matrix), curves

    # ------------------------------------------------------------------ one iteration

    def _iteration(self, k: int, sigma_max: float, previous_mean: np.ndarray | None) -> dict:
        directory = self._iter_dir(k)
        done = self.store.load_posterior(k)
        if done is not None:
            return done
        values, unit, proposal, used = self._samples(k)
        self._run_samples(k, values)
        simulated, curves = self._load_simulations(k, len(values))
        observed = self.observations.observed
        sigma, weights, ess = smc.tune_sigma(simulated, observed, proposal, ess_target=self.settings.ess_target,
                                             sigma_max=sigma_max, sigma_min=min(1e-8, sigma_max))
        final = weights[:, -1]
        stats = smc.summarize(values, final)
        mixture = sampling.fit_mixture(unit, final, max_components=self.settings.max_components,
                                       covariance_type=self.settings.covariance_type,
                                       random_state=self.settings.seed + k)
        self.store.save_mixture(k, {"coordinates": "unit box (log10 where log_scale)",
                                    "parameters": self.names, "mixture": mixture.to_dict()})
        self._write_tables(directory, values, simulated, weights)
        change = None
        if previous_mean is not None:
            change = np.abs(stats["mean"] - previous_mean) / np.abs(previous_mean)
        summary = {
            "iteration": k,
            "sigma": sigma,
            "ess": ess,
            "num_samples": len(values),
            "proposal_used": used,
            "parameters": {name: {"mean": float(stats["mean"][j]), "std": float(stats["std"][j]),
                                  "cv_percent": float(stats["cv_percent"][j]),
                                  "most_probable": float(stats["most_probable"][j]), "unit": PARAMETER_UNITS[name]}
                           for j, name in enumerate(self.names)},
            "most_probable_sample": stats["most_probable_index"],
            "relative_change_of_mean": None if change is None else dict(zip(self.names, map(float, change))),
        }
        try:
            from sinterflow.plots import plot_ensemble, plot_parameter_space

            plot_parameter_space(values, final, self.names, self.lower, self.upper, self.log_scale,
                                 directory / "parameters.png", title=f"iteration {k}: samples coloured by weight")
            plot_ensemble(curves, final, self.observations, directory / "ensemble.png",
                          title=f"iteration {k}: observed vs ensemble (σ = {sigma:.3g}, ESS = {ess:.2f})")
        except Exception as exc:  # a plot must never lose a computed iteration
            summary["plot_error"] = str(exc)
        self.store.save_posterior(k, summary)
        return summary

    def _write_tables(self, directory: Path, values, simulated, weights) -> None:
        n = len(values)
        obs_t = np.concatenate(self.observations.times)
        head = ["# sinterflow weights per observation step (posterior after each step; last column = posterior)",
                "# units: dimensionless; step k is the observation at time_s[k] of the simulated.csv header",
                ",".join(["sample", *[f"step_{j}" for j in range(weights.shape[1])]])]
        rows = [",".join([str(i), *[repr(float(w)) for w in weights[i]]]) for i in range(n)]
        atomic_write(directory / "weights.csv", "\n".join(head + rows) + "\n")
        head = ["# sinterflow simulated a/R [1] of each sample at the observed times",
                "# time_s: " + " ".join(repr(float(t)) for t in obs_t),
                ",".join(["sample", *[f"t_{j}" for j in range(len(obs_t))]])]
        rows = [",".join([str(i), *[repr(float(v)) for v in simulated[i]]]) for i in range(n)]
        atomic_write(directory / "simulated.csv", "\n".join(head + rows) + "\n")

    # ------------------------------------------------------------------ the loop

    def run(self) -> dict:
        """Iterate until a stopping criterion holds; write calibration.json and the prediction."""
        self._prepare()
        started = time.perf_counter()
        try:
            sigma = self.settings.sigma_start
            previous_mean = None
            stop = None
            summaries = []
            for k in range(self.settings.max_iterations):
                summary = self._iteration(k, sigma, previous_mean)
                summaries.append(summary)
                sigma = summary["sigma"]
                mean = np.array([summary["parameters"][n]["mean"] for n in self.names])
                self.progress.update(self._status(k, summary["num_samples"], summary["num_samples"],
                                                  summary["ess"], sigma), final=True)
                change = summary["relative_change_of_mean"]
                if change is not None and max(change.values()) < self.settings.tol:
                    stop = {"criterion": "tol", "detail": f"posterior means changed by less than "
                            f"{self.settings.tol:g} (relative) between iterations {k - 1} and {k}"}
                    break
                if sigma < self.settings.sigma_tol:
                    stop = {"criterion": "sigma_tol", "detail": f"sigma {sigma:.3g} < sigma_tol "
                            f"{self.settings.sigma_tol:g}"}
                    break
                previous_mean = mean
            if stop is None:
                stop = {"criterion": "max_iterations", "detail": f"{self.settings.max_iterations} iterations run"}
            result = self._finish(summaries, stop, time.perf_counter() - started)
            return result
        except BaseException:
            # stop the workers (and their engines) before the lock is released to a possible next writer
            stop = getattr(self.executor, "terminate", None)
            if stop is not None:
                stop()
            raise
        finally:
            self._release()

    def _finish(self, summaries: list[dict], stop: dict, wall: float) -> dict:
        from sinterflow.simulate import simulate_many

        last = summaries[-1]
        mean = {n: last["parameters"][n]["mean"] for n in self.names}
        params = [self.config.pair(radius=d.radius, formulation=self.formulation, **mean) for d in self.settings.data]
        pred_dir = self.output_dir / "prediction"
        curves = simulate_many(params, t_end=self.t_end, output_interval=self.config.output_interval,
                               run_dir=pred_dir, engine=self.engine, timeout_s=self.config.timeout_s)
        self.engine_runs += len(curves)
        rmse = {}
        lines = ["# sinterflow posterior-mean prediction",
                 "# units: time_s [s], a_over_R [1]; parameters: "
                 + ", ".join(f"{n} = {mean[n]!r} {PARAMETER_UNITS[n]}" for n in self.names)]
        table = io.StringIO()
        writer = csv.writer(table, lineterminator="\n")
        writer.writerow(["dataset", "time_s", "a_over_R"] if len(curves) > 1 else ["time_s", "a_over_R"])
        for data, curve in zip(self.settings.data, curves):
            rmse[data.label] = neck_ratio_rmse(data.time_s, data.neck_ratio, curve.time_s, curve.neck_ratio,
                                               skip_zero_time=self.settings.skip_zero_time)
            for ti, yi in zip(curve.time_s, curve.neck_ratio):
                writer.writerow(([data.label] if len(curves) > 1 else []) + [f"{ti:.10g}", f"{yi:.10g}"])
        atomic_write(self.output_dir / "prediction.csv", "\n".join(lines) + "\n" + table.getvalue())
        try:
            from sinterflow.plots import plot_prediction

            plot_prediction(curves, self.settings.data, self.output_dir / "prediction.png", rmse=rmse,
                            title=f"{self.config.material} {self.config.state}, {self.formulation} formulation")
        except Exception as exc:  # pragma: no cover - plotting must not lose results
            print(f"warning: prediction plot failed: {exc}", file=sys.stderr)
        result = {
            "units": {**PARAMETER_UNITS, "time": "s", "neck_ratio": "1"},
            "material": self.config.material,
            "state": self.config.state,
            "formulation": self.formulation,
            "parameters": last["parameters"],
            "iterations": len(summaries),
            "stopped_by": stop,
            "final_sigma": last["sigma"],
            "final_ess": last["ess"],
            "rmse": rmse,
            "rmse_points": "measured points with t > 0" if self.settings.skip_zero_time else "all measured points",
            "characteristic_times": {d.label: c.characteristic_times() for d, c in zip(self.settings.data, curves)},
            "engine_hash": self.engine.hash,
            "engine": self.engine.to_dict(),
            "engine_runs_this_session": self.engine_runs,
            "wall_time_this_session_s": wall,
            "history": [{"iteration": s["iteration"], "sigma": s["sigma"], "ess": s["ess"],
                         **{n: s["parameters"][n]["mean"] for n in self.names}} for s in summaries],
            "config_file": str(self.config.path),
            "config": self.config.raw,
            "data": [{"label": d.label, "file": str(d.path), "radius_m": d.radius} for d in self.settings.data],
        }
        write_json(self.output_dir / "calibration.json", result)
        return result


def unique_labels(labels: list[str]) -> list[str]:
    """The data sets' labels, a repeated one numbered (' #2', ' #3', ...) so that no two results collide."""
    seen: dict[str, int] = {}
    out = []
    taken = set(labels)
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        name = label
        if seen[label] > 1:
            count = seen[label]
            while f"{label} #{count}" in taken:
                count += 1
            name = f"{label} #{count}"
            taken.add(name)
        out.append(name)
    return out


def _settings_dict(settings) -> dict:
    out = {}
    for key, value in asdict(settings).items():
        if key == "data":
            out[key] = [{"file": str(d["path"]), "radius": d["radius"], "label": d["label"]} for d in value]
        elif key == "boxes":
            out[key] = {f: [dict(b) for b in boxes] for f, boxes in value.items()}
        else:
            out[key] = value
    return out


"""The iterative calibration: samples → engine → weights → mixture → next samples, all state on disk.

Every iteration lives in DIR/iter_K/.  Files are written atomically (temporary name, then rename), a
sample's result file exists only once its curve is complete, and an iteration counts as done only when
its posterior.json exists (written last).  Samples are a deterministic function of the seed and of the
previous iteration's files, and the filter always reads its inputs back from disk, so a resumed run
repeats an uninterrupted one exactly (bayesian-filter.md section 6).
"""

from __future__ import annotations

import importlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from sinterflow.calibration import posterior, sampling, smc
from sinterflow.calibration.store import CalibrationStore, fingerprint
from sinterflow.config import PARAMETER_UNITS, Config, DataSet, ParameterBox
from sinterflow.engine.profile import Engine, find_engine
from sinterflow.errors import ConfigError, EngineError
from sinterflow.executors import LocalExecutor, run_chunk
from sinterflow.fileio import atomic_write_text as atomic_write
from sinterflow.fileio import write_json
from sinterflow.physics.analytic import neck_ratio_rmse


@dataclass(frozen=True)
class Observations:
    """The measured points the filter compares with: per data set, and concatenated."""

    datasets: tuple[DataSet, ...]
    times: tuple[np.ndarray, ...]       # per data set, the times used [s]
    values: tuple[np.ndarray, ...]      # per data set, a/R at those times
    t_end: float
    errors: tuple[np.ndarray | None, ...] = ()   # per data set, a_over_R_err at those times, or None

    @property
    def observed(self) -> np.ndarray:
        return np.concatenate(self.values)

    def noise_model(self) -> posterior.NoiseModel:
        """The measurement-noise model: known per-point errors where a file has them, else unknown per file."""
        slices, start = [], 0
        for y in self.values:
            slices.append(slice(start, start + len(y)))
            start += len(y)
        errors = self.errors or (None,) * len(self.values)
        return posterior.NoiseModel(tuple(d.label for d in self.datasets), tuple(slices), tuple(errors))

    @classmethod
    def from_datasets(cls, datasets: tuple[DataSet, ...], skip_zero_time: bool) -> Observations:
        times, values, errors = [], [], []
        for data in datasets:
            t = np.asarray(data.time_s)
            y = np.asarray(data.neck_ratio)
            keep = t > 0 if skip_zero_time else np.ones_like(t, dtype=bool)
            if not np.any(keep):
                raise ConfigError("has no data point after t = 0.", path=data.path,
                                  fix="add measured points at t > 0.")
            times.append(t[keep])
            values.append(y[keep])
            err = getattr(data, "neck_ratio_err", None)
            errors.append(None if err is None else np.asarray(err, dtype=float)[keep])
        t_end = max(float(t[-1]) for t in times)
        return cls(datasets, tuple(times), tuple(values), t_end, tuple(errors))


def deal_in_turn(items: list[int], count: int) -> list[list[int]]:
    """items (sorted by cost) dealt to count launches back and forth, 1 2 ... count count ... 2 1 1 2 ..., so that
    every launch gets a like share of the costly and the cheap ones; each launch at most ceil(len/count) items."""
    chunks: list[list[int]] = [[] for _ in range(count)]
    for rank, item in enumerate(items):
        lap, place = divmod(rank, count)
        chunks[place if lap % 2 == 0 else count - 1 - place].append(item)
    return chunks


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

    def warn(self, text: str) -> None:
        """A warning line, shown even when the progress display is off."""
        if self.tty and self.enabled:
            self.stream.write("\r\033[K")
        self.stream.write(f"warning: {text}\n")
        self.stream.flush()


class Calibration:
    """GrainLearning-style iterative Bayesian calibration of δc and C1 on the LIGGGHTS engine."""

    def __init__(self, config: Config, output_dir: str | Path, *, formulation: str | None = None,
                 executor=None, engine: Engine | None = None, resume: bool = False, chunk_size: int | None = None,
                 progress: Progress | None = None, num_samples: int | None = None,
                 max_iterations: int | None = None, restart_if_changed: bool = False,
                 forward_model: Callable | None = None, plots: bool = True,
                 figure_formats: tuple[str, ...] = (), log_log: bool = False, iteration_plots: bool = False,
                 halt: bool = True, t_end: float | None = None):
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
        # the mixture components of this formulation (calibration.max_components may be given per formulation)
        self.settings = replace(self.settings, max_components=self.settings.components(self.formulation))
        self.names = [b.name for b in self.boxes]
        self.lower = [b.param_min for b in self.boxes]
        self.upper = [b.param_max for b in self.boxes]
        self.log_scale = [b.log_scale for b in self.boxes]
        self.observations = Observations.from_datasets(self.settings.data, self.settings.skip_zero_time)
        self.output_dir = Path(output_dir)
        self.executor = executor or LocalExecutor(1)
        # the forward model: the real engine by default; a callable (calibration/forward.py) for checks
        self.forward_model = forward_model
        self.engine = engine or (forward_model if hasattr(forward_model, "hash") else find_engine())
        self.plots = plots
        # each iteration's parameters.png and ensemble.png cost about 1 s of CPU per iteration (matplotlib), as
        # much as the iteration's 50 engine runs: drawn on request; their data are in the iteration's CSV files
        self.iteration_plots = plots and iteration_plots
        self.figure_formats = tuple(figure_formats)
        self.log_log = log_log
        self.noise = self.observations.noise_model()
        self.resume = resume
        self.chunk_size = max(1, self.settings.pairs_per_launch if chunk_size is None else chunk_size)
        self._prefetch: threading.Thread | None = None
        self._prefetch_groups: list[list[str]] | None = None
        self._simulated: dict[int, np.ndarray] = {}     # iteration -> its simulated.csv, exactly
        self._late_children: list[tuple[int, int]] = []  # final-figure children started by _final_plots
        self.progress = progress or Progress()
        # no point after the last measured time is compared, so the runs end there (the config's t_end is
        # for `simulate`); runs that stop changing earlier stop earlier (decks/pairs.py, halting)
        self.t_end = self.observations.t_end if t_end is None else max(t_end, self.observations.t_end)
        self.halt = halt            # False: every run to t_end (the benchmark's "before" figure)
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
            out.append([self.config.pair(radius=d.radius, formulation=self.formulation, dataset=d,
                                        horizon=self.t_end, **overrides).to_dict()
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
        if self.forward_model is not None:
            self._run_forward_model(k, values, pending)
            return
        pairs = self._pair_dicts(values)
        jobs = getattr(self.executor, "jobs", 1)
        # a pair at rest is parked and costs nothing more (decks/pairs.py), so a launch costs about the sum of its
        # pairs' steps, and a pair's steps fall with its fluidity (the rate of every stage).  The samples, sorted by
        # fluidity, are dealt to the launches in turn, back and forth (1 2 2 1 1 2 ...), so that every launch gets
        # a like share of slow and fast pairs and no worker waits for another (measured: the first iterations'
        # launches of 25 pairs had 4.5e6 against 1.4e6 pair-steps when cut into slow and fast halves).  As many
        # launches as a whole number of rounds of the workers.  A pair's curve does not depend on its launch.
        if "fluidity" in self.names:
            column = self.names.index("fluidity")
            pending = sorted(pending, key=lambda i: (values[i][column], i))
        count = min(len(pending), jobs * math.ceil(len(pending) / (jobs * self.chunk_size)))
        chunks = deal_in_turn(pending, count)
        tasks = []
        for members in chunks:
            flat = [p for i in members for p in pairs[i]]
            tasks.append({"key": members, "params": flat, "t_end": self.t_end,
                          "output_interval": self.config.output_interval, "engine": self.engine.to_dict(),
                          "halt": self.halt,
                          "timeout_s": self.config.timeout_s,
                          "run_dir": str((directory / "engine" / f"chunk_{members[0]:04d}").resolve())})
        self.progress.update(self._status(k, done, n))
        start = getattr(self.executor, "start", None)
        if start is not None:
            start()
        self._prefetch_imports()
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

    def _prefetch_imports(self) -> None:
        """Import what the filter and the final figures need in a background thread while the workers run engines,
        one group per iteration, instead of in the filter's serial step after them: scikit-learn (about 2 s, only
        for a mixture of more than one component: a one-component fit, the σ search and logsumexp need numpy alone)
        during the first iteration's engines, then matplotlib in two parts (0.35 s and 0.3 s) during the next two,
        when the engines run and this process waits (measured: with matplotlib imported right after scikit-learn,
        the first iteration's filter waited 0.8 s for it).

        Called once the local pool has forked all its workers (LocalExecutor.start), so that no worker is forked
        while this thread imports (engines are started by fork + exec, as in `simulate`'s plot import)."""
        if self._prefetch is not None and self._prefetch.is_alive():
            return                          # the last group is still loading: the next one waits an iteration
        if self._prefetch_groups is None:
            self._prefetch_groups = [["sklearn.mixture"]] if self.settings.max_components > 1 else []
            if self.plots:
                self._prefetch_groups += [["matplotlib", "matplotlib.backends.backend_agg"], ["sinterflow.plots"]]
        if not self._prefetch_groups:
            return
        names = self._prefetch_groups.pop(0)

        def load() -> None:
            for name in names:
                try:
                    importlib.import_module(name)
                except Exception:  # noqa: BLE001 - the import where the module is used reports the problem
                    return

        self._prefetch = threading.Thread(target=load, name="sinterflow-prefetch", daemon=True)
        self._prefetch.start()

    def _run_forward_model(self, k: int, values: np.ndarray, pending: list[int]) -> None:
        """Evaluate the callable forward model for the pending samples and store them like engine results."""
        params = [dict(zip(self.names, map(float, values[i]))) for i in pending]
        curves = self.forward_model(params, self.settings.data, self.t_end, self.config.output_interval)
        for i, per_data in zip(pending, curves):
            record = {"sample": i, "parameters": dict(zip(self.names, map(float, values[i]))),
                      "units": {**PARAMETER_UNITS, "time_s": "s", "a_over_R": "1"},
                      "curves": [{"dataset": d.label, "radius_m": d.radius, **c}
                                 for d, c in zip(self.settings.data, per_data)]}
            self.store.save_result(k, i, record)
        self.engine_runs += len(pending) * len(self.settings.data)

    def _status(self, k: int, done: int, n: int, summary: dict | None = None) -> str:
        text = f"iteration {k + 1}/{self.settings.max_iterations}  samples {done}/{n}"
        if summary is not None:
            search, conv = summary["search"], summary["convergence"]
            text += (f"  search ESS {search['ess']:.2f} sigma {search['sigma']:.3g}  posterior ESS "
                     f"{conv['ess']:.0f}/{conv['ess_needed']:.0f}  "
                     + ("converged" if conv["converged"] else
                        ("NOT converged (max_iterations reached)" if k + 1 >= self.settings.max_iterations
                         else "not converged yet" + self._eta(k, summary))))
        return text

    def _eta(self, k: int, summary: dict) -> str:
        """Estimated iterations (and time at this run's pace) until the posterior ESS reaches 1/tol²."""
        conv = summary["convergence"]
        gain = conv["ess"] / (k + 1)
        if gain <= 0 or conv["ess"] >= conv["ess_needed"]:
            return ""
        more = math.ceil((conv["ess_needed"] - conv["ess"]) / gain)
        pace = getattr(self, "_started", None)
        seconds = "" if pace is None else f", ~{(time.perf_counter() - pace) / (k + 1) * more:.0f} s"
        return f" (ESS suggests ~{more} more iterations{seconds})"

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

    def _proposal(self, k: int, unit: np.ndarray, proposal: np.ndarray) -> posterior.Proposal:
        """Iteration k's sampling density as a function (uniform, or iteration k−1's truncated mixture)."""
        if k == 0:
            return posterior.Proposal(num=len(unit))
        mixture = sampling.GaussianMixture.from_dict(
            json.loads((self._iter_dir(k - 1) / "mixture.json").read_text())["mixture"])
        # the recorded densities are pdf / P(box); P(box) is the same constant for every sample
        log_mass = float(np.mean(mixture.logpdf_unit(unit) - np.log(proposal)))
        return posterior.Proposal(num=len(unit), mixture=mixture, log_mass=log_mass,
                                  inside_box=self.settings.inside_box)

    def _read_simulated(self, k: int) -> np.ndarray:
        """simulated.csv of a finished iteration (exact: written with repr; kept in memory once written or read)."""
        if k in self._simulated:
            return self._simulated[k]
        lines = [ln for ln in (self._iter_dir(k) / "simulated.csv").read_text().splitlines()
                 if ln and not ln.startswith("#")]
        self._simulated[k] = np.array([[float(x) for x in ln.split(",")[1:]] for ln in lines[1:]])
        return self._simulated[k]

    def _pool(self, k: int, current: np.ndarray | None = None) -> dict:
        """Samples, unit coordinates, simulated values and proposals of iterations 0..k, read from disk."""
        values, unit, simulated, proposals, index = [], [], [], [], []
        for j in range(k + 1):
            v, u, q, _ = self._samples(j)
            values.append(v)
            unit.append(u)
            simulated.append(current if (j == k and current is not None) else self._read_simulated(j))
            proposals.append(self._proposal(j, u, q))
            index += [(j, i) for i in range(len(v))]
        return {"values": np.vstack(values), "unit": np.vstack(unit), "simulated": np.vstack(simulated),
                "proposals": proposals, "index": index}

    def _posterior(self, pool: dict) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
        """(summary, weights, log-likelihoods, SSR) of the noise-model posterior over the pooled samples."""
        log_lik, ssr = posterior.log_likelihood(pool["simulated"], self.observations.observed, self.noise)
        weights = posterior.importance_weights(log_lik, pool["unit"], pool["proposals"])
        summary = posterior.describe(pool["values"], pool["unit"], weights, self.names, PARAMETER_UNITS)
        summary["coordinates"] = posterior.coordinates_summary(pool["values"], weights, self.names, self.log_scale)
        summary["noise"] = posterior.noise_levels(ssr, weights, self.noise)
        return summary, weights, log_lik, ssr

    def _iteration(self, k: int, sigma_max: float, previous: dict | None) -> dict:
        directory = self._iter_dir(k)
        done = self.store.load_posterior(k)
        if done is not None:
            return done
        values, unit, proposal, used = self._samples(k)
        self._run_samples(k, values)
        simulated, curves = self._load_simulations(k, len(values))
        observed = self.observations.observed
        pool = self._pool(k, current=simulated)
        result, _, _, ssr = self._posterior(pool)
        # The search: GrainLearning's σ tuned to the ESS target, never below the σ at which the filter's
        # Gaussian is the noise model's best fit (nor below sigma_tol): narrower, the samples would miss the
        # posterior they are meant to cover.  (Measured on the analytic law: twice this floor gave the same
        # posterior and coverage but took 16 instead of 14 iterations for Exp91D.)  The filter weighs the
        # samples of every iteration so far against their pooled proposal density, so that a good sample
        # found early is never forgotten (with the current iteration's samples alone, one lucky Halton point
        # near the mode kept the posterior ESS at 1 for 25 iterations while the search crept towards it).
        floor, variances = posterior.search_noise_floor(ssr, observed, self.noise)
        sigma_min = min(max(floor, self.settings.sigma_tol), sigma_max)
        pooled_density = np.exp(posterior.pooled_log_proposal(pool["unit"], pool["proposals"]))
        # ess_target keeps its GrainLearning meaning, a fraction of one iteration's num_samples: the tuned
        # σ gives the pool an effective size of ess_target · num_samples
        fraction = self.settings.ess_target * len(values) / len(pool["values"])
        sigma, weights, ess_fraction = smc.tune_sigma(pool["simulated"], observed, pooled_density,
                                                      ess_target=fraction, sigma_max=sigma_max,
                                                      sigma_min=sigma_min, inverse_weights=variances)
        ess = ess_fraction * len(pool["values"]) / len(values)
        final = weights[:, -1]
        stats = smc.summarize(pool["values"], final)
        log_stats = smc.summarize(np.log10(np.clip(pool["values"], np.finfo(float).tiny, None)), final)
        mixture = sampling.fit_mixture(pool["unit"], final, max_components=self.settings.max_components,
                                       covariance_type=self.settings.covariance_type,
                                       random_state=self.settings.seed + k)
        self.store.save_mixture(k, {"coordinates": "unit box (log10 where log_scale)",
                                    "parameters": self.names, "mixture": mixture.to_dict()})
        self._write_tables(k, directory, values, simulated, weights, pool["index"])
        convergence = posterior.stability(None if previous is None else previous["posterior"], result, self.names,
                                          self.settings.tol)
        summary = {
            "iteration": k,
            "num_samples": len(values),
            "proposal_used": used,
            "search": {
                "about": "the filter's search: weights at σ tuned to the ESS target; their spread places the next "
                         "samples and is not the posterior's uncertainty",
                "sigma": sigma, "sigma_floor": floor, "sigma_min_used": sigma_min,
                "ess": ess, "ess_unit": "num_samples (the pooled samples' effective size / samples per iteration)",
                "equivalent_noise_std": float(np.sqrt(sigma * np.max(observed ** 2))),
                "parameters": {name: {"mean": float(stats["mean"][j]), "std": float(stats["std"][j]),
                                      "cv_percent": float(stats["cv_percent"][j]),
                                      "most_probable": float(stats["most_probable"][j]),
                                      "log10_mean": float(log_stats["mean"][j]),
                                      "log10_std": float(log_stats["std"][j]),
                                      "unit": PARAMETER_UNITS[name]} for j, name in enumerate(self.names)},
                "most_probable_sample": pool["index"][stats["most_probable_index"]],
                "pooled_samples": len(final)},
            "posterior": result,
            "convergence": convergence,
        }
        if self.iteration_plots:
            try:
                from sinterflow.plots import plot_ensemble, plot_parameter_space

                own = final[-len(values):]
                own = own / own.sum() if own.sum() > 0 else np.full(len(values), 1.0 / len(values))
                plot_parameter_space(pool["values"], final, self.names, self.lower, self.upper, self.log_scale,
                                     directory / "parameters.png",
                                     title=f"iteration {k}: samples so far coloured by the search weight")
                plot_ensemble(curves, own, self.observations, directory / "ensemble.png",
                              title=f"iteration {k}: observed vs ensemble, search weights "
                                    f"(search σ = {sigma:.3g}, ESS = {ess:.2f})")
            except Exception as exc:  # a plot must never lose a computed iteration
                summary["plot_error"] = str(exc)
        self.store.save_posterior(k, summary)
        return summary

    def _write_tables(self, k: int, directory: Path, values, simulated, weights, index) -> None:
        obs_t = np.concatenate(self.observations.times)
        head = ["# sinterflow search weights per observation step of every sample so far (the filter's weights at "
                "the search sigma after each step; last column = the search's weights, not the reported posterior)",
                "# units: dimensionless; step k is the observation at time_s[k] of the simulated.csv header",
                ",".join(["iteration", "sample", *[f"step_{j}" for j in range(weights.shape[1])]])]
        # one %-format of the Python floats of tolist() per row: the same text as repr(float(w)) per element,
        # faster (1,650 x 40 weights: 0.05 s, joined reprs 0.09 s; this table grows with every iteration)
        line = ",".join(["%d", "%d"] + ["%r"] * weights.shape[1])
        rows = [line % (j, i, *row) for (j, i), row in zip(index, weights.tolist())]
        atomic_write(directory / "weights.csv", "\n".join(head + rows) + "\n")
        head = ["# sinterflow simulated a/R [1] of each sample at the observed times",
                "# time_s: " + " ".join(repr(float(t)) for t in obs_t),
                ",".join(["sample", *[f"t_{j}" for j in range(len(obs_t))]])]
        line = ",".join(["%d"] + ["%r"] * len(obs_t))
        rows = [line % (i, *row) for i, row in enumerate(np.asarray(simulated, float).tolist())]
        atomic_write(directory / "simulated.csv", "\n".join(head + rows) + "\n")
        # what the file holds, exactly (repr round-trips): later iterations read it from here, not the file again
        self._simulated[k] = np.array(simulated, dtype=float)

    # ------------------------------------------------------------------ the loop

    def run(self) -> dict:
        """Iterate until the posterior has converged (or max_iterations); write calibration.json and the prediction."""
        self._prepare()
        started = self._started = time.perf_counter()
        try:
            sigma = self.settings.sigma_start
            previous = None
            stop = None
            summaries = []
            for k in range(self.settings.max_iterations):
                summary = self._iteration(k, sigma, previous)
                summaries.append(summary)
                sigma = summary["search"]["sigma"]
                self.progress.update(self._status(k, summary["num_samples"], summary["num_samples"], summary),
                                     final=True)
                if summary["convergence"]["converged"]:
                    stop = {"criterion": "converged", "detail": summary["convergence"]["reason"]}
                    break
                previous = summary
            if stop is None:
                stop = {"criterion": "max_iterations",
                        "detail": f"{self.settings.max_iterations} iterations run without convergence: "
                                  + summaries[-1]["convergence"]["reason"]}
            return self._finish(summaries, stop, time.perf_counter() - started)
        except BaseException:
            # stop the workers (and their engines) before the lock is released to a possible next writer
            terminate = getattr(self.executor, "terminate", None)
            if terminate is not None:
                terminate()
            raise
        finally:
            self._release()

    def _next_step(self, summaries: list[dict]) -> str:
        """What to do about a calibration that did not converge."""
        last = summaries[-1]
        conv = last["convergence"]
        advice = []
        if conv["ess"] < conv["ess_needed"]:
            gain = conv["ess"] / len(summaries)
            if len(summaries) > 1:
                gain = max(conv["ess"] - summaries[-2]["convergence"]["ess"], gain / 2)
            more = max(1, math.ceil((conv["ess_needed"] - conv["ess"]) / max(gain, 1e-9)))
            advice.append(f"run more iterations: --resume --max-iterations {len(summaries) + more} (about {more} "
                          "more at the current gain in posterior ESS)")
        else:
            advice.append(f"run more iterations: --resume --max-iterations {len(summaries) + 3}")
        weak = [n for n, p in last["posterior"]["parameters"].items() if not p["identifiability"]["identified"]]
        if weak:
            advice.append(f"{', '.join(weak)} fills much of its prior box: a narrower box (from independent "
                          "knowledge) or more data where it acts will make the posterior converge faster")
        return "; ".join(advice)

    def _finish(self, summaries: list[dict], stop: dict, wall: float) -> dict:
        # the evolution figure needs only the iterations' summaries: drawn in a forked child from here on, while
        # this process computes the posterior, the prediction and the other figures
        early = self._start_figures(self._figures(summaries=summaries)[:1]) if self.plots else []
        try:
            return self._finish_with(summaries, stop, wall, early)
        except BaseException:
            # an error or a signal here: the drawing children stop too (SIGTERM: each removes its partial
            # figure) and are reaped, so that none draws on after the command has ended
            self._stop_children(early + self._late_children)
            raise

    def _finish_with(self, summaries: list[dict], stop: dict, wall: float, early: list[tuple[int, int]]) -> dict:
        from sinterflow.calibration import predict

        last = summaries[-1]
        k = last["iteration"]
        pool = self._pool(k)
        result_posterior, weights, log_lik, ssr = self._posterior(pool)
        self._write_posterior_table(pool, weights, log_lik, ssr)
        mean = {n: result_posterior["parameters"][n]["mean"] for n in self.names}
        if self.forward_model is None:
            from sinterflow.simulate import simulate_many

            params = [self.config.pair(radius=d.radius, formulation=self.formulation, dataset=d, horizon=self.t_end,
                                       **mean)
                      for d in self.settings.data]
            engine_curves = simulate_many(params, t_end=self.t_end, output_interval=self.config.output_interval,
                                          run_dir=self.output_dir / "prediction", engine=self.engine,
                                          timeout_s=self.config.timeout_s)
            mean_curves = [(np.asarray(c.time_s), np.asarray(c.neck_ratio)) for c in engine_curves]
            times = {d.label: c.characteristic_times() for d, c in zip(self.settings.data, engine_curves)}
        else:
            out = self.forward_model([mean], self.settings.data, self.t_end, self.config.output_interval)[0]
            mean_curves = [(np.asarray(c["time_s"]), np.asarray(c["a_over_R"])) for c in out]
            times = None
        self.engine_runs += len(mean_curves)
        sample_curves = self._pooled_curves(pool)
        bands = predict.calibration_bands(mean_curves, sample_curves, weights, ssr, self.noise,
                                          self.observations, seed=self.settings.seed)
        rmse = {}
        for data, (tc, yc), t, y in zip(self.settings.data, mean_curves, self.observations.times,
                                        self.observations.values):
            rmse[data.label] = neck_ratio_rmse(t, y, tc, yc, skip_zero_time=False)  # t: the likelihood's points
        coverage = predict.band_coverage(bands, self.observations)
        predict.write_band_csv(self.output_dir / "prediction.csv", bands, [d.label for d in self.settings.data],
                               title="sinterflow posterior prediction of the calibration data",
                               parameters_line=", ".join(f"{n} = {mean[n]!r} {PARAMETER_UNITS[n]}"
                                                         for n in self.names),
                               noise_line=predict.noise_line(result_posterior["noise"]))
        if self.plots:
            self._final_plots(pool, weights, summaries, bands, rmse, early)
        converged = stop["criterion"] == "converged"
        sampling = sampling_efficiency(summaries, self.settings.max_components, self.formulation)
        if sampling["caveat"]:
            self.progress.warn(sampling["caveat"])
        result = {
            "units": {**PARAMETER_UNITS, "time": "s", "neck_ratio": "1", "noise_std": "1 (a/R)"},
            "material": self.config.material,
            "state": self.config.state,
            "formulation": self.formulation,
            "converged": converged,
            "convergence": {"criterion": "posterior mean and std of every parameter (log10 where log_scale) "
                                         "changed by at most tol · std in the last iteration, and posterior "
                                         "ESS ≥ 1/tol²", "tol": self.settings.tol,
                            "reason": stop["detail"], "checks": last["convergence"]},
            "parameters": result_posterior["parameters"],
            "correlation": result_posterior["correlation"],
            "posterior": {"ess": result_posterior["ess"], "ess_fraction": result_posterior["ess_fraction"],
                          "num_samples": result_posterior["num_samples"],
                          "coordinates": result_posterior["coordinates"],
                          "samples_file": "posterior.csv"},
            "noise_model": self.noise.describe(),
            "caveats": _data_caveats(self.settings.data) + ([sampling["caveat"]] if sampling["caveat"] else []),
            "sampling_efficiency": sampling,
            "noise": result_posterior["noise"],
            "identifiability": {n: p["identifiability"]["note"] for n, p in result_posterior["parameters"].items()
                                if p["identifiability"]["note"]},
            "iterations": len(summaries),
            "stopped_by": stop,
            "search": {"about": "the filter's σ is tuned to an ESS target to place samples; it is not the noise",
                       "final_sigma": last["search"]["sigma"], "final_ess": last["search"]["ess"],
                       "final_parameters": last["search"]["parameters"]},
            "simulated_until_s": self.t_end,
            "simulated_until": "the last measured time (no later point is compared); each engine launch also "
                               "stops once none of its pairs changes any more (full merging), and the "
                               "remaining outputs repeat the last one",
            "rmse": rmse,
            "rmse_points": "measured points with t > 0" if self.settings.skip_zero_time else "all measured points",
            "rmse_of": "the curve at the posterior mean parameters",
            "band_coverage": coverage,
            "characteristic_times": times,
            "engine_hash": self.engine.hash,
            "engine": self.engine.to_dict(),
            "engine_runs_this_session": self.engine_runs,
            "wall_time_this_session_s": wall,
            "history": [{"iteration": s["iteration"], "search_sigma": s["search"]["sigma"],
                         "search_ess": s["search"]["ess"], "posterior_ess": s["posterior"]["ess"],
                         **{n: {"mean": s["posterior"]["parameters"][n]["mean"],
                                "std": s["posterior"]["parameters"][n]["std"],
                                "search_mean": s["search"]["parameters"][n]["mean"],
                                "search_std": s["search"]["parameters"][n]["std"]} for n in self.names}}
                        for s in summaries],
            "config_file": str(self.config.path),
            "config": self.config.raw,
            "data": [{"label": d.label, "file": str(d.path), "radius_m": d.radius} for d in self.settings.data],
        }
        if not converged:
            result["next_step"] = self._next_step(summaries)
            self.progress.warn(f"the calibration in {self.output_dir} did NOT converge "
                               f"({stop['detail']}). Next step: {result['next_step']}.")
        write_json(self.output_dir / "calibration.json", result)
        return result

    def _write_posterior_table(self, pool: dict, weights, log_lik, ssr) -> None:
        """posterior.csv: every pooled sample with its posterior weight (the reported posterior)."""
        labels = list(self.noise.labels)
        head = ["# sinterflow posterior samples: every simulated sample of every iteration with its importance "
                "weight against the pooled proposal (noise model: see calibration.json)",
                "# units: " + ", ".join(f"{n} [{PARAMETER_UNITS[n]}]" for n in self.names)
                + ", weight [-], log_likelihood [-] (up to a constant), ssr_* [1] (sum of squared a/R residuals)",
                ",".join(["iteration", "sample", *self.names, "weight", "log_likelihood",
                          *[f"ssr_{j}" for j in range(len(labels))]])]
        rows = [",".join([str(j), str(i), *[repr(float(v)) for v in pool["values"][r]], repr(float(weights[r])),
                          repr(float(log_lik[r])), *[repr(float(x)) for x in ssr[r]]])
                for r, (j, i) in enumerate(pool["index"])]
        atomic_write(self.output_dir / "posterior.csv", "\n".join(head + rows) + "\n")

    def _pooled_curves(self, pool: dict) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """Per pooled sample, per data set: its stored simulated curve (t [s], a/R)."""
        out = []
        for j, i in pool["index"]:
            record = self.store.load_result(int(j), int(i))
            out.append([(np.asarray(c["time_s"]), np.asarray(c["a_over_R"])) for c in record["curves"]])
        return out

    def _figures(self, *, summaries, pool=None, weights=None, bands=None, rmse=None) -> list:
        """(stem, make) of the final figures: evolution, then (given the posterior) corner and prediction."""
        from sinterflow import plots

        title = f"{self.config.material} {self.config.state}, {self.formulation} formulation"
        figures = [("evolution", lambda: plots.evolution_figure(summaries, self.names, self.log_scale, title=title))]
        if pool is None:
            return figures
        figures += [
            ("corner", lambda: plots.corner_figure(pool["values"], weights, self.names, self.lower, self.upper,
                                                   self.log_scale, title=title)),
            ("prediction", lambda: plots.band_figure(bands, self.settings.data, rmse=rmse, title=title))]
        if self.log_log:
            figures.append(("prediction_loglog", lambda: plots.band_figure(bands, self.settings.data, rmse=rmse,
                                                                           title=title, log_log=True)))
        return figures

    def _draw(self, group) -> None:
        from sinterflow import plots

        for stem, make in group:
            plots.save_all(make(), self.output_dir / stem, self.figure_formats)

    def _start_figures(self, group) -> list[tuple[int, int]]:
        """[(pid, pipe)] of a forked child drawing group, or [] after drawing it here where a fork is not safe."""
        child = self._fork_figures(group, self._draw)
        if child is not None:
            return [child]
        try:
            self._draw(group)
        except Exception as exc:  # pragma: no cover - plotting must not lose results
            self.progress.warn(f"a figure failed: {exc}")
        return []

    def _final_plots(self, pool: dict, weights, summaries, bands, rmse, children: list[tuple[int, int]]) -> None:
        """corner.png, evolution.png, prediction.png (+ log-log), in PNG and the requested extra formats.

        The evolution figure (children: already started by _finish) and the corner figure (the slowest) are drawn
        in a forked child each while this process draws the others, when this process runs no other thread then
        (the prefetch joined, the local workers stopped: a fork beside a running thread could inherit a lock it
        holds); otherwise one after the other."""
        figures = self._figures(summaries=summaries, pool=pool, weights=weights, bands=bands, rmse=rmse)[1:]
        corner = self._fork_figures(figures[:1], self._draw)
        if corner is not None:
            self._late_children.append(corner)
        try:
            self._draw(figures[1 if corner is not None else 0:])
        except Exception as exc:  # pragma: no cover - plotting must not lose results
            self.progress.warn(f"a figure failed: {exc}")
        while children or self._late_children:
            pid, reader = (children if children else self._late_children)[0]
            message = os.read(reader, 4096).decode(errors="replace")
            os.close(reader)
            _, status = os.waitpid(pid, 0)
            (children if children else self._late_children).pop(0)
            if status != 0:
                self.progress.warn(f"a figure failed: {message or f'the drawing process ended with status {status}'}")

    @staticmethod
    def _stop_children(children: list[tuple[int, int]]) -> None:
        """SIGTERM and reap drawing children that have not been waited for."""
        for pid, reader in children:
            for call, argument in ((lambda p: os.kill(p, signal.SIGTERM), pid), (lambda p: os.waitpid(p, 0), pid),
                                   (os.close, reader)):
                try:
                    call(argument)
                except OSError:
                    pass
        children.clear()

    def _fork_figures(self, group, draw) -> tuple[int, int] | None:
        """(pid, pipe) of a child drawing group, or None where a fork is not safe or not available."""
        if self._prefetch is not None:
            self._prefetch.join()
        if isinstance(self.executor, LocalExecutor):
            self.executor.close()                 # its pool threads end; a later use starts new workers
        if not hasattr(os, "fork") or threading.active_count() != 1:
            return None
        reader, writer = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: draw, report, and leave without running the parent's exit handlers
            from sinterflow.locking import close_inherited_locks

            close_inherited_locks()               # the output directory's lock stays the parent's alone
            os.close(reader)
            code = 0
            try:
                draw(group)
            except BaseException as exc:  # noqa: BLE001 - reported to the parent, which warns
                os.write(writer, str(exc).encode()[:4000])
                code = 1
            os.close(writer)
            os._exit(code)
        os.close(writer)
        return pid, reader


# The posterior ESS gained per simulated sample over the last iterations, below which the proposals fit the
# posterior poorly.  Measured over the eight calibrations of `make paper` (README "What it gives"), whose posteriors
# match an exact grid (means within 0.05 std): 0.74-0.94; 0.26 for PS 30 µm reference with one mixture component
# (the shipped config gives it two), whose ESS of 400 came with δc 0.17 std off the grid's mean and 0.86 of its std.
SAMPLING_EFFICIENCY_FLOOR = 0.5
SAMPLING_WINDOW = 5           # iterations


def sampling_efficiency(summaries: list[dict], max_components: int, formulation: str) -> dict:
    """The posterior ESS gained per sample over the last SAMPLING_WINDOW iterations, and a caveat when it is below
    SAMPLING_EFFICIENCY_FLOOR (None when the run is shorter than the window plus one)."""
    out = {"about": "posterior ESS gained per simulated sample over the last iterations; near 1 when the "
                    "proposals fit the posterior, low when they do not (a curved or multimodal posterior), and "
                    "then the ESS can overstate how well the posterior is sampled",
           "iterations": SAMPLING_WINDOW, "gain_per_sample": None, "floor": SAMPLING_EFFICIENCY_FLOOR,
           "caveat": None}
    if len(summaries) <= SAMPLING_WINDOW:
        return out
    window = summaries[-SAMPLING_WINDOW:]
    gained = window[-1]["posterior"]["ess"] - summaries[-SAMPLING_WINDOW - 1]["posterior"]["ess"]
    gain = gained / sum(s["num_samples"] for s in window)
    out["gain_per_sample"] = gain
    if gain < SAMPLING_EFFICIENCY_FLOOR:
        out["caveat"] = (f"the posterior ESS grew by only {gain:.2f} per sample over the last {SAMPLING_WINDOW} "
                         f"iterations: the proposals ({max_components} Gaussian component"
                         f"{'s' if max_components != 1 else ''}) fit the posterior poorly, and its ESS may "
                         "overstate how well it is sampled (measured: a curved posterior 0.17 std off an exact "
                         f"grid's at 0.26 per sample); more components usually help (calibration.max_components: "
                         f"{{{formulation}: {min(max_components + 1, 100)}}})")
    return out


def _data_caveats(datasets) -> list[str]:
    """Warnings about data that break the noise model's independence assumption (a 'data_kind: derived' header)."""
    caveats = []
    for data in datasets:
        try:
            header = [ln.lower() for ln in Path(data.path).read_text().splitlines() if ln.startswith("#")]
        except OSError:
            continue
        if any(ln.startswith("# data_kind:") and "derived" in ln for ln in header):
            caveats.append(f"{data.label}: the file holds interpolated (derived) points, not independent "
                           "measurements; the posterior treats each point as an independent measurement, so its "
                           "width is too small by an unknown factor (about sqrt(points / measured points))")
    return caveats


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


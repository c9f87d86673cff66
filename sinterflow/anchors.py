"""Speed anchors of `make bench`: the same pair law as a bare C loop, and GrainLearning 2.0.5 driving it.

The C loop is sinterflow's own scalar integrator (sinterflow.physics.contact, consistent formulation, equal
spheres: velocity Verlet, the normal force of spec 2, the exact-relaxation rate of spec 3b) written in C, with
no engine around it: the least any implementation of this law at Δt = tc/50 must compute.  GrainLearning
(installed by the bench into a venv of its own, because it pins numpy < 2) runs its iterative Bayesian filter
with that loop as the forward model, as its users would.  Nothing here produces results; the bench prints
the wall times beside sinterflow's and checks that the C loop gives the engine's curve.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sinterflow.physics.contact import law_constants
from sinterflow.physics.parameters import PairParameters, time_grid

GRAINLEARNING = "grainlearning==2.0.5"

# argv: the pair's constants; stdin: one "separation_distance fluidity" per line; stdout: a/R per output.
PAIR_LAW_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

int main(int argc, char **argv) {
  if (argc != 16) { fprintf(stderr, "15 constants expected\n"); return 2; }
  double k1 = atof(argv[1]), k2max = atof(argv[2]), kc = atof(argv[3]), gn = atof(argv[4]);
  double deltaf = atof(argv[5]), dk = atof(argv[6]), fa = atof(argv[7]), diam = atof(argv[8]);
  double a0sq = atof(argv[9]), invmass = atof(argv[10]), contact = atof(argv[11]), dt = atof(argv[12]);
  long per = atol(argv[13]), outputs = atol(argv[14]);
  double gam = atof(argv[15]);
  const double pre2 = 63.0 * M_PI * M_PI * M_PI / 16.0;
  double dc, c1;
  while (scanf("%lf %lf", &dc, &c1) == 2) {
    double A = pre2 * (dc / diam) * (dc / diam) * (2.0 * c1 * gam / diam), B = 8.0 * c1 * gam / diam;
    double dist = (1.0 - 1e-5) * contact, v = 0.0, dp = 0.0, half = 0.5 * dt;
    /* set-up force (history not updated) */
    double ov = contact - dist, ld = ov / (1.0 + 1.0 / (dk * ov)), p0 = fmax(dp, fmin(ld, deltaf));
    double force = (k1 * (1.0 + dk * p0)) * (ov - p0) - fa;
    printf("%.17g", sqrt(ov / diam));
    for (long k = 1; k <= outputs; k++) {
      for (long s = 0; s < per; s++) {
        v += half * force * invmass;
        dist += dt * v;
        ov = contact - dist;
        if (ov > 0) {
          ld = ov / (1.0 + 1.0 / (dk * ov));
          dp = fmax(dp, fmin(ld, deltaf));
          double k2 = k1 * (1.0 + dk * dp), fe = k2 * (ov - dp);
          if (fe < -kc * ov) { dp = (1.0 + kc / k2) * ov; fe = -kc * ov; }
          double fn = fe - gn * v, rate = 0.0, r2 = ov / diam, g = 0.0;
          if (r2 > a0sq) {
            double t2 = pow(r2, 3.5) / A, t3 = r2 / B;
            g = (t2 <= t3) ? (2.0 / 7.0) * ov / t2 : diam * B;
            double x = g * k2 * dt / fa, steady = fa * (-v) / g;
            rate = ((-v) * dt - (fn - steady) * expm1(-x) / k2) / dt;
          }
          dp = fmin(fmax(dp + rate * dt, 0.0), deltaf);
          force = fn - fa;
        } else {
          force = 0.0; dp = 0.0;
        }
        v += half * force * invmass;
      }
      ov = contact - dist;
      printf(" %.17g", sqrt(ov > 0 ? ov / diam : 0.0));
    }
    printf("\n");
    fflush(stdout);
  }
  return 0;
}
"""


def build_pair_law(work: Path) -> Path:
    """Compile the C loop (gcc -O2, no fast-math) into work/pairlaw; returns the binary."""
    source, binary = work / "pairlaw.c", work / "pairlaw"
    source.write_text(PAIR_LAW_C)
    subprocess.run(["gcc", "-O2", "-o", str(binary), str(source), "-lm"], check=True, capture_output=True, text=True)
    return binary


def pair_law_arguments(p: PairParameters, t_end: float, output_interval: float) -> list[str]:
    """The C loop's argv for an equal-sphere pair in the consistent formulation at sinterflow's Δt = tc/50."""
    if p.formulation != "consistent" or not p.equal:
        raise ValueError("the C loop implements equal spheres in the consistent formulation")
    c = law_constants(p)
    dt, per_output, outputs = time_grid(p, t_end, output_interval)
    mass = p.mass
    values = [c.k1, c.k2max, c.kc, c.gamma_n, c.fluid_limit, c.slope, c.adhesive_force, c.diameter, c.a0_squared,
              2.0 / mass, 2.0 * p.radius, dt]
    return [repr(float(x)) for x in values] + [str(per_output), str(outputs), repr(float(p.surface_tension))]


def run_pair_law(binary: Path, arguments: list[str], samples: list[tuple[float, float]]) -> np.ndarray:
    """a/R (samples, outputs + 1) from the C loop for (separation_distance, fluidity) samples."""
    text = "".join(f"{dc!r} {c1!r}\n" for dc, c1 in samples)
    out = subprocess.run([str(binary), *arguments], input=text, capture_output=True, text=True, check=True).stdout
    return np.array([[float(x) for x in line.split()] for line in out.splitlines()])


# GrainLearning's own iterative Bayesian filter on the C loop, calibrating log10 δc and log10 C1 in the
# config's box (its Halton start, ESS target 0.3, one Gaussian component, 50 samples per iteration); runs in
# the GrainLearning venv.  argv: a JSON file with the C loop, its argv, the data and the settings.
GRAINLEARNING_DRIVER = r"""
import json, subprocess, sys, time
import numpy as np
from grainlearning import BayesianCalibration
from grainlearning.dynamic_systems import DynamicSystem

job = json.load(open(sys.argv[1]))
t_obs = np.array(job["time_s"]); y_obs = np.array(job["a_over_R"])
grid = np.arange(job["outputs"] + 1) * job["output_interval"]

def run(calib):
    samples = 10.0 ** np.asarray(calib.system.param_data)
    text = "".join(f"{dc!r} {c1!r}\n" for dc, c1 in samples)
    out = subprocess.run([job["binary"], *job["arguments"]], input=text, capture_output=True, text=True,
                         check=True).stdout
    curves = [np.interp(t_obs, grid, [float(x) for x in line.split()]) for line in out.splitlines()]
    calib.system.set_sim_data(np.array(curves)[:, np.newaxis, :])

started = time.perf_counter()
calibration = BayesianCalibration.from_dict({
    "num_iter": job["num_iter"], "callback": run, "save_fig": -1,
    "system": {"system_type": DynamicSystem, "param_names": ["log10_dc", "log10_c1"],
               "param_min": job["param_min"], "param_max": job["param_max"], "num_samples": job["num_samples"],
               "obs_data": [y_obs.tolist()], "ctrl_data": t_obs.tolist(), "sigma_tol": job["sigma_tol"]},
    "inference": {"Bayes_filter": {"ess_target": 0.3}, "sampling": {"max_num_components": 1}},
})
calibration.run()
wall = time.perf_counter() - started
posterior = calibration.inference.Bayes_filter.posteriors[-1, :]   # (steps, samples): the last step
params = 10.0 ** np.asarray(calibration.system.param_data)
done = calibration.inference.param_data_list[:calibration.curr_iter + 1]
log10 = np.asarray(calibration.system.param_data)          # its samples' log10 (δc, C1), as it samples them
log10_mean = posterior @ log10
print(json.dumps({"wall_s": wall, "iterations": min(calibration.curr_iter + 1, job["num_iter"]),
                  "engine_runs": int(sum(len(p) for p in done)),
                  "sigma": float(np.ravel(calibration.system.sigma_max)[0]),
                  "mean": (posterior @ params).tolist(), "log10_mean": log10_mean.tolist(),
                  "log10_std": np.sqrt(posterior @ (log10 - log10_mean) ** 2).tolist(),
                  "ess": float(1.0 / np.sum(posterior ** 2)), "last_samples": len(posterior)}))
"""


def grainlearning_python(work: Path) -> tuple[Path | None, str]:
    """A venv with GrainLearning 2.0.5 (numpy < 2) from the configured package index: (python, message)."""
    venv = work / "grainlearning-venv"
    python = venv / "bin" / "python"
    try:
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, text=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", GRAINLEARNING, "numpy<2"], check=True,
                       capture_output=True, text=True, timeout=900)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        detail = getattr(exc, "stderr", "") or str(exc)
        return None, f"{GRAINLEARNING} could not be installed ({' '.join(str(detail).split())[-300:]})"
    return python, "installed"


def run_grainlearning(python: Path, binary: Path, arguments: list[str], data_t: np.ndarray, data_y: np.ndarray,
                      boxes: dict[str, tuple[float, float]], *, outputs: int, output_interval: float,
                      num_samples: int = 50, num_iter: int = 10, sigma_tol: float = 1e-3, work: Path) -> dict:
    """GrainLearning's calibration of Exp91D on the C loop; its wall time (own clock) and iterations.

    sigma_tol: GrainLearning's stop once its σ falls below it (1e-3, its usual use); 0 runs all num_iter
    iterations (the same number of runs as another calibration)."""
    job = {"binary": str(binary), "arguments": arguments, "time_s": list(map(float, data_t)),
           "a_over_R": list(map(float, data_y)), "outputs": outputs, "output_interval": output_interval,
           "param_min": [float(np.log10(boxes[n][0])) for n in ("separation_distance", "fluidity")],
           "param_max": [float(np.log10(boxes[n][1])) for n in ("separation_distance", "fluidity")],
           "num_samples": num_samples, "num_iter": num_iter, "sigma_tol": sigma_tol}
    (work / "grainlearning_job.json").write_text(json.dumps(job))
    (work / "grainlearning_driver.py").write_text(GRAINLEARNING_DRIVER)
    started = time.perf_counter()
    result = subprocess.run([str(python), str(work / "grainlearning_driver.py"), str(work / "grainlearning_job.json")],
                            capture_output=True, text=True, cwd=work, env={**os.environ, "MPLBACKEND": "Agg"})
    if result.returncode != 0:
        raise RuntimeError(f"the GrainLearning run failed: {result.stderr[-1500:]}")
    out = json.loads(result.stdout.strip().splitlines()[-1])
    out["process_wall_s"] = time.perf_counter() - started
    return out


def have_compiler() -> bool:
    """Whether gcc is on PATH (the C loop needs it)."""
    return shutil.which("gcc") is not None

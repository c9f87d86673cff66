"""The calibration loop on the real engine: recovery of a known truth, the paper's PA12 curve, resume, Dask."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from sinterflow.calibration.loop import Calibration, Progress
from sinterflow.config import load_config
from sinterflow.errors import ConfigError
from sinterflow.executors import LocalExecutor
from sinterflow.paths import CONFIGS_DIR
from sinterflow.simulate import simulate_many

from .conftest import EXP91D

pytestmark = pytest.mark.engine


def small_config(tmp_path: Path, *, data_file: Path = EXP91D, radius: float = 32.1e-6, num_samples: int = 12,
                 max_iterations: int = 3, t_end: float = 16.0, **calibration) -> Path:
    """A reduced PA12 calibration config written to tmp_path; at most 10 pairs per launch, so that an iteration
    of 12 samples takes two launches (the kill and resume tests stop a calibration between them)."""
    raw = yaml.safe_load((CONFIGS_DIR / "pa12_virgin.yaml").read_text())
    raw["t_end"] = t_end
    raw["calibration"]["data"] = [{"file": str(data_file), "radius": radius}]
    raw["calibration"].update({"num_samples": num_samples, "max_iterations": max_iterations, "pairs_per_launch": 10,
                               **calibration})
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def quiet() -> Progress:
    return Progress(enabled=False)


@pytest.mark.slow
def test_recovers_known_truth(tmp_path, engine):
    """Engine data at a known (δc, C1) with noise std 0.01: truth inside the 90 % intervals, noise recovered."""
    truth = {"separation_distance": 1.5e-6, "fluidity": 1.0e-5}
    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    curve = simulate_many([cfg.pair(**truth)], t_end=12.0, output_interval=1 / 6, engine=engine)[0]
    rng = np.random.default_rng(7)
    keep = curve.time_s > 0
    t = curve.time_s[keep]
    y = curve.neck_ratio[keep] + 0.01 * rng.standard_normal(keep.sum())
    data = tmp_path / "synthetic.csv"
    data.write_text("# particle_radius_R_m: 3.21e-5\ntime_s,a_over_R\n"
                    + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, y)))
    path = small_config(tmp_path, data_file=data, num_samples=30, max_iterations=20, t_end=12.0, tol=0.1)
    result = Calibration(load_config(path), tmp_path / "out", executor=LocalExecutor(2), engine=engine,
                         progress=quiet()).run()
    assert result["converged"], result["stopped_by"]
    for name, value in truth.items():
        estimate = result["parameters"][name]
        assert estimate["q05"] <= value <= estimate["q95"], (name, estimate)
        assert abs(estimate["mean"] - value) / value < 0.1, (name, estimate)
    (noise,) = result["noise"].values()
    assert abs(noise["std"] / 0.01 - 1) < 0.3, noise
    coverage = next(iter(result["band_coverage"].values()))
    assert coverage["inside_90_predictive"] >= 0.75, coverage


@pytest.fixture(scope="module")
def pa12_shipped(tmp_path_factory, engine):
    """The shipped PA12 virgin calibration (consistent formulation), run once for several checks."""
    out = tmp_path_factory.mktemp("pa12") / "consistent"
    result = Calibration(load_config(CONFIGS_DIR / "pa12_virgin.yaml"), out, executor=LocalExecutor(2),
                         engine=engine, progress=quiet(), log_log=True, figure_formats=("pdf",)).run()
    return out, result


def _check_outputs(out: Path, result: dict, iteration_figures: bool = False) -> None:
    for name in ("calibration.json", "prediction.csv", "prediction.png", "run.json", "config.yaml",
                 "posterior.csv", "corner.png", "evolution.png"):
        assert (out / name).is_file(), name
    iters = sorted(out.glob("iter_*"))
    assert len(iters) == result["iterations"]
    for directory in iters:
        for name in ("samples.csv", "weights.csv", "simulated.csv", "posterior.json", "mixture.json"):
            assert (directory / name).is_file(), (directory, name)
        for name in ("parameters.png", "ensemble.png"):     # drawn on request (--iteration-figures)
            assert (directory / name).is_file() == iteration_figures, (directory, name)
        assert len(list((directory / "simulations").glob("sample_*.json"))) == 50
    for value in result["parameters"].values():
        assert set(value) >= {"mean", "std", "cv_percent", "q05", "q50", "q95", "most_probable", "identifiability"}
    header = (out / "prediction.csv").read_text().splitlines()
    assert header[4].startswith("time_s,a_over_R,credible_q05") and "[s]" in header[1]


@pytest.mark.slow
def test_pa12_virgin_exp91d_consistent(pa12_shipped):
    """The shipped PA12 virgin config converges by its own criterion and fits Exp91D to the README's RMSE."""
    out, result = pa12_shipped
    assert result["converged"] is True and result["stopped_by"]["criterion"] == "converged"
    (rmse,) = result["rmse"].values()
    assert rmse <= 0.035
    _check_outputs(out, result)
    for name in ("corner.pdf", "evolution.pdf", "prediction.pdf", "prediction_loglog.png"):
        assert (out / name).is_file(), name
    # δc is barely identified by Exp91D (one point before t_vis): the report must say so; C1 is well identified
    assert "separation_distance" in result["identifiability"] and "fluidity" not in result["identifiability"]
    c1 = result["parameters"]["fluidity"]
    assert 1.0 < c1["cv_percent"] < 6.0       # a 3 % CV at the noise the data show (the filter's σ gave 1.3 %)
    (noise,) = result["noise"].values()
    assert 0.025 < noise["std"] < 0.05        # the misfit of the best fit is 0.030 with 13 points
    coverage = next(iter(result["band_coverage"].values()))
    assert coverage["inside_90_predictive"] >= 0.75
    # its proposals fit the posterior (measured 0.74 posterior ESS per sample over the last 5 iterations): no caveat
    assert result["sampling_efficiency"]["gain_per_sample"] > 0.7 and result["sampling_efficiency"]["caveat"] is None
    assert result["caveats"] == []


@pytest.mark.slow
def test_predict_on_workers_equals_one_process(pa12_shipped, tmp_path, run_cli):
    """`sinterflow predict --jobs 2` (one engine launch per curve on two worker processes) writes the files of
    `--jobs 1` (one process, its launches in turn) bit for bit; --jobs 0 is the one-paragraph error."""
    from .conftest import NECK_DATA

    out, _ = pa12_shipped
    data = [NECK_DATA / "raw" / name for name in ("PA12_virgin_R28.85um_exp91B.csv", "PA12_virgin_R33.14um_exp51B.csv",
                                                  "PA12_virgin_R25.84um_exp51.csv")]
    for jobs in (1, 2):
        result = run_cli("predict", out, *data, "--output", tmp_path / f"jobs{jobs}", "--jobs", jobs, timeout=300)
        assert result.returncode == 0, result.stderr
    for name in ("prediction.csv", "prediction.json", "prediction.png"):
        assert (tmp_path / "jobs1" / name).read_bytes() == (tmp_path / "jobs2" / name).read_bytes(), name
    assert len(list((tmp_path / "jobs2" / "engine").glob("curve_*"))) == 3     # one launch per curve
    bad = run_cli("predict", out, *data, "--output", tmp_path / "bad", "--jobs", 0)
    assert bad.returncode != 0 and "--jobs" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_pa12_virgin_exp91d_reference(tmp_path, engine):
    """The shipped config in the reference formulation converges too and reaches its RMSE."""
    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    out = tmp_path / "reference"
    result = Calibration(cfg, out, formulation="reference", executor=LocalExecutor(2), engine=engine,
                         progress=quiet(), iteration_plots=True).run()
    assert result["formulation"] == "reference"
    assert result["converged"] is True, result["stopped_by"]
    (rmse,) = result["rmse"].values()
    assert rmse <= 0.05
    _check_outputs(out, result, iteration_figures=True)


def _grid_pairs(cfg, dc_grid, c1_grid):
    return [cfg.pair(separation_distance=float(dc), fluidity=float(c1)) for dc in dc_grid for c1 in c1_grid]


def _simulate_half(args):
    params, t_end, engine = args
    curves = simulate_many(params, t_end=t_end, output_interval=1 / 6, engine=engine)
    return [(c.time_s, c.neck_ratio) for c in curves]


@pytest.mark.slow
def test_posterior_agrees_with_a_brute_force_grid(pa12_shipped, engine):
    """Exp91D: the reported means, stds and correlation match a 40 x 40 grid posterior of the same noise model."""
    from concurrent.futures import ProcessPoolExecutor

    from sinterflow.config import read_curve

    out, result = pa12_shipped
    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    data = read_curve(EXP91D, radius=32.1e-6)
    t, y = np.asarray(data.time_s), np.asarray(data.neck_ratio)
    t, y = t[t > 0], y[t > 0]
    # the prior box in δc (log-uniform); in C1 ±12 % around the optimum (about ±4 posterior std), checked below
    dc_grid = np.logspace(-8, np.log10(9e-6), 40)
    c1_grid = np.logspace(np.log10(2.38e-5), np.log10(3.05e-5), 40)
    pairs = _grid_pairs(cfg, dc_grid, c1_grid)
    half = len(pairs) // 2
    with ProcessPoolExecutor(2) as pool:          # two engine launches of 800 pairs, one per core
        curves = [c for part in pool.map(_simulate_half, [(pairs[:half], t[-1], engine),
                                                          (pairs[half:], t[-1], engine)]) for c in part]
    ssr = np.array([np.sum((np.interp(t, tc, yc) - y) ** 2) for tc, yc in curves])
    log_post = -0.5 * len(y) * np.log(ssr)       # Jeffreys-marginalised Gaussian noise, log-uniform prior
    w = np.exp(log_post - log_post.max())
    w = (w / w.sum()).reshape(40, 40)
    assert w[:, 0].sum() < 0.01 and w[:, -1].sum() < 0.01    # the C1 range holds the posterior
    DC, C1 = np.meshgrid(dc_grid, c1_grid, indexing="ij")
    grid = {}
    for name, X in (("separation_distance", DC), ("fluidity", C1)):
        m = float(np.sum(w * X))
        grid[name] = (m, float(np.sqrt(np.sum(w * (X - m) ** 2))))
    correlation = float(np.sum(w * (DC - grid["separation_distance"][0]) * (C1 - grid["fluidity"][0]))
                        / (grid["separation_distance"][1] * grid["fluidity"][1]))
    for name, (mean, std) in grid.items():
        reported = result["parameters"][name]
        assert abs(reported["mean"] / mean - 1) < 0.10, (name, reported["mean"], mean)
        assert abs(reported["std"] / std - 1) < 0.25, (name, reported["std"], std)
    assert abs(result["correlation"]["separation_distance:fluidity"]["linear"] - correlation) < 0.15


def _ssr_of_chunk(args):
    """SSR of each (log10 δc, log10 C1) of a chunk against one measured curve: one engine launch (in a worker)."""
    config_path, formulation, points, t, y, engine = args
    cfg = load_config(config_path)
    data = cfg.calibration.data[0]
    pairs = [cfg.pair(radius=data.radius, formulation=formulation, dataset=data, horizon=float(t[-1]),
                      separation_distance=10.0 ** d, fluidity=10.0 ** c) for d, c in points]
    curves = simulate_many(pairs, t_end=float(t[-1]), output_interval=cfg.output_interval, engine=engine)
    return [float(np.sum((np.interp(t, c.time_s, c.neck_ratio) - y) ** 2)) for c in curves]


@pytest.mark.slow
def test_ps_r30_reference_posterior_agrees_with_an_exact_grid(tmp_path, engine):
    """PS R = 30 µm, reference formulation, whose posterior is curved (δc-C1 correlation -0.77 in log10): the
    shipped calibration (two mixture components for this formulation, configs/ps_r30.yaml) gives the means within
    0.06 posterior std and the stds within 5 % of a 61 x 61 grid posterior in log10 δc and log10 C1 of the same
    noise model and prior, and the log10 correlation within 0.06 (measured: 0.03 and 0.015 std, stds 0.98 and 1.01
    of the grid's, correlation -0.54 against -0.51; with one component it took 33 iterations and gave δc 0.17 std
    off with 0.86 of its std and a correlation of -0.77)."""
    from concurrent.futures import ProcessPoolExecutor

    config_path = CONFIGS_DIR / "ps_r30.yaml"
    cfg = load_config(config_path)
    assert cfg.calibration.components("reference") == 2 and cfg.calibration.components("consistent") == 1
    out = tmp_path / "cal"
    result = Calibration(cfg, out, formulation="reference", executor=LocalExecutor(2), engine=engine,
                         progress=Progress(enabled=False)).run()
    assert result["converged"] and result["iterations"] <= 16     # measured 14
    assert result["sampling_efficiency"]["gain_per_sample"] > 0.75 and result["caveats"] == []   # measured 0.81
    data = cfg.calibration.data[0]
    t, y = np.asarray(data.time_s), np.asarray(data.neck_ratio)
    t, y = t[t > 0], y[t > 0]
    dc, c1 = np.linspace(-8.0, -5.8, 61), np.linspace(1.55, 2.15, 61)   # the box's lower δc edge; about ±7 std
    points = [(d, c) for d in dc for c in c1]
    chunks = [(config_path, "reference", points[i:i + 25], t, y, engine) for i in range(0, len(points), 25)]
    with ProcessPoolExecutor(2) as pool:
        ssr = np.array([v for part in pool.map(_ssr_of_chunk, chunks) for v in part])
    log_post = -0.5 * len(y) * np.log(ssr)       # Jeffreys-marginalised Gaussian noise; log-uniform prior
    w = np.exp(log_post - log_post.max())
    w /= w.sum()
    grid = w.reshape(61, 61)
    assert grid[0].sum() + grid[-1].sum() + grid[:, 0].sum() + grid[:, -1].sum() < 1e-3   # the grid holds it
    coords = np.array(points)
    mean = w @ coords
    std = np.sqrt(w @ (coords - mean) ** 2)
    for j, name in enumerate(("separation_distance", "fluidity")):
        reported = result["parameters"][name]
        assert abs(reported["log10_mean"] - mean[j]) <= 0.06 * std[j], (name, reported["log10_mean"], mean[j])
        assert abs(reported["log10_std"] / std[j] - 1) <= 0.05, (name, reported["log10_std"], std[j])
    correlation = float(w @ ((coords[:, 0] - mean[0]) * (coords[:, 1] - mean[1])) / (std[0] * std[1]))
    assert abs(result["correlation"]["separation_distance:fluidity"]["log10"] - correlation) <= 0.06


def _run_cli(config: Path, out: Path, *extra: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sinterflow.cli", "calibrate", str(config), "--output", str(out),
                             "--jobs", "1", "--quiet", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, **kwargs)


def _wait_for_samples(directory: Path, count: int, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and len(list(directory.glob("sample_*.json"))) < count:
        time.sleep(0.02)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, engine):
    """(config, results) of one uninterrupted reduced calibration, shared by the interruption tests."""
    base = tmp_path_factory.mktemp("uninterrupted")
    config = small_config(base, num_samples=12, max_iterations=2, t_end=16.0)
    proc = _run_cli(config, base / "out")
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    return config, _results(base / "out")


def _results(out: Path) -> dict:
    data = json.loads((out / "calibration.json").read_text())
    return {"parameters": data["parameters"], "history": data["history"], "rmse": data["rmse"],
            "stopped_by": data["stopped_by"]}


@pytest.mark.slow
def test_resume_after_kill_equals_uninterrupted(tmp_path, uninterrupted):
    """kill -9 in the middle of an iteration, then --resume: same posterior, no completed sample re-run."""
    config, reference = uninterrupted
    out = tmp_path / "interrupted"
    proc = _run_cli(config, out)
    sims = out / "iter_001" / "simulations"
    _wait_for_samples(sims, 2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted(sims.glob("sample_*.json"))
    assert 2 <= len(done) < 12, "the kill must land inside iteration 1"
    assert not (out / "iter_001" / "posterior.json").exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in done}
    # a half-written file left by the kill must not count as complete
    (sims / ".sample_0011.json.999.tmp").write_text('{"sample": 11, "curv')

    again = _run_cli(config, out)
    assert again.wait(timeout=30) != 0
    assert "--resume" in again.stderr.read()

    resumed = _run_cli(config, out, "--resume")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    assert _results(out) == reference
    for name, stamp in stamps.items():
        assert (sims / name).stat().st_mtime_ns == stamp, f"{name} was run again"


@pytest.mark.slow
def test_resume_with_more_iterations_continues(tmp_path, uninterrupted):
    """The advice after max_iterations (--resume --max-iterations N) works: the first iteration is kept, not
    re-run, and the result equals an uninterrupted run of N iterations."""
    config, reference = uninterrupted
    out = tmp_path / "extended"
    first = _run_cli(config, out, "--max-iterations", "1")
    assert first.wait(timeout=300) == 0, first.stderr.read()
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "iter_000" / "simulations").glob("sample_*.json")}
    assert stamps and not (out / "iter_001").exists()
    more = _run_cli(config, out, "--resume", "--max-iterations", "2")
    assert more.wait(timeout=300) == 0, more.stderr.read()
    assert _results(out) == reference
    for name, stamp in stamps.items():
        assert (out / "iter_000" / "simulations" / name).stat().st_mtime_ns == stamp, f"{name} was run again"


def test_second_writer_is_refused(tmp_path, engine):
    """Two calibrations writing the same directory: the second refuses with a clear message."""
    import fcntl

    config = small_config(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        handle.write("pid 12345\n")
        handle.flush()
        proc = _run_cli(config, out)
        assert proc.wait(timeout=60) != 0
        err = proc.stderr.read()
    assert "another writer" in err and "pid 12345" in err and "Traceback" not in err
    assert not (out / "iter_000").exists()


def test_resume_refuses_a_changed_config(tmp_path, engine):
    config = small_config(tmp_path, num_samples=4, max_iterations=1, t_end=4.0)
    out = tmp_path / "out"
    Calibration(load_config(config), out, engine=engine, progress=quiet()).run()
    raw = yaml.safe_load(config.read_text())
    raw["calibration"]["seed"] = 99
    config.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="different config_sha256"):
        Calibration(load_config(config), out, engine=engine, resume=True, progress=quiet()).run()


def test_reference_formulation_override_uses_its_box(tmp_path, engine):
    """--formulation reference calibrates in the reference box (paper's C1 range)."""
    config = small_config(tmp_path, num_samples=6, max_iterations=1, t_end=4.0)
    out = tmp_path / "ref"
    result = Calibration(load_config(config), out, formulation="reference", engine=engine, progress=quiet()).run()
    assert result["formulation"] == "reference"
    text = (out / "iter_000" / "samples.csv").read_text().splitlines()
    values = np.array([[float(x) for x in ln.split(",")] for ln in text[4:]])
    assert values[:, 2].min() >= 1e-3 and values[:, 2].max() <= 10.0


@pytest.fixture
def dask_cluster(tmp_path):
    """A real Dask scheduler and two workers on 127.0.0.1."""
    from .conftest import dask_processes

    with dask_processes(tmp_path, 2) as (address, _, _):
        yield address


@pytest.mark.slow
def test_dask_executor_gives_local_result(tmp_path, uninterrupted, dask_cluster):
    config, local = uninterrupted
    remote = tmp_path / "dask"
    proc = _run_cli(config, remote, "--executor", "dask", "--scheduler", dask_cluster)
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    assert _results(remote) == local


@pytest.mark.slow
def test_resume_after_a_crashed_engine_run(tmp_path, engine, uninterrupted):
    """An engine run that crashes mid-calibration stops it with a clear error; --resume then completes it."""
    counter, trigger = tmp_path / "launches", tmp_path / "crash"
    wrapper = tmp_path / "engine.sh"
    wrapper.write_text(
        "#!/bin/sh\n"
        f'if [ "$1" = "-h" ]; then exec {engine.path} -h; fi\n'
        f"n=$(cat {counter} 2>/dev/null || echo 0); n=$((n+1)); echo $n > {counter}\n"
        f'if [ -f {trigger} ] && [ "$n" -eq 3 ]; then echo "ERROR: simulated engine crash"; exit 1; fi\n'
        f'exec {engine.path} "$@"\n')
    wrapper.chmod(0o755)
    config, reference = uninterrupted
    trigger.write_text("")
    out = tmp_path / "crashed"
    proc = _run_cli(config, out, "--engine", str(wrapper))
    assert proc.wait(timeout=300) != 0
    err = proc.stderr.read()
    assert "simulated engine crash" in err and "Traceback" not in err and "run directory is kept" in err
    assert (out / "iter_000" / "posterior.json").is_file()          # iteration 0 was complete
    assert not (out / "iter_001" / "posterior.json").exists()
    trigger.unlink()
    proc = _run_cli(config, out, "--engine", str(wrapper), "--resume")
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    # the wrapper is another binary (another engine hash) running the same engine: same posterior
    assert _results(out) == reference


def test_joint_calibration_of_several_curves(tmp_path, engine):
    """Several measured curves, each with its own radius, are calibrated jointly."""
    raw = yaml.safe_load((CONFIGS_DIR / "pa12_virgin.yaml").read_text())
    other = EXP91D.parent / "PA12_virgin_R30.44um_exp91C.csv"
    raw["calibration"]["data"] = [{"file": str(EXP91D), "radius": 32.1e-6}, {"file": str(other)}]
    raw["calibration"].update({"num_samples": 6, "max_iterations": 1})
    raw["t_end"] = 16.0
    path = tmp_path / "joint.yaml"
    path.write_text(yaml.safe_dump(raw))
    result = Calibration(load_config(path), tmp_path / "out", engine=engine, progress=quiet()).run()
    assert set(result["rmse"]) == {EXP91D.stem, other.stem}
    record = json.loads((tmp_path / "out" / "iter_000" / "simulations" / "sample_0000.json").read_text())
    assert [c["radius_m"] for c in record["curves"]] == [32.1e-6, 3.044e-5]
    assert record["curves"][0]["a_over_R"] != record["curves"][1]["a_over_R"]
    header = (tmp_path / "out" / "prediction.csv").read_text().splitlines()[4]
    assert header.startswith("dataset,time_s,a_over_R,credible_q05")
    simulated = (tmp_path / "out" / "iter_000" / "simulated.csv").read_text().splitlines()
    n_obs = sum(1 for d in (EXP91D, other) for ln in d.read_text().splitlines()
                if ln and ln[0].isdigit() and float(ln.split(",")[0]) > 0)
    assert len(simulated[2].split(",")) == 1 + n_obs


@pytest.mark.slow
def test_ctrl_c_then_resume(tmp_path, engine, uninterrupted):
    """Ctrl-C (SIGINT) mid-iteration: a clean message, exit 130, and --resume gives the uninterrupted result."""
    config, reference = uninterrupted
    # an engine wrapper holds the third launch (inside iteration 1) until Ctrl-C, so that the interrupt lands
    # while work remains however fast the machine is
    counter, hold, started = tmp_path / "launches", tmp_path / "hold", tmp_path / "started"
    wrapper = tmp_path / "engine.sh"
    wrapper.write_text(
        "#!/bin/sh\n"
        f'if [ "$1" = "-h" ]; then exec {engine.path} -h; fi\n'
        f"n=$(cat {counter} 2>/dev/null || echo 0); n=$((n+1)); echo $n > {counter}\n"
        f'if [ -f {hold} ] && [ "$n" -ge 3 ]; then touch {started}; sleep 60; fi\n'
        f'exec {engine.path} "$@"\n')
    wrapper.chmod(0o755)
    hold.write_text("")
    out = tmp_path / "interrupted"
    # a terminal's Ctrl-C: SIGINT at its default in the child even when pytest itself runs in the background
    # (where a shell starts jobs with SIGINT ignored, and Python then never raises KeyboardInterrupt)
    proc = _run_cli(config, out, "--engine", str(wrapper),
                    preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not started.exists() and proc.poll() is None:
        time.sleep(0.02)
    assert started.exists(), "the calibration ended before its third engine launch"
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    err = proc.stderr.read()
    assert "Interrupted" in err and "Traceback" not in err
    assert not (out / "calibration.json").exists()
    hold.unlink()
    resumed = _run_cli(config, out, "--resume", "--engine", str(wrapper))
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    assert _results(out) == reference

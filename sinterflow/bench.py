"""Benchmarks of the figures the project promises (`make bench`): prints a table, asserts nothing."""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from shutil import rmtree, which

import numpy as np

from sinterflow.paths import CONFIGS_DIR


def _cpu_children() -> float:
    """CPU time [s] of the finished child processes so far (user + system)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(cmd: list[str], env: dict | None = None) -> tuple[float, str]:
    started = time.perf_counter()
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - started
    if result.returncode != 0:
        raise SystemExit(f"benchmark command failed: {' '.join(cmd)}\n{result.stderr}")
    return wall, result.stdout + result.stderr


def _timed_cpu(cmd: list[str], env: dict | None = None) -> tuple[float, float, str]:
    """(wall, CPU of the command and its children [s], output)."""
    before = _cpu_children()
    wall, out = _timed(cmd, env)
    return wall, _cpu_children() - before, out


def _sinterflow() -> str:
    """The `sinterflow` console script installed beside this interpreter (what a virtual environment's PATH
    runs), else the one on PATH.  A version manager's shim on PATH (pyenv's is a bash script that runs `pyenv
    exec`, 0.05-0.1 s here) would be timed with every command; bench_simulate times it as a row of its own."""
    beside = Path(sys.executable).with_name("sinterflow")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return which("sinterflow") or "sinterflow"


def _spread(values: list[float]) -> str:
    return f"{min(values):.3g}-{max(values):.3g}"


def bench_simulate(work: Path, repeats: int = 7) -> dict:
    """One 20 s PA12 pair through `sinterflow simulate` (PNG included, and --no-plot) against the plain engine
    launch of the same deck (the binary alone, no Python) and against the floor of the design (Python started with
    the packages the command line imports first): medians of interleaved repeats."""
    from sinterflow.engine.profile import find_engine

    engine = find_engine()
    config = str(CONFIGS_DIR / "pa12_virgin.yaml")
    # Python's bytecode cache on, as on a user's machine (PYTHONDONTWRITEBYTECODE=1 would compile sinterflow's
    # modules afresh in every process); one untimed run writes it
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    _timed([_sinterflow(), "simulate", config, "--output", str(work / "simulate-warm")], env)
    walls, cpus, bare, plain, floor, start = [], [], [], [], [], []
    # the floor of a pair run within the design: this interpreter started with the four packages a pair run
    # imports (click for the command line, PyYAML for the config, numpy, Jinja2 for the deck), nothing run
    imports = [sys.executable, "-c", "import numpy, yaml, click, jinja2"]
    command = _sinterflow()
    on_path = which("sinterflow")
    shim = on_path is not None and Path(on_path).resolve() != Path(command).resolve()
    via_path = []
    for k in range(repeats):
        floor.append(_timed(imports, env)[0])
        start.append(_timed([sys.executable, "-c", "pass"], env)[0])
        wall, cpu, _ = _timed_cpu([_sinterflow(), "simulate", config, "--output", str(work / f"simulate{k}")], env)
        walls.append(wall)
        cpus.append(cpu)
        wall, _ = _timed([_sinterflow(), "simulate", config, "--output", str(work / f"simulate-np{k}"), "--no-plot"],
                         env)
        bare.append(wall)
        if shim:                         # the same pair through the `sinterflow` PATH resolves to
            via_path.append(_timed([on_path, "simulate", config, "--output", str(work / f"simulate-path{k}")],
                                   env)[0])
        # the engine alone on the deck simulate wrote (its halting deck), as a shell would launch it
        wall, _ = _timed(["sh", "-c", f"cd {work / f'simulate{k}'} && {engine.path} -in in.pairs -log plain.log "
                                      "-echo none > /dev/null"])
        plain.append(wall)
    summary = json.loads((work / "simulate0" / "summary.json").read_text())
    return {"target": "<= 0.4 s (PNG), <= 0.25 s (--no-plot)", "wall_s": float(np.median(walls)),
            "spread": _spread(walls), "cpu_s": float(np.median(cpus)), "no_plot_wall_s": float(np.median(bare)),
            "no_plot_spread": _spread(bare), "plain_engine_s": float(np.median(plain)),
            "wall_vs_plain_engine": float(np.median(walls) / np.median(plain)),
            "no_plot_vs_plain_engine": float(np.median(bare) / np.median(plain)),
            "python_start_s": float(np.median(start)),
            "floor_python_numpy_yaml_click_jinja2_s": float(np.median(floor)),
            "floor_plus_plain_engine_s": float(np.median(floor) + np.median(plain)),
            "steps": summary["engine_steps"],
            "at_rest_from_s": (summary.get("unchanging") or {}).get("from_s"),
            "bytecode_cache": "on (PYTHONDONTWRITEBYTECODE unset for these runs)",
            "command": command,
            **({"path_command": on_path, "path_command_wall_s": float(np.median(via_path)),
                "path_command_spread": _spread(via_path)} if shim else {})}


def bench_halting(work: Path) -> dict:
    """The same 20 s PA12 pair with the engine stopping at rest and running every step: steps, engine times."""
    from sinterflow.config import load_config
    from sinterflow.simulate import simulate_many

    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    params = cfg.pair()
    rows = {}
    for halt in (True, False):
        times = []
        for k in range(5):
            curve = simulate_many([params], t_end=cfg.t_end, output_interval=cfg.output_interval, halt=halt,
                                  run_dir=work / f"halt-{halt}-{k}")[0]
            times.append(curve.info["launch_wall_time_s"])
        rows[halt] = (curve, float(np.median(times)))
    (stop, t_stop), (full, t_full) = rows[True], rows[False]
    return {"target": "same curve (<= 1e-12), fewer steps", "steps_halted": stop.steps, "steps_full": full.steps,
            "engine_s_halted": t_stop, "engine_s_full": t_full, "speed_up": t_full / t_stop,
            "max_diff_a_over_R": float(np.max(np.abs(stop.neck_ratio - full.neck_ratio)))}


def bench_timestep(work: Path) -> dict[str, dict]:
    """Δt convergence of every shipped pair config: max |Δ a/R| of the default steps (tc/50 for the first
    collision times, then tc/20) against both halved, with the steps they take; and, as before, of one step
    tc/50 against tc/100 and tc/20 against tc/40 (the evidence that tc/20 needs the finer start)."""
    from sinterflow.config import load_config
    from sinterflow.simulate import simulate_many

    rows = {}
    for path in sorted(CONFIGS_DIR.glob("*.yaml")):
        cfg = load_config(path, need_data=False)
        if cfg.packing is not None:
            continue
        base = cfg.pair()
        one = base.with_values(late_timestep_fraction=None)
        sets = [base, base.halved_steps(), one, one.halved_steps(), one.with_values(timestep_fraction=0.05),
                one.with_values(timestep_fraction=0.025)]
        curves = simulate_many(sets, t_end=cfg.t_end, output_interval=cfg.output_interval,
                               run_dir=work / f"dt-{path.stem}")

        def change(a, b, curves=curves):
            return float(np.max(np.abs(curves[a].neck_ratio - curves[b].neck_ratio)))

        rows[f"dt convergence {path.stem}"] = {
            "target": "<= 1e-4 (default steps vs both halved)",
            "tc_s": base.collision_time,
            "dt_s": curves[0].info["schedule"]["timestep_s"],
            "dt_late_s": curves[0].info["schedule"]["late_timestep_s"],
            "late_from_s": (None if curves[0].info["schedule"]["late_from_output"] is None
                            else curves[0].info["schedule"]["late_from_output"] * cfg.output_interval),
            "default_vs_halved": change(0, 1),
            "steps": curves[0].steps,
            "tc50_vs_tc100": change(2, 3),
            "steps_tc50": curves[2].steps,
            "default_vs_tc50": change(0, 2),
            "tc20_vs_tc40": change(4, 5)}
    rows["late step scan"] = _late_step_scan(work, {name.removeprefix("dt convergence "): row["steps"]
                                                    for name, row in rows.items()})
    return rows


LATE_SCAN = (17, 16, 14, 12)    # tc/n after the first collision times (the default is tc/20)


def _late_step_scan(work: Path, default_steps: dict[str, int]) -> dict:
    """Larger late steps than tc/20 over every shipped pair config, without the stiff bound: the largest change
    of a/R against both steps halved, the config where it falls, and the steps against the default's (measured
    above, default_steps by config stem; README "Speed": tc/12 is unstable for the pairs that merge fully, whose
    contact unloads on k2max)."""
    from sinterflow.config import load_config
    from sinterflow.simulate import simulate_many

    configs = [load_config(path, need_data=False) for path in sorted(CONFIGS_DIR.glob("*.yaml"))]
    configs = [cfg for cfg in configs if cfg.packing is None]
    row = {"target": "(evidence for tc/20) max |Δ a/R| vs halved, worst config, steps / default's"}
    for n in LATE_SCAN:
        worst, where, steps = 0.0, "", 0
        for cfg in configs:
            # the stiff bound (tc2/5 = tc/19.3 here) lifted: the scan measures the steps it keeps out
            larger = cfg.pair().with_values(late_timestep_fraction=1.0 / n, stiff_timestep_fraction=1.0)
            curves = simulate_many([larger, larger.halved_steps()], t_end=cfg.t_end,
                                   output_interval=cfg.output_interval, run_dir=work / f"late-{n}-{cfg.path.stem}")
            change = float(np.max(np.abs(curves[0].neck_ratio - curves[1].neck_ratio)))
            if change > worst:
                worst, where = change, cfg.path.stem
            steps += curves[0].steps
        total = sum(default_steps[cfg.path.stem] for cfg in configs)
        row[f"tc/{n}"] = f"{worst:.2g} ({where}), steps {steps / total:.3f}"
    return row


def bench_deck_overhead(work: Path, repeats: int = 5) -> dict:
    """A 25-pair calibration launch of the PS R = 30 µm reference formulation (outputs 592 steps apart, the
    deck with the most outputs per step): the engine's time against the loop time of its log.  The rest is the
    engine's start-up, set-up and the deck's commands between the outputs' runs, which the engine's own rest
    test (fix sinter/rest) keeps to one `run` and one `if` per output (README: the equal-style variables it
    replaced were a fifth of such a launch's instructions)."""
    import re

    from sinterflow.config import load_config
    from sinterflow.simulate import simulate_many

    cfg = load_config(CONFIGS_DIR / "ps_r30.yaml", need_data=False)
    base = cfg.pair(formulation="reference")
    pairs = [base.with_values(fluidity=base.fluidity * 10.0 ** (0.02 * (k - 12)),
                              separation_distance=base.separation_distance * 10.0 ** (0.05 * (k % 5 - 2)))
             for k in range(25)]
    walls, loops, outputs = [], [], 0
    for k in range(repeats):
        run_dir = work / f"deck-overhead-{k}"
        curve = simulate_many(pairs, t_end=cfg.t_end, output_interval=cfg.output_interval, run_dir=run_dir)[0]
        walls.append(curve.info["launch_wall_time_s"])
        log = next(run_dir.rglob("log.liggghts")).read_text()
        times = [float(x) for x in re.findall(r"^Loop time of (\S+)", log, flags=re.M)]
        loops.append(sum(times))
        outputs = len(times)
    wall, loop = float(np.median(walls)), float(np.median(loops))
    return {"target": "(lever)", "pairs": len(pairs), "runs_in_deck": outputs, "engine_wall_s": wall,
            "loop_s": loop, "outside_loop_fraction": (wall - loop) / wall}


def bench_batch(work: Path) -> dict:
    """50 parameter sets of the batch API through `sinterflow batch`."""
    rng = np.random.default_rng(0)
    table = work / "table.csv"
    rows = ["fluidity,separation_distance"] + [f"{10 ** rng.uniform(-5.5, -4):.6g},{10 ** rng.uniform(-7, -5.5):.6g}"
                                              for _ in range(50)]
    table.write_text("\n".join(rows) + "\n")
    wall, _ = _timed([_sinterflow(), "batch", str(CONFIGS_DIR / "pa12_virgin.yaml"), str(table), "--output",
                      str(work / "batch")])
    launches = json.loads((work / "batch" / "batch.json").read_text())["engine_launches"]
    return {"target": "<= 10 s", "wall_s": wall, "launches": launches, "per_pair_s": wall / 50}


def bench_build(work: Path, cold: bool = True) -> dict:
    """The engine build: a cold build in an empty cache (from the downloaded source), and a cached call."""
    import os

    from sinterflow.paths import sinterflow_home

    wall_cached, _ = _timed([_sinterflow(), "engine", "build"])
    row = {"target": "cold <= 900 s, cached <= 5 s", "cached_s": wall_cached}
    sources = sorted((sinterflow_home() / "sources").glob("liggghts_*.orig.tar.*"))
    if cold and sources:
        env = {**os.environ, "SINTERFLOW_HOME": str(work / "cold-home")}
        started = time.perf_counter()
        result = subprocess.run([_sinterflow(), "engine", "build", "--source", str(sources[-1])], env=env,
                                capture_output=True, text=True)
        if result.returncode != 0:
            raise SystemExit(f"cold build failed:\n{result.stderr[-2000:]}")
        row["cold_s"] = time.perf_counter() - started
    return row


def _result_row(result: dict, wall: float, cpu: float) -> dict:
    fluidity = result["parameters"]["fluidity"]
    return {"wall_s": wall, "cpu_s": cpu, "iterations": result["iterations"],
            "engine_runs": result["engine_runs_this_session"], "stopped_by": result["stopped_by"]["criterion"],
            "rmse": next(iter(result["rmse"].values())), "fluidity_mean": fluidity["mean"],
            "fluidity_std": fluidity["std"],
            "separation_distance_mean": result["parameters"]["separation_distance"]["mean"],
            "separation_distance_std": result["parameters"]["separation_distance"]["std"],
            **{f"{n}_log10_{m}": result["parameters"][n][f"log10_{m}"]
               for n in ("separation_distance", "fluidity") for m in ("mean", "std")}}


def _against_posterior(gl: dict, now: dict) -> dict:
    """GrainLearning's result beside sinterflow's converged posterior, in that posterior's log10 coordinates (those
    both sample in): each mean's distance in posterior stds, each std over the posterior's, and the effective size of
    the last iteration's weights, on which GrainLearning's result rests."""
    out = {}
    for j, (name, short) in enumerate((("separation_distance", "dc"), ("fluidity", "c1"))):
        std = now[f"{name}_log10_std"]
        out[f"log10_{short}_shift_in_posterior_std"] = abs(gl["log10_mean"][j] - now[f"{name}_log10_mean"]) / std
        out[f"log10_{short}_std_over_posterior"] = gl["log10_std"][j] / std
    out["ess_of_its_weights"] = gl["ess"]
    return out


def _calibrate_command(out: Path, jobs: int = 2) -> dict:
    """`sinterflow calibrate configs/pa12_virgin.yaml --jobs 2` as a user types it (its own process, Python's
    bytecode cache on): wall and CPU of the command with its engines, and its result."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    wall, cpu, _ = _timed_cpu([_sinterflow(), "calibrate", str(CONFIGS_DIR / "pa12_virgin.yaml"), "--jobs", str(jobs),
                               "--output", str(out), "--quiet"], env)
    return _result_row(json.loads((out / "calibration.json").read_text()), wall, cpu)


def _calibrate(out: Path, *, before: bool, jobs: int = 2) -> dict:
    """The shipped PA12 virgin calibration (consistent) on `jobs` processes: wall, CPU, runs, result.

    before=True reproduces how it ran before the speed work: every run to the config's t_end (20 s) with no
    halting, at Δt = tc/50 throughout, and each iteration's two figures drawn."""
    import dataclasses

    from sinterflow.calibration.loop import Calibration, Progress
    from sinterflow.config import load_config
    from sinterflow.executors import LocalExecutor

    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    if before:   # one step throughout (a late fraction no larger than the first)
        cfg = dataclasses.replace(cfg, system={**cfg.system, "late_timestep_fraction": cfg.system["timestep_fraction"]})
    pool = LocalExecutor(jobs)
    own, children = resource.getrusage(resource.RUSAGE_SELF), _cpu_children()
    started = time.perf_counter()
    try:
        options = {"halt": False, "t_end": cfg.t_end, "iteration_plots": True} if before else {}
        result = Calibration(cfg, out, executor=pool, progress=Progress(enabled=False), **options).run()
    finally:
        pool.close()
    wall = time.perf_counter() - started
    now = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (now.ru_utime + now.ru_stime - own.ru_utime - own.ru_stime) + (_cpu_children() - children)
    return _result_row(result, wall, cpu)


def bench_calibration(work: Path, *, grainlearning: bool = True) -> dict[str, dict]:
    """The converged PA12 virgin calibration now and as before, and GrainLearning 2.0.5 on a bare C loop of the
    same law at Δt = tc/50 (Exp91D), on the same machine in the same run."""
    from sinterflow import anchors
    from sinterflow.config import load_config
    from sinterflow.physics.parameters import time_grid

    now = _calibrate_command(work / "calibration-now")
    before = _calibrate(work / "calibration-before", before=True)
    rows = {"calibrate PA12 virgin (Exp91D)": {
        "target": "<= 15 s wall on 2 cores, converged", **now,
        "vs_before_wall": now["wall_s"] / before["wall_s"], "vs_before_cpu": now["cpu_s"] / before["cpu_s"],
        # the same posterior within its stated uncertainty: |mean now - mean before| in units of the larger std
        "posterior_shift_in_std": max(
            abs(now[f"{n}_mean"] - before[f"{n}_mean"]) / max(now[f"{n}_std"], before[f"{n}_std"])
            for n in ("fluidity", "separation_distance"))},
        "  the same, as before": {"target": "(anchor)", **before}}
    if not grainlearning:
        return rows
    cfg = load_config(CONFIGS_DIR / "pa12_virgin.yaml")
    params = cfg.pair()
    data = cfg.calibration.data[0]
    t, y = np.asarray(data.time_s), np.asarray(data.neck_ratio)
    t_end = float(t[-1])
    if not anchors.have_compiler():
        rows["  GrainLearning 2.0.5 + C loop"] = {"target": "(anchor)", "skipped": "no gcc on PATH"}
        return rows
    binary = anchors.build_pair_law(work)
    arguments = anchors.pair_law_arguments(params, t_end, cfg.output_interval)
    _, _, outputs = time_grid(params, t_end, cfg.output_interval)
    # the C loop is the law the engine runs: the same curve (to rounding) at the shipped parameters
    from sinterflow.simulate import simulate_many

    engine_curve = simulate_many([params.with_values(late_timestep_fraction=None)], t_end=t_end,
                                 output_interval=cfg.output_interval, halt=False,
                                 run_dir=work / "c-check")[0]
    loop_curve = anchors.run_pair_law(binary, arguments, [(params.separation_distance, params.fluidity)])[0]
    started = time.perf_counter()
    anchors.run_pair_law(binary, arguments, [(params.separation_distance, params.fluidity)] * 20)
    per_run = (time.perf_counter() - started) / 20
    python, message = anchors.grainlearning_python(work)
    difference = float(np.max(np.abs(loop_curve - engine_curve.neck_ratio)))
    row = {"target": "(anchor)", "c_loop_vs_engine_max_diff": difference, "c_loop_s_per_run": per_run}
    if python is None:
        row["skipped"] = message
    else:
        boxes = {b.name: (b.param_min, b.param_max) for b in cfg.calibration.parameters("consistent")}
        keep = t > 0
        gl = anchors.run_grainlearning(python, binary, arguments, t[keep], y[keep], boxes, outputs=outputs,
                                       output_interval=cfg.output_interval, work=work)
        row.update({"wall_s": gl["wall_s"], "iterations": gl["iterations"], "engine_runs": gl["engine_runs"],
                    "stopped_by": "sigma_tol" if gl["sigma"] < 1e-3 else "num_iter", "fluidity_mean": gl["mean"][1],
                    "separation_distance_mean": gl["mean"][0], **_against_posterior(gl, now)})
        rows["calibrate PA12 virgin (Exp91D)"]["vs_grainlearning_wall"] = now["wall_s"] / gl["wall_s"]
        rows["  GrainLearning 2.0.5 + C loop"] = row
        # GrainLearning stops at its σ tolerance, before sinterflow's convergence test (ESS >= 1/tol^2 and a
        # stable mean and std) would pass, and run on past that stop its weights turn NaN (measured: num_iter 14
        # with sigma_tol 0 fails in scikit-learn's mixture fit on NaN weights).  Like for like, then: the same
        # number of runs as sinterflow's converged calibration, as more samples per iteration under its own stop.
        # Each GrainLearning row also gives its result beside sinterflow's converged posterior (_against_posterior):
        # its weights are those of its last iteration's samples at its search σ (a likelihood of relative errors
        # whose width is tuned to the ESS target), not a posterior of the data's noise, so its stop is no
        # calibration to the same answer however many runs it is given (measured by hand: 250-1,000 runs)
        per_iteration = math.ceil(now["engine_runs"] / max(1, gl["iterations"]))
        try:
            same = anchors.run_grainlearning(python, binary, arguments, t[keep], y[keep], boxes, outputs=outputs,
                                             output_interval=cfg.output_interval, work=work,
                                             num_samples=per_iteration)
            rows["  GrainLearning, the same runs"] = {
                "target": "(anchor)", "wall_s": same["wall_s"], "num_samples": per_iteration,
                "iterations": same["iterations"], "engine_runs": same["engine_runs"],
                "fluidity_mean": same["mean"][1], "separation_distance_mean": same["mean"][0],
                **_against_posterior(same, now)}
            rows["calibrate PA12 virgin (Exp91D)"]["vs_grainlearning_same_runs_wall"] = (
                now["wall_s"] / same["wall_s"])
        except RuntimeError as exc:
            rows["  GrainLearning, the same runs"] = {"target": "(anchor)", "failed": str(exc)[-200:]}
    rows["  GrainLearning 2.0.5 + C loop"] = row
    return rows


_EVOLUTION_FIGURE = """
import glob, io, json, sys, time, warnings
import matplotlib.scale
from sinterflow import plots
if sys.argv[2] == "mathtext":    # matplotlib's own log scale, as before sinterflow/ticklabels.py
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        matplotlib.scale.register_scale(matplotlib.scale.LogScale)
summaries = [json.load(open(f)) for f in sorted(glob.glob(sys.argv[1] + "/iter_*/posterior.json"))]
started = time.process_time()
fig = plots.evolution_figure(summaries, ["separation_distance", "fluidity"], [True, True], title="bench")
fig.savefig(io.BytesIO(), format="png")
print(time.process_time() - started)
"""


# A launch from a process the size of a calibration's (numpy, matplotlib and scikit-learn imported): Popen's time
# with the death signal armed by setpriv and the shell (vfork) against a preexec_fn (a fork of the interpreter).
_LAUNCH_WATCH = """
import json, os, statistics, subprocess, sys, time
import numpy, matplotlib.pyplot, sklearn.mixture  # noqa: F401
from sinterflow.engine import run
def popen_s(watch):
    run._watch_tools = False if watch else None
    out = []
    for _ in range(21):
        command, preexec = run._die_with_parent(["true"], os.getpid())
        started = time.perf_counter()
        proc = subprocess.Popen(command, preexec_fn=preexec, start_new_session=True, stdin=subprocess.DEVNULL)
        out.append(time.perf_counter() - started)
        proc.wait()
    return statistics.median(out)
resident = int(open("/proc/self/status").read().split("VmRSS:")[1].split()[0]) / 1024
print(json.dumps({"resident_MB": resident, "watch": popen_s(True), "preexec": popen_s(False)}))
"""


def bench_launch_watch() -> dict:
    """The engine launch's Popen with setpriv's death signal against the preexec_fn it replaced (README: Speed)."""
    out = subprocess.run([sys.executable, "-c", _LAUNCH_WATCH], capture_output=True, text=True)
    if out.returncode != 0:
        return {"target": "(lever)", "skipped": out.stderr.strip().splitlines()[-1:] or "failed"}
    measured = json.loads(out.stdout)
    return {"target": "(lever)", "process_resident_MB": measured["resident_MB"],
            "popen_setpriv_s": measured["watch"], "popen_preexec_fn_s": measured["preexec"],
            "ratio": measured["watch"] / measured["preexec"]}


def bench_process_levers(work: Path, calibration: Path | None, repeats: int = 7) -> dict[str, dict]:
    """Four levers of the processes around the engine, each beside the way it ran before, in the same run:
    the exit's cyclic collections (gc.freeze), the log-axis labels of the calibration's evolution figure (plain
    text against mathtext, each in a fresh process as the forked drawing children are), the pair's PNG writer
    (against Pillow's encoder on the same image), and `predict` on two worker processes (against one)."""
    import io

    from PIL import Image

    from sinterflow.quickplot import _png_bytes

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    config = str(CONFIGS_DIR / "pa12_virgin.yaml")
    command = ["simulate", config, "--no-plot", "--output", str(work / "levers-simulate")]
    frozen = [sys.executable, "-c", "import sinterflow.cli as c; c.main()", *command]
    collected = [sys.executable, "-c", "import atexit, gc, sinterflow.cli as c; atexit.unregister(gc.freeze); "
                 "c.main()", *command]
    _timed(frozen, env)
    walls: dict[str, list[float]] = {"frozen": [], "collected": []}
    for _ in range(repeats):
        walls["frozen"].append(_timed(frozen, env)[0])
        walls["collected"].append(_timed(collected, env)[0])
    rows = {"exit without final collections": {
        "target": "(lever)", "no_plot_pair_wall_s": float(np.median(walls["frozen"])),
        "with_final_collections_s": float(np.median(walls["collected"])),
        "saved_s": float(np.median(walls["collected"]) - np.median(walls["frozen"]))}}
    if calibration is not None and (calibration / "iter_000" / "posterior.json").is_file():
        cpu: dict[str, list[float]] = {"plain": [], "mathtext": []}
        for _ in range(max(3, repeats // 2)):
            for kind in cpu:
                out = subprocess.run([sys.executable, "-c", _EVOLUTION_FIGURE, str(calibration), kind],
                                     capture_output=True, text=True, env=env, check=True).stdout
                cpu[kind].append(float(out.split()[-1]))
        rows["evolution.png, plain log labels"] = {
            "target": "(lever)", "cpu_s": float(np.median(cpu["plain"])),
            "mathtext_labels_cpu_s": float(np.median(cpu["mathtext"])),
            "ratio": float(np.median(cpu["plain"]) / np.median(cpu["mathtext"]))}
        rows["predict 6 curves, --jobs 2"] = _bench_predict(work, calibration, env)
    else:
        rows["evolution.png, plain log labels"] = {"target": "(lever)", "skipped": "no calibration in this run"}
        rows["predict 6 curves, --jobs 2"] = {"target": "(lever)", "skipped": "no calibration in this run"}
    _timed([_sinterflow(), "simulate", config, "--output", str(work / "levers-png")], env)   # the pair's PNG, once
    image = Image.open(work / "levers-png" / "curve.png").convert("RGB")
    own, pillow = [], []
    for _ in range(repeats):
        started = time.process_time()
        _png_bytes(image)
        own.append(time.process_time() - started)
        started = time.process_time()
        image.save(io.BytesIO(), format="PNG", compress_level=1)
        pillow.append(time.process_time() - started)
    rows["pair PNG writer"] = {"target": "(lever)", "cpu_s": float(np.median(own)),
                               "pillow_encoder_cpu_s": float(np.median(pillow)),
                               "ratio": float(np.median(own) / np.median(pillow))}
    return rows


def _bench_predict(work: Path, calibration: Path, env: dict, repeats: int = 2) -> dict:
    """`sinterflow predict` of the six other PA12 virgin curves from the calibration of this run: one launch per
    curve on two worker processes against one process (the same files: tests/test_calibration.py)."""
    from sinterflow.paths import DATA_DIR

    data = sorted(str(f) for f in (DATA_DIR / "neck_growth" / "raw").glob("PA12_virgin_*.csv")
                  if "exp91D" not in f.name)
    walls: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    for k in range(repeats):
        for jobs in (1, 2):
            wall, cpu, _ = _timed_cpu([_sinterflow(), "predict", str(calibration), *data, "--output",
                                       str(work / f"predict-{jobs}-{k}"), "--jobs", str(jobs)], env)
            walls[jobs].append(wall)
            cpus[jobs].append(cpu)
    return {"target": "(lever)", "curves": len(data), "wall_s": float(np.median(walls[2])),
            "cpu_s": float(np.median(cpus[2])), "one_process_wall_s": float(np.median(walls[1])),
            "one_process_cpu_s": float(np.median(cpus[1])),
            "ratio": float(np.median(walls[2]) / np.median(walls[1]))}


def bench_paper(work: Path) -> dict:
    """`make -j2 paper` from scratch into a fresh directory: wall and CPU time, and every target's own time."""
    from sinterflow.paths import PROJECT_DIR

    if not (PROJECT_DIR / "Makefile").is_file():
        return {"target": "<= 90 s", "skipped": "no Makefile (not a source checkout)"}
    paper = work / "paper"
    # the recipes' `sinterflow` is the console script beside this interpreter, as in an activated virtual
    # environment (not a version manager's shim); Python's bytecode cache on, as on a user's machine
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if Path(_sinterflow()).is_absolute():         # never "." on PATH when no console script was found
        env["PATH"] = os.pathsep.join([str(Path(_sinterflow()).parent), env.get("PATH", "")])
    wall, cpu, _ = _timed_cpu(["make", "-C", str(PROJECT_DIR), "-j2", "paper", f"PAPER={paper}",
                               f"PYTHON={sys.executable}"], env)
    rows = [ln.split(",") for ln in (paper / "timings.csv").read_text().splitlines()[1:] if ln and ln[0] != "#"]
    slowest = max(rows, key=lambda r: float(r[-1])) if rows else None
    return {"target": "<= 90 s (make -j2 paper from scratch)", "wall_s": wall, "cpu_s": cpu, "targets": len(rows),
            "slowest": f"{Path(slowest[0]).parent.name} {float(slowest[-1]):.3g} s" if slowest else None}


# Many-particle throughput: simple-cubic blocks of PA12 spheres (consistent formulation, Δt = tc/50 of the pair)
# with the sintering model and with LIGGGHTS' stock Hertz model on the same particles, Δt and neighbour
# settings, on the MPI engine with 1 and 2 ranks.  The sintering blocks first run 0.05 s untimed, so that the
# timed steps see the visco-elastic regime (where a sintering run spends its time), not only the cheap
# adhesive start.  Timings: LIGGGHTS' own loop and pair times of the timed run (output excluded), and the
# CPU time of the engine's processes (wall time on a shared machine also measures the other users).
BLOCK_SIZES = ((10, 3000), (20, 600))   # (particles per edge, timed steps); steps divisible by 20
BLOCK_WARMUP_S = 0.05
BLOCK_REPEATS = 3


def _loop_times(log_text: str) -> tuple[float, float]:
    """(loop time without output, pair time) [s] of the last run in LIGGGHTS' log."""
    import re

    loop = re.findall(r"^Loop time of ([0-9.eE+-]+) on", log_text, re.M)
    pair = re.findall(r"^Pair\s+time \(%\) = ([0-9.eE+-]+)", log_text, re.M)
    output = re.findall(r"^Outpt\s+time \(%\) = ([0-9.eE+-]+)", log_text, re.M)
    if not loop or not pair or not output:
        raise SystemExit("the engine log has no timing breakdown (Loop, Pair, Outpt time)")
    return float(loop[-1]) - float(output[-1]), float(pair[-1])


def block_throughput(engine, work: Path, n: int, steps: int, *, model: str, ranks: int) -> dict:
    """One timed block run: particle-steps/s of the engine loop (output excluded), pair time per contact-step."""
    from sinterflow import block as blocks
    from sinterflow.config import load_config
    from sinterflow.physics.parameters import time_grid

    params = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair(formulation="consistent")
    block = blocks.Block(n, params)
    dt = time_grid(params, 1.0, 0.05)[0]
    # hertz: soft enough that the non-adhesive block stays closed for 20 times the run's duration
    modulus = blocks.hertz_modulus_for_slow_release(block, 20 * steps * dt) if model == "hertz" else None
    outputs = 20  # contacts counted at every output (output time is not part of the timing)
    per_output = steps // outputs
    warmup = per_output * round(BLOCK_WARMUP_S / dt / per_output) if model == "sintering" else 0
    deck = blocks.render(block, model=model, dt=dt, steps_per_output=per_output, outputs=outputs,
                         processors=f"{ranks} 1 1", hertz_youngs_modulus=modulus, atom_dump=False,
                         warmup_steps=warmup, liggghts_version=engine.liggghts_version)
    run_dir = work / f"block{n}-{model}-np{ranks}-{time.perf_counter_ns()}"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    blocks.run_block(engine, run_dir, block, deck, ranks=ranks)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    loop, pair = _loop_times((run_dir / "log.liggghts").read_text())
    columns = blocks.SINTERING_COLUMNS if model == "sintering" else ("overlap",)
    dump_steps, contacts = blocks.read_contacts(run_dir / blocks.DUMP_NAME, columns)
    timed = dump_steps >= warmup
    dump_steps = dump_steps[timed]
    counts = np.sum([np.isfinite(c["overlap"][timed]) for c in contacts.values()], axis=0)
    regimes = np.array([c["regime"][timed][-1] for c in contacts.values()]) if model == "sintering" else None
    if len(dump_steps) != outputs + 1 or (model == "hertz" and counts[0] != 3 * n * n * (n - 1)):
        raise SystemExit(f"{model} block {n}^3: {counts[:1]} contacts in {len(dump_steps)} timed outputs")
    # contact-steps by the trapezoid rule over the outputs (a sintering block loses some contacts early on)
    contact_steps = float(np.sum(0.5 * (counts[1:] + counts[:-1]) * np.diff(dump_steps)))
    rmtree(run_dir, ignore_errors=True)
    return {"loop_s": loop, "pair_s": pair, "cpu_s": cpu, "particle_steps_per_s": n**3 * steps / loop,
            "contacts_start": int(counts[0]), "contacts_end": int(counts[-1]),
            "regime2_fraction": float(np.mean(regimes[np.isfinite(regimes)] >= 2)) if regimes is not None else None,
            "pair_s_per_contact_step": pair / contact_steps}


def bench_blocks(work: Path, repeats: int = BLOCK_REPEATS) -> dict[str, dict]:
    """Sintering vs stock hertz, 1 000 and 8 000 particles, 1 and 2 MPI ranks; median and spread of repeats."""
    from sinterflow.engine.profile import find_engine

    engine = find_engine(mpi=True)
    rows: dict[str, dict] = {}
    samples: dict[tuple, list[dict]] = {}
    for _ in range(repeats):  # interleaved, so that a change of the machine's load hits every case alike
        for n, steps in BLOCK_SIZES:
            for model in ("sintering", "hertz"):
                for ranks in (1, 2):
                    samples.setdefault((n, model, ranks), []).append(
                        block_throughput(engine, work, n, steps, model=model, ranks=ranks))

    def median(key, field):
        return float(np.median([s[field] for s in samples[key]]))

    def spread(key, field):
        values = [s[field] for s in samples[key]]
        return f"{min(values):.3g}-{max(values):.3g}"

    for n, _ in BLOCK_SIZES:
        for ranks in (1, 2):
            sinter, hertz = (n, "sintering", ranks), (n, "hertz", ranks)
            cost = [s["pair_s_per_contact_step"] / h["pair_s_per_contact_step"]
                    for s, h in zip(samples[sinter], samples[hertz])]
            loop = [h["loop_s"] / s["loop_s"] for s, h in zip(samples[sinter], samples[hertz])]
            rows[f"block {n**3} particles, {ranks} rank(s)"] = {
                "target": "pair cost/contact <= 1.5x hertz",
                "sintering_psteps_per_s": median(sinter, "particle_steps_per_s"),
                "spread": spread(sinter, "particle_steps_per_s"),
                "hertz_psteps_per_s": median(hertz, "particle_steps_per_s"),
                "hertz_spread": spread(hertz, "particle_steps_per_s"),
                "pair_cost_vs_hertz": float(np.median(cost)), "cost_spread": f"{min(cost):.3g}-{max(cost):.3g}",
                "throughput_hertz_over_sintering": float(np.median(loop)),
                "contacts_start_end": f"{samples[sinter][0]['contacts_start']}/{samples[sinter][0]['contacts_end']}",
                "in_regime_2_or_3": samples[sinter][0]["regime2_fraction"],
            }
    for model in ("sintering", "hertz"):
        n = BLOCK_SIZES[-1][0]
        one, two = samples[(n, model, 1)], samples[(n, model, 2)]
        efficiency = [a["loop_s"] / (2.0 * b["loop_s"]) for a, b in zip(one, two)]
        # CPU-time efficiency: the work two ranks do for the same steps (ghosts, communication) against one
        # rank's; the wall-clock efficiency reaches it on two otherwise idle cores
        cpu_efficiency = [a["cpu_s"] / b["cpu_s"] for a, b in zip(one, two)]
        # pair-time efficiency: LIGGGHTS' pair time (mean over ranks) on 1 rank against 2 x that on 2 ranks,
        # the force computation's own scaling without the waiting that other jobs on the machine cause
        pair_efficiency = [a["pair_s"] / (2.0 * b["pair_s"]) for a, b in zip(one, two)]
        rows[f"2-rank efficiency, {n**3} {model}"] = {
            "target": ">= 0.80" if model == "sintering" else "(reference)",
            "wall_efficiency": float(np.median(efficiency)),
            "spread": f"{min(efficiency):.3g}-{max(efficiency):.3g}",
            "cpu_time_efficiency": float(np.median(cpu_efficiency)),
            "cpu_spread": f"{min(cpu_efficiency):.3g}-{max(cpu_efficiency):.3g}",
            "pair_time_efficiency": float(np.median(pair_efficiency)),
            "pair_spread": f"{min(pair_efficiency):.3g}-{max(pair_efficiency):.3g}", "repeats": len(efficiency),
            "load_average_1min": os.getloadavg()[0]}
    return rows


def main(argv: list[str] | None = None) -> int:
    """`python -m sinterflow.bench [--no-cold] [--no-blocks] [--no-calibration] [--no-grainlearning] [--no-paper]
    [--blocks-only] [--bed-only] [--no-bed] [--bed-time SECONDS] [--bed-realisations K] [--json FILE]`: every
    table of the README's speed figures, measured in one run."""
    argv = sys.argv[1:] if argv is None else argv
    flags = {"--no-cold", "--no-blocks", "--no-calibration", "--no-grainlearning", "--no-paper", "--blocks-only",
             "--bed-only", "--no-bed"}
    valued = {"--bed-time", "--bed-realisations", "--json"}
    usage = main.__doc__.split(":")[0].strip("`")
    if "-h" in argv or "--help" in argv:
        print(f"usage: {usage}")
        return 0
    k = 0
    while k < len(argv):                 # an unknown option or a missing value: say so before any measurement
        if argv[k] in valued and k + 1 < len(argv):
            value = argv[k + 1]
            number = {"--bed-time": float, "--bed-realisations": int}.get(argv[k])
            try:
                good = number is None or (number(value) > 0 and math.isfinite(number(value)))
            except ValueError:
                good = False
            if not good:
                print(f"sinterflow.bench: {argv[k]} needs a positive {'whole ' if number is int else ''}number, "
                      f"got {value!r}. usage: {usage}", file=sys.stderr)
                return 2
            k += 2
            continue
        if argv[k] not in flags:
            print(f"sinterflow.bench: unknown option or missing value at {argv[k]!r}. usage: {usage}",
                  file=sys.stderr)
            return 2
        k += 1
    json_path = Path(argv[argv.index("--json") + 1]) if "--json" in argv else Path("results") / "bench.json"
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="sinterflow-bench-") as tmp:
        work = Path(tmp)
        only_blocks = "--blocks-only" in argv
        only_bed = "--bed-only" in argv          # the powder-bed rows alone (sinterflow/bed/bench.py)
        results: dict[str, dict] = {}
        if not only_blocks and not only_bed:
            results["engine build"] = bench_build(work, cold="--no-cold" not in argv)
            results["simulate 20 s PA12 pair"] = bench_simulate(work)
            results["halting at rest, 20 s PA12 pair"] = bench_halting(work)
            results["engine outside its loop, 25 pairs"] = bench_deck_overhead(work)
            results["batch of 50 parameter sets"] = bench_batch(work)
            results.update(bench_timestep(work))
        if "--no-blocks" not in argv and not only_bed:
            results.update(bench_blocks(work))
        if "--no-calibration" not in argv and not only_blocks and not only_bed:
            results.update(bench_calibration(work, grainlearning="--no-grainlearning" not in argv))
        if not only_blocks and not only_bed:
            calibrated = work / "calibration-now"
            results.update(bench_process_levers(work, calibrated if calibrated.is_dir() else None))
            results["engine launch, setpriv watch"] = bench_launch_watch()
        if "--no-paper" not in argv and not only_blocks and not only_bed:
            results["make -j2 paper"] = bench_paper(work)
        if "--no-bed" not in argv and not only_blocks:
            from sinterflow.bed.bench import bench_bed

            options = {}
            if "--bed-time" in argv:
                options["sintering_time"] = float(argv[argv.index("--bed-time") + 1])
            if "--bed-realisations" in argv:
                options["realisations"] = int(argv[argv.index("--bed-realisations") + 1])
            results.update(bench_bed(work, **options))
    machine = {"cores": os.cpu_count(), "load_average_1min_before": load_before[0],
               "load_average_1min_after": os.getloadavg()[0]}
    print(f"machine: {machine['cores']} cores, 1-min load average {machine['load_average_1min_before']:.2f} before, "
          f"{machine['load_average_1min_after']:.2f} after (wall times on a shared machine are noisy; CPU times "
          "and steps are not)")
    print(f"{'benchmark':34s} {'target':28s} measured")
    print("-" * 100)
    for name, row in results.items():
        shown = dict(row)
        target = shown.pop("target")
        measured = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items())
        print(f"{name:34s} {target:28s} {measured}")
    json_path.parent.mkdir(parents=True, exist_ok=True)
    from sinterflow.fileio import write_json

    write_json(json_path, {"units": "seconds (wall_s, cpu_s, *_s), a/R differences dimensionless",
                           "machine": machine, "results": results})
    print(f"results: {json_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmarks of the figures the project promises (`make bench`): prints a table, asserts nothing."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from shutil import rmtree

import numpy as np

from sinterflow.paths import CONFIGS_DIR

# An independent plain-C loop of the law at dt = tc/50 runs a 20 s PA12 pair in about 0.22 s on the
# project's 2-core reference machine (the figure the engine is compared with).
PLAIN_C_SECONDS = 0.22


def _timed(cmd: list[str]) -> tuple[float, str]:
    started = time.perf_counter()
    result = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if result.returncode != 0:
        raise SystemExit(f"benchmark command failed: {' '.join(cmd)}\n{result.stderr}")
    return wall, result.stdout + result.stderr


def bench_simulate(work: Path, repeats: int = 5) -> dict:
    """One 20 s PA12 pair through `sinterflow simulate`, engine start included (best of N)."""
    walls = []
    for k in range(repeats):
        wall, _ = _timed(["sinterflow", "simulate", str(CONFIGS_DIR / "pa12_virgin.yaml"), "--output",
                          str(work / f"simulate{k}")])
        walls.append(wall)
    summary = json.loads((work / "simulate0" / "summary.json").read_text())
    return {"target": "<= 1.0 s", "wall_s": min(walls), "engine_s": summary["engine_wall_time_s"],
            "steps": summary["engine_steps"], "wall_vs_plain_c": min(walls) / PLAIN_C_SECONDS,
            "engine_vs_plain_c": summary["engine_wall_time_s"] / PLAIN_C_SECONDS}


def bench_batch(work: Path) -> dict:
    """50 parameter sets of the batch API through `sinterflow batch`."""
    rng = np.random.default_rng(0)
    table = work / "table.csv"
    rows = ["fluidity,separation_distance"] + [f"{10 ** rng.uniform(-5.5, -4):.6g},{10 ** rng.uniform(-7, -5.5):.6g}"
                                              for _ in range(50)]
    table.write_text("\n".join(rows) + "\n")
    wall, _ = _timed(["sinterflow", "batch", str(CONFIGS_DIR / "pa12_virgin.yaml"), str(table), "--output",
                      str(work / "batch")])
    launches = json.loads((work / "batch" / "batch.json").read_text())["engine_launches"]
    return {"target": "<= 10 s", "wall_s": wall, "launches": launches, "per_pair_s": wall / 50}


def bench_build(work: Path, cold: bool = True) -> dict:
    """The engine build: a cold build in an empty cache (from the downloaded source), and a cached call."""
    import os

    from sinterflow.paths import sinterflow_home

    wall_cached, _ = _timed(["sinterflow", "engine", "build"])
    row = {"target": "cold <= 900 s, cached <= 5 s", "cached_s": wall_cached}
    sources = sorted((sinterflow_home() / "sources").glob("liggghts_*.orig.tar.*"))
    if cold and sources:
        env = {**os.environ, "SINTERFLOW_HOME": str(work / "cold-home")}
        started = time.perf_counter()
        result = subprocess.run(["sinterflow", "engine", "build", "--source", str(sources[-1])], env=env,
                                capture_output=True, text=True)
        if result.returncode != 0:
            raise SystemExit(f"cold build failed:\n{result.stderr[-2000:]}")
        row["cold_s"] = time.perf_counter() - started
    return row


def bench_calibration(work: Path) -> dict:
    """A full PA12 virgin calibration (50 samples per iteration, until convergence) on all cores."""
    out = work / "calibration"
    wall, _ = _timed(["sinterflow", "calibrate", str(CONFIGS_DIR / "pa12_virgin.yaml"), "--output", str(out),
                      "--quiet"])
    result = json.loads((out / "calibration.json").read_text())
    runs = result["engine_runs_this_session"]
    return {"target": "<= 120 s", "wall_s": wall, "iterations": result["iterations"], "engine_runs": runs,
            "runs_per_s": runs / wall, "rmse": next(iter(result["rmse"].values())),
            "stopped_by": result["stopped_by"]["criterion"]}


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
    argv = sys.argv[1:] if argv is None else argv
    with tempfile.TemporaryDirectory(prefix="sinterflow-bench-") as tmp:
        work = Path(tmp)
        only_blocks = "--blocks-only" in argv
        results = {} if only_blocks else {"engine build": bench_build(work, cold="--no-cold" not in argv),
                                          "simulate 20 s PA12 pair": bench_simulate(work),
                                          "batch of 50 parameter sets": bench_batch(work)}
        if "--no-blocks" not in argv:
            results.update(bench_blocks(work))
        if "--no-calibration" not in argv and not only_blocks:
            results["calibrate PA12 virgin (Exp91D)"] = bench_calibration(work)
    print(f"{'benchmark':34s} {'target':28s} measured")
    print("-" * 100)
    for name, row in results.items():
        target = row.pop("target")
        measured = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items())
        print(f"{name:34s} {target:28s} {measured}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

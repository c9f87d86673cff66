"""Benchmarks of the figures the project promises (`make bench`): prints a table, asserts nothing."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with tempfile.TemporaryDirectory(prefix="sinterflow-bench-") as tmp:
        work = Path(tmp)
        results = {"engine build": bench_build(work, cold="--no-cold" not in argv),
                   "simulate 20 s PA12 pair": bench_simulate(work),
                   "batch of 50 parameter sets": bench_batch(work)}
        if "--no-calibration" not in argv:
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

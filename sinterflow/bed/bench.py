"""`make bench`, powder beds: a 1,000-particle PA12 layer (deposition + sintering) on 1 and 2 ranks, the time step
with its evidence, the measured particle-steps per second per core, and from them an ESTIMATE of a 1e6-particle
layer on a cluster.

The time step's evidence: the same settled layer sintered with Δt and Δt/2 (one trajectory each), and, because a
sintering layer is chaotic (sinterflow.bed.ensemble), BENCH_REALISATIONS realisations of it at each step (every
particle moved by 1e-9 m), whose mean final packing fractions are compared with their standard errors.

The sintering lasts BENCH_SINTERING_TIME = 3 s, the shipped layer's range: beyond it the fixed-radius law lets
the spheres interpenetrate without conserving volume (README, "Powder beds"), the number of contacts grows
geometrically and the cost per step with it.  `python -m sinterflow.bench --bed-only --bed-time 10` runs the
10 s asked for in the performance goal instead."""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import yaml

from sinterflow.paths import CONFIGS_DIR

BENCH_PARTICLES = 1000
BENCH_BOX_DIAMETERS = [10, 10]
BENCH_SINTERING_TIME = 3.0         # s of sintering: the shipped layer's meaningful range (module docstring)
BENCH_REALISATIONS = 4             # realisations of the settled layer at each time step
CLUSTER_PARTICLES = 1_000_000
CLUSTER_RANKS = 512
_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def loop_rate(log: Path) -> tuple[float, float]:
    """(particle-steps per second per core, loop seconds) summed over the runs of a LIGGGHTS log."""
    work = seconds = 0.0
    cores = 1
    for match in _LOOP.finditer(log.read_text(errors="replace")):
        loop, procs, steps, atoms = float(match[1]), int(match[2]), int(match[3]), int(match[4])
        work += steps * atoms
        seconds += loop
        cores = procs
    return (work / (seconds * cores) if seconds > 0 else math.nan), seconds


def _config(work: Path, name: str, sintering_time: float, *, timestep_scale: float = 1.0) -> Path:
    """The benchmark's layer config; timestep_scale multiplies the shipped config's bed.timestep_fraction."""
    from sinterflow.config import default

    data = yaml.safe_load((CONFIGS_DIR / "pa12_layer.yaml").read_text())
    data["bed"]["particles"] = BENCH_PARTICLES
    data["bed"]["box_diameters"] = BENCH_BOX_DIAMETERS
    data["t_end"] = sintering_time
    if timestep_scale != 1.0:
        fraction = data["bed"].get("timestep_fraction", default("bed.timestep_fraction"))
        data["bed"]["timestep_fraction"] = timestep_scale * fraction
    path = work / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _contacts(output: Path) -> tuple[int, int]:
    """(contacts at the first output, at the last) from bed.csv."""
    from sinterflow.bed.figures import read_bed_table

    contacts = read_bed_table(output / "bed.csv")["contacts"]
    return int(contacts[0]), int(contacts[-1])


def _run(config: Path, output: Path, ranks: int, *, settled_from: Path | None = None, realisation: int = 0) -> dict:
    """One bed run (settled_from: sinter that run's settled layer, or its `realisation`, instead of depositing a
    new one)."""
    from sinterflow.bed.pipeline import run_bed, write_results
    from sinterflow.bed.plan import make_plan
    from sinterflow.bed.run import sinter
    from sinterflow.config import load_config
    from sinterflow.decks import bed as deck
    from sinterflow.engine.profile import find_engine

    cfg = load_config(config)
    plan = make_plan(cfg)
    output.mkdir(parents=True)
    engine = find_engine(mpi=ranks > 1)
    started = time.perf_counter()
    if settled_from is None:
        summary = run_bed(plan, output, engine, cfg_raw=cfg.raw, ranks=ranks, plot=False, echo=None)
        deposit_rate, deposit_s = loop_rate(output / "deposit" / "log.liggghts")
    else:
        from sinterflow.bed.ensemble import write_perturbed
        from sinterflow.bed.run import _sinter_layout

        write_perturbed(settled_from / deck.SETTLED_DATA, output / deck.SETTLED_DATA, _sinter_layout(plan),
                        plan.reference.density, realisation)
        info = {"ranks": ranks, "sintering": sinter(plan, output, engine, ranks=ranks, timeout_s=cfg.timeout_s,
                                                    resume_step=None, echo=None)}
        summary = write_results(plan, output, info, plot=False)
        deposit_rate, deposit_s = math.nan, 0.0
    wall = time.perf_counter() - started
    sinter_rate, sinter_s = loop_rate(output / "sinter" / "segment_01" / "log.liggghts")
    first, last = _contacts(output)
    return {"wall_s": wall, "deposition_loop_s": deposit_s, "sintering_loop_s": sinter_s,
            "deposition_rate": deposit_rate, "sintering_rate": sinter_rate, "dt_s": plan.dt,
            "steps": plan.total_steps, "settled": summary["settled_packing_fraction"],
            "final": summary["final_packing_fraction"], "contacts_first": first, "contacts_last": last}


def bench_bed(work: Path, sintering_time: float = BENCH_SINTERING_TIME,
              realisations: int = BENCH_REALISATIONS) -> dict[str, dict]:
    """The powder-bed rows of the benchmark table."""
    from sinterflow.bed.ensemble import difference, ensemble
    from sinterflow.bed.jobs import REFERENCE_EFFICIENCY, emit_bed_job, estimate_wall_time

    config = _config(work, "layer", sintering_time)
    half_config = _config(work, "half", sintering_time, timestep_scale=0.5)
    two = _run(config, work / "bed2", 2)
    one = _run(config, work / "bed1", 1)
    half = _run(half_config, work / "bed_half", 2, settled_from=work / "bed2")
    finals: dict[str, list[float]] = {"dt": [two["final"]], "dt/2": [half["final"]]}
    for k in range(1, realisations):
        for name, path in (("dt", config), ("dt/2", half_config)):
            tag = name.replace("/", "_")
            finals[name].append(_run(path, work / f"bed_{tag}_r{k}", 2, settled_from=work / "bed2",
                                     realisation=k)["final"])
    rows = {}
    for name, r in (("1 rank", one), ("2 ranks", two)):
        rows[f"bed 1,000 PA12 {sintering_time:g} s, {name}"] = {
            "target": "<= 600 s wall (2 ranks)", "wall s": r["wall_s"], "deposition s": r["deposition_loop_s"],
            "sintering s": r["sintering_loop_s"], "sinter p-steps/s/core": r["sintering_rate"],
            "deposit p-steps/s/core": r["deposition_rate"], "packing settled": r["settled"],
            "packing final": r["final"], "contacts first": r["contacts_first"], "contacts last": r["contacts_last"]}
    rows["bed dt halving (same settled layer)"] = {
        "target": "one trajectory (chaotic: the realisations row is the test)", "dt s": two["dt_s"],
        "dt/2 s": half["dt_s"],
        "final packing dt": two["final"], "final packing dt/2": half["final"],
        "difference": abs(two["final"] - half["final"])}
    if realisations > 1:
        coarse, fine = ensemble(finals["dt"]), ensemble(finals["dt/2"])
        diff, se = difference(coarse, fine)
        rows[f"bed dt halving, {realisations} realisations each"] = {
            "target": "|d mean| < 1e-3 (and within its standard error)", "mean dt": coarse["mean"],
            "sd dt": coarse["sd"], "mean dt/2": fine["mean"], "sd dt/2": fine["sd"], "difference": diff,
            "its standard error": se, "finals dt": finals["dt"], "finals dt/2": finals["dt/2"]}
    rate = min(one["sintering_rate"], one["deposition_rate"])
    estimate = estimate_wall_time(CLUSTER_PARTICLES, one["steps"], rate, CLUSTER_RANKS, REFERENCE_EFFICIENCY)
    script = emit_bed_job("slurm", config=CONFIGS_DIR / "pa12_layer.yaml", output_dir=work / "cluster",
                          ranks=CLUSTER_RANKS, particles=CLUSTER_PARTICLES, steps=one["steps"],
                          rate_per_core=rate, parallel_efficiency=REFERENCE_EFFICIENCY)
    rows["bed 1e6 particles (ESTIMATE)"] = {
        "target": "stated as an estimate", "ranks": CLUSTER_RANKS, "rate p-steps/s/core": rate,
        "efficiency assumed": REFERENCE_EFFICIENCY, "steps": one["steps"], "wall h": estimate / 3600.0,
        "job script": script.name}
    return rows

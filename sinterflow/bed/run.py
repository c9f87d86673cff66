"""A powder-bed run: gravity deposition, settling, sintering on the engine; restart files and --resume; progress.

Layout of the output directory:
  deposit/            the deposition's engine run (in.deposit, fill.data, log.liggghts, settled.dump, settled.restart)
  sinter/segment_NN/  one engine launch of the sintering stage each (the first from the settled layer, a resumed
                      one from the last complete restart file): in.sinter, log.liggghts, contacts.dump, atoms.dump
  restart/            LIGGGHTS restart files of the sintering stage, bed.<step>.restart, one per output
  settled.data        the sintering stage's start: the settled layer, velocities zero
  plan.json           what was decided before the engine started (resume checks it is the same bed)
  realisations/rNNN/  with bed.realisations > 1: realisation NNN of the settled layer (sinterflow.bed.ensemble),
                      sintered as the layer itself is (settled.data, sinter/, restart/ and its own results)
and the results of sinterflow.bed.results (bed.csv, contacts/, atoms/, radii.csv, figures, summary.json).

Resume: the sintering stage continues from its last complete restart file (complete: the segment's log shows
the thermo line of that step, which LIGGGHTS writes after the restart file); the outputs after that step are
taken from the new segment. An interrupted deposition is run again from the start (it is deterministic).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sinterflow.bed.plan import BedPlan
from sinterflow.decks import bed as deck
from sinterflow.engine.dump import ATOM_COLUMNS, CONTACT_COLUMNS, DumpBlocks, read_blocks
from sinterflow.engine.profile import Engine
from sinterflow.engine.run import LOG_NAME, run_deck
from sinterflow.errors import ConfigError, EngineError
from sinterflow.fileio import atomic_write_text, write_json

DEPOSIT_DIR = "deposit"
SINTER_DIR = "sinter"
REALISATIONS_DIR = "realisations"
PLAN_NAME = "plan.json"
PROGRESS_EVERY_S = 5.0
OVERLAP_LIMIT = 0.01          # settled overlaps must stay below 1 % of R (whatever stiffness the deposition uses)


def _echo(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Progress:
    """Prints the simulated time, the bulk packing fraction and an ETA from the engine's thermo lines."""

    def __init__(self, log_path: Path, *, stage: str, dt: float, first_step: int, last_step: int,
                 bulk_fraction: Callable[[float], float] | None, echo: Callable[[str], None] | None):
        self.log_path, self.stage, self.dt = log_path, stage, dt
        self.first, self.last = first_step, last_step
        self.bulk_fraction, self.echo = bulk_fraction, echo
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._started = time.monotonic()

    def __enter__(self) -> Progress:
        if self.echo is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _watch(self) -> None:
        while not self._stop.wait(PROGRESS_EVERY_S):
            try:
                rows = deck.thermo_rows(self.log_path.read_text(errors="replace"))
            except OSError:
                continue
            if rows:
                self.echo(self.line(*rows[-1]))

    def line(self, step: int, values: list[float]) -> str:
        """One progress line for the latest thermo row."""
        elapsed = time.monotonic() - self._started
        done = (step - self.first) / max(1, self.last - self.first)
        eta = elapsed * (1.0 - done) / done if done > 0 else math.inf
        eta_text = "?" if not math.isfinite(eta) else f"{eta:.0f} s"
        text = f"[bed {self.stage}] t = {step * self.dt:.4g} s, step {step}"
        if self.last > self.first:
            text += f" of {self.last} ({100 * min(done, 1.0):.0f} %)"
        if self.bulk_fraction is not None and values:
            # sphere volumes over the box up to the highest top: not overlap-corrected (bed.csv's is), so it
            # passes 1 once the necks are large
            text += f", bulk packing fraction ΣV/(A h_top) ~{self.bulk_fraction(values[-1]):.3f}"
        bound = "at most " if self.stage == "deposition" else ""      # settling usually ends before the last check
        return text + f", ETA {bound}{eta_text}"


def _stock(plan: BedPlan, *, youngs_modulus: float) -> list[dict]:
    s = plan.settings
    return deck.stock_properties(plan.layout.wall_type, youngs_modulus=youngs_modulus,
                                 poisson_ratio=plan.poisson_ratio, restitution=s.deposition_restitution,
                                 friction=s.friction, rolling_friction=s.rolling_friction)


def _bulk_fraction(plan: BedPlan) -> Callable[[float], float]:
    """The bulk packing fraction from the highest centre: particle volume / (Lx Ly (z_top + R50))."""
    volume = float(np.sum(4.0 / 3.0 * math.pi * plan.radii**3))
    lx, ly = plan.box_xy
    r50 = plan.settings.reference_radius
    return lambda top: volume / (lx * ly * max(top + r50 - deck.PLATE_Z, 1e-30))


def deposit(plan: BedPlan, output: Path, engine: Engine, *, ranks: int, timeout_s: float,
            echo: Callable[[str], None] | None = _echo) -> dict:
    """Fill, fall and settle; write settled.data; return what the deposition measured."""
    run_dir = output / DEPOSIT_DIR
    run_dir.mkdir(parents=True, exist_ok=True)
    s = plan.settings
    rng = np.random.default_rng([s.seed, 1])           # the fill's own stream (the sizes use seed alone)
    fill = deck.loose_fill(plan.radii, plan.box_xy, s.initial_fraction, rng)
    density = plan.reference.density
    atomic_write_text(run_dir / deck.FILL_DATA, deck.data_file(fill, plan.layout, density, "loose fill"))
    text = deck.render_deposit(layout=plan.layout, properties=_stock(plan, youngs_modulus=s.deposition_youngs_modulus),
                               gravity=s.gravity, dt=plan.deposition_dt, fall_steps=plan.fall_steps,
                               chunk=plan.settle_chunk, max_chunks=plan.settle_chunks,
                               threshold=plan.settle_threshold_J, liggghts_version=engine.liggghts_version)
    atomic_write_text(run_dir / deck.DEPOSIT_DECK, text)
    last = plan.fall_steps + plan.settle_chunk * plan.settle_chunks
    started = time.perf_counter()
    with Progress(run_dir / LOG_NAME, stage="deposition", dt=plan.deposition_dt, first_step=0, last_step=last,
                  bulk_fraction=_bulk_fraction(plan), echo=echo):
        result = run_deck(engine, run_dir, deck.DEPOSIT_DECK, timeout_s=timeout_s, ranks=ranks,
                          outputs=(deck.SETTLED_DUMP, deck.SETTLED_RESTART))
    log = (run_dir / LOG_NAME).read_text(errors="replace")
    rows = deck.thermo_rows(log)
    if deck.SETTLED_MARK not in log.replace(deck.NOT_SETTLED_MARK, ""):
        energy = rows[-1][1][0] if rows else math.nan
        raise EngineError(f"The deposited layer did not settle within bed.max_deposition_time = "
                          f"{s.max_deposition_time:g} s: its translational kinetic energy is {energy:.3g} J, the "
                          "threshold "
                          f"{plan.settle_threshold_J:.3g} J (bed.settle_energy = {s.settle_energy:g}); no sintering "
                          "was started.", run_dir=run_dir,
                          fix="raise bed.max_deposition_time, or bed.settle_energy if the layer only creeps.")
    settled = deck.read_settled(run_dir, len(plan.radii))
    positions = settled[:, 2:5].copy()
    energy = rows[-1][1][0] if rows else math.nan
    spin = rows[-1][1][1] if rows else math.nan
    overlaps = settled_overlaps(plan, positions)
    worst = max(overlaps["max_particle_overlap_over_R"], overlaps["max_plate_overlap_over_R"])
    if worst > OVERLAP_LIMIT:
        raise EngineError(f"The settled layer's largest overlap is {100 * worst:.3g} % of R, above the "
                          f"{100 * OVERLAP_LIMIT:g} % a non-sintering deposition may leave; no sintering was started.",
                          run_dir=run_dir, fix="raise bed.deposition_youngs_modulus (stiffer deposition contacts).")
    # The layer is lifted by the plate's largest overlap, so that the plate's elastic overlaps (loaded by the real
    # weight) are not released as a kick once gravity is in the model's force units; the contacts keep theirs.
    lift = max(0.0, float(np.max(plan.radii - (positions[:, 2] - deck.PLATE_Z))))
    positions[:, 2] += lift
    atomic_write_text(output / deck.SETTLED_DATA, deck.data_file(positions, _sinter_layout(plan), density,
                                                                 "settled layer"))
    return {"settled_step": rows[-1][0] if rows else None,
            "settled_time_s": (rows[-1][0] if rows else 0) * plan.deposition_dt,
            "settled_kinetic_energy_J": energy, "settled_rotational_energy_J": spin,
            "threshold_J": plan.settle_threshold_J,
            "timestep_s": plan.deposition_dt, "overlaps": overlaps, "plate_lift_m": lift,
            "wall_time_s": time.perf_counter() - started,
            "engine_wall_time_s": result.wall_time_s}


def settled_overlaps(plan: BedPlan, positions: np.ndarray) -> dict:
    """The settled layer's largest overlaps: particle contacts δ/min(R1, R2) and the plate's (R - z)/R."""
    from sinterflow.bed.geometry import touching_pairs

    radii = plan.radii
    pairs, overlap = touching_pairs(positions, radii, periodic_xy=plan.box_xy)
    particle = overlap / np.minimum(radii[pairs[:, 0]], radii[pairs[:, 1]]) if len(pairs) else np.zeros(1)
    plate = (radii - (positions[:, 2] - deck.PLATE_Z)) / radii
    return {"max_particle_overlap_over_R": float(max(0.0, np.max(particle))),
            "max_plate_overlap_over_R": float(max(0.0, np.max(plate))), "limit_over_R": OVERLAP_LIMIT,
            "contacts": int(np.sum(overlap > 0)) if len(pairs) else 0}


def _sinter_layout(plan: BedPlan) -> deck.Layout:
    layout = plan.layout
    return deck.Layout(radii=layout.radii, types=layout.types, class_radii=layout.class_radii,
                       box=plan.sinter_box())


def gravity_text(plan: BedPlan) -> str:
    """How gravity enters the sintering stage (deck comment and summary)."""
    g = plan.sintering_gravity
    if g is None:
        return "gravity off in this run"
    return f"g = {plan.settings.gravity:g} m/s^2 times s = {plan.force_scale:.4g}, {g:.4g} m/s^2"


def _segments(output: Path) -> list[Path]:
    return sorted((output / SINTER_DIR).glob("segment_*"))


def complete_restart_steps(output: Path, plan: BedPlan) -> list[int]:
    """Steps of the restart files that are complete (the thermo line of their step was logged after them)."""
    logged: set[int] = set()
    for segment in _segments(output):
        log = segment / LOG_NAME
        if log.is_file():
            logged.update(step for step, _ in deck.thermo_rows(log.read_text(errors="replace")))
    steps = []
    for path in (output / deck.RESTART_DIR).glob("bed.*.restart"):
        try:
            step = int(path.name.split(".")[1])
        except (IndexError, ValueError):
            continue
        if step in logged and step % plan.steps_per_output == 0 and 0 < step <= plan.final_step:
            steps.append(step)
    return sorted(steps)


def sinter(plan: BedPlan, output: Path, engine: Engine, *, ranks: int, timeout_s: float, resume_step: int | None,
           echo: Callable[[str], None] | None = _echo) -> dict:
    """Run (or continue from the restart file at resume_step) the sintering stage in a new segment."""
    index = len(_segments(output)) + 1
    run_dir = output / SINTER_DIR / f"segment_{index:02d}"
    run_dir.mkdir(parents=True, exist_ok=True)
    (output / deck.RESTART_DIR).mkdir(exist_ok=True)
    restart_file = None if resume_step is None else f"../../{deck.RESTART_DIR}/bed.{resume_step}.restart"
    if resume_step is None:
        (run_dir / deck.SETTLED_DATA).write_bytes((output / deck.SETTLED_DATA).read_bytes())
    from sinterflow.decks.bed import sintering_properties

    properties = sintering_properties(plan.matrix, plan.settings.tangential_ratio) + \
        _stock(plan, youngs_modulus=plan.settings.deposition_youngs_modulus)
    text = deck.render_sinter(layout=_sinter_layout(plan), properties=properties, gravity=plan.sintering_gravity,
                              gravity_text=gravity_text(plan), dt=plan.dt, steps_per_output=plan.steps_per_output,
                              final_step=plan.final_step, restart_file=restart_file,
                              restart_pattern=f"../../{deck.RESTART_DIR}/bed.*.restart",
                              liggghts_version=engine.liggghts_version, periodic=plan.lateral == "periodic")
    atomic_write_text(run_dir / deck.SINTER_DECK, text)
    first = resume_step or 0
    with Progress(run_dir / LOG_NAME, stage="sintering", dt=plan.dt, first_step=first, last_step=plan.final_step,
                  bulk_fraction=_bulk_fraction(plan), echo=echo):
        result = run_deck(engine, run_dir, deck.SINTER_DECK, timeout_s=timeout_s, ranks=ranks,
                          outputs=(deck.CONTACT_DUMP, deck.ATOM_DUMP))
    return {"segment": run_dir.name, "first_step": first, "engine_wall_time_s": result.wall_time_s}


def _blocks(path: Path, columns: int, first: int, last: int, per_output: int) -> DumpBlocks:
    """The output blocks of steps first..last of a segment's dump (a killed segment's later blocks are ignored)."""
    count = (last - first) // per_output + 1
    return read_blocks(path, count, columns)


def merged_dumps(output: Path, plan: BedPlan) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(atom rows per output, contact rows per output) over all segments: each output from the last segment that
    started at or before it."""
    segments = []
    for segment in _segments(output):
        if not (segment / deck.SINTER_DECK).is_file():
            continue                               # a segment cleared because it left no restart file
        deck_text = (segment / deck.SINTER_DECK).read_text()
        start = 0
        for line in deck_text.splitlines():
            if line.startswith("read_restart"):
                start = int(line.split("bed.")[-1].split(".")[0])
        segments.append((start, segment))
    segments.sort()
    atoms: list[np.ndarray | None] = [None] * (plan.outputs + 1)
    contacts: list[np.ndarray | None] = [None] * (plan.outputs + 1)
    for k, (start, segment) in enumerate(segments):
        end = segments[k + 1][0] if k + 1 < len(segments) else plan.final_step
        if k + 1 < len(segments):
            end -= plan.steps_per_output           # the next segment writes its own start again
        if end < start:
            continue
        a = _blocks(segment / deck.ATOM_DUMP, len(ATOM_COLUMNS), start, end, plan.steps_per_output)
        c = _blocks(segment / deck.CONTACT_DUMP, len(CONTACT_COLUMNS), start, end, plan.steps_per_output)
        for steps, blocks, target in ((a.steps, a.blocks, atoms), (c.steps, c.blocks, contacts)):
            for step, block in zip(steps, blocks):
                if step % plan.steps_per_output or not 0 <= step <= plan.final_step:
                    raise EngineError(f"The dump of {segment.name} holds step {step}, not an output step.",
                                      run_dir=segment, fix="read the deck in that directory.")
                target[step // plan.steps_per_output] = block
    missing = [k for k, block in enumerate(atoms) if block is None or contacts[k] is None]
    if missing:
        raise EngineError(f"The sintering stage's dumps lack {len(missing)} of {plan.outputs + 1} outputs (first at "
                          f"t = {missing[0] * plan.output_interval:g} s).", run_dir=output / SINTER_DIR,
                          fix="run again with --resume.")
    count = len(plan.radii)
    for k, block in enumerate(atoms):
        if len(block) != count:
            raise EngineError(f"The sintering stage lost particles: {len(block)} of the {count} remain at "
                              f"t = {k * plan.output_interval:g} s (they left the box through the plate or the "
                              "top: the layer became unstable).", run_dir=output / SINTER_DIR,
                              fix="lower bed.timestep_fraction (the default 0.01, tc/100, is stable) and read the "
                                  "segment's log.")
    return atoms, contacts  # type: ignore[return-value]


def plan_record(plan: BedPlan, cfg_raw: dict, engine: Engine) -> dict:
    """What identifies the bed run (a resume must find the same)."""
    return {"config": cfg_raw, "engine_hash": engine.hash, "particles": int(len(plan.radii)),
            "radii_sum_m": float(np.sum(plan.radii)), "dt_s": plan.dt, "steps_per_output": plan.steps_per_output,
            "outputs": plan.outputs, "lateral": plan.lateral, "sintering_gravity_m_s2": plan.sintering_gravity}


def run_stages(plan: BedPlan, output: Path, engine: Engine, *, cfg_raw: dict, ranks: int, timeout_s: float,
               resume: bool, echo: Callable[[str], None] | None = _echo) -> dict:
    """Deposition (unless resumed past it) and sintering (from the start or the last restart); returns run info."""
    record = plan_record(plan, cfg_raw, engine)
    info: dict = {"ranks": ranks, "resumed": False}
    previous = None
    if resume and (output / PLAN_NAME).is_file():
        try:
            previous = json.loads((output / PLAN_NAME).read_text())
        except (OSError, ValueError):
            previous = None
        if previous is not None and {k: v for k, v in previous.items() if k != "deposition"} != record:
            raise ConfigError(f"--resume: {output} holds a bed run of another config, engine or plan.",
                              path=output / PLAN_NAME, fix="resume with the same config and engine, or choose a "
                              "new --output (or run without --resume into an empty directory).")
    deposition = previous.get("deposition") if previous else None
    if deposition is None or not (output / deck.SETTLED_DATA).is_file():
        if echo:
            echo(f"[bed] depositing {len(plan.radii)} particles (Δt = {plan.deposition_dt:.3g} s) ...")
        deposition = deposit(plan, output, engine, ranks=ranks, timeout_s=timeout_s, echo=echo)
        write_json(output / PLAN_NAME, {**record, "deposition": deposition})
        resume_step = None
    else:
        steps = complete_restart_steps(output, plan)
        resume_step = steps[-1] if steps else None
        info["resumed"] = True
        if resume_step is None:
            for segment in _segments(output):      # nothing to continue from: start the stage again
                for name in (deck.SINTER_DECK, deck.CONTACT_DUMP, deck.ATOM_DUMP, LOG_NAME):
                    (segment / name).unlink(missing_ok=True)
    info["deposition"] = deposition
    if resume_step is not None and resume_step >= plan.final_step:
        info["sintering"] = {"segment": None, "first_step": resume_step, "engine_wall_time_s": 0.0}
        return info
    if echo:
        where = "the settled layer" if resume_step is None else f"the restart at t = {resume_step * plan.dt:.4g} s"
        echo(f"[bed] sintering from {where} to t = {plan.final_step * plan.dt:.4g} s "
             f"(Δt = {plan.dt:.3g} s, {ranks} rank(s); {gravity_text(plan)}) ...")
    info["sintering"] = sinter(plan, output, engine, ranks=ranks, timeout_s=timeout_s, resume_step=resume_step,
                               echo=echo)
    return info


def realisation_dir(output: Path, k: int) -> Path:
    """The directory of realisation k >= 1 of the settled layer."""
    return Path(output) / REALISATIONS_DIR / f"r{k:03d}"


def sinter_realisation(plan: BedPlan, output: Path, k: int, engine: Engine, *, ranks: int, timeout_s: float,
                       resume: bool, echo: Callable[[str], None] | None = _echo) -> dict:
    """Sinter realisation k >= 1 of output's settled layer in realisation_dir (with resume: from its last complete
    restart file, or not at all when it is complete)."""
    from sinterflow.bed.ensemble import PERTURBATION_M, write_perturbed

    sub = realisation_dir(output, k)
    sub.mkdir(parents=True, exist_ok=True)
    steps = complete_restart_steps(sub, plan) if resume and (sub / deck.SETTLED_DATA).is_file() else []
    resume_step = steps[-1] if steps else None
    if resume_step is None:
        for segment in _segments(sub):             # an earlier attempt left nothing to continue from
            for name in (deck.SINTER_DECK, deck.CONTACT_DUMP, deck.ATOM_DUMP, LOG_NAME):
                (segment / name).unlink(missing_ok=True)
        write_perturbed(output / deck.SETTLED_DATA, sub / deck.SETTLED_DATA, _sinter_layout(plan),
                        plan.reference.density, k)
    elif resume_step >= plan.final_step:
        return {"segment": None, "first_step": resume_step, "engine_wall_time_s": 0.0}
    if echo:
        where = "its start" if resume_step is None else f"its restart at t = {resume_step * plan.dt:.4g} s"
        echo(f"[bed] realisation {k} of {plan.settings.realisations - 1} (every particle moved by "
             f"{PERTURBATION_M:g} m), sintering from {where} ...")
    return sinter(plan, sub, engine, ranks=ranks, timeout_s=timeout_s, resume_step=resume_step, echo=echo)

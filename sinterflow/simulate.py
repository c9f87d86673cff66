"""Simulations on the engine: pairs (many parameter sets in one deck) and particle sets (any contacts).

`simulate_many` is the batch API: parameter sets that share a time grid run as independent pairs
in one deck (one engine launch), each pair with its own atom type and its own parameters; the
pairs never touch, so each curve is bitwise the curve of a run on its own. `simulate_particles` runs N
particles of any radii in one deck, every contact on its own history (sinterflow.decks.particles).
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sinterflow.contacts import ParticleRun, write_particle_results
from sinterflow.curve import CURVE_COLUMNS, Curve, crossing_time, regime_start_time, write_curve_csv
from sinterflow.decks import pairs as pairs_deck
from sinterflow.decks import particles as particles_deck
from sinterflow.decks.pairs import DECK_NAME, DUMP_NAME, render_deck
from sinterflow.decks.particles import ParticleSet
from sinterflow.engine.dump import CONTACT_VALUES
from sinterflow.engine.profile import Engine, find_engine
from sinterflow.engine.run import LOG_NAME, run_deck
from sinterflow.errors import ConfigError, EngineError
from sinterflow.fileio import atomic_write_text
from sinterflow.physics import doublet
from sinterflow.physics.parameters import PairParameters, StepSchedule, step_schedule, time_grid

__all__ = ["CURVE_COLUMNS", "DECK_NAME", "DUMP_NAME", "Curve", "ParticleRun", "crossing_time", "regime_start_time",
           "render_deck", "simulate_many", "simulate_particles", "simulate_particles_to_dir", "simulate_to_dir",
           "write_curve_csv"]


def _group_key(p: PairParameters, t_end: float, output_interval: float) -> StepSchedule:
    return step_schedule(p, t_end, output_interval)


def _check_steps(steps: np.ndarray, per_output: int | StepSchedule, outputs: int, run_dir: Path) -> None:
    # output k is the step of time k * output_interval (exact multiples of the interval)
    expected = (per_output.steps(outputs) if isinstance(per_output, StepSchedule)
                else np.arange(outputs + 1) * per_output)
    if not np.array_equal(steps, expected):
        raise EngineError("The engine's dump steps are not the expected output steps.", run_dir=run_dir,
                          fix="read the deck and the dump in that directory.")


def _rest_outputs(run_dir: Path, num_pairs: int, per_output: int | StepSchedule,
                  outputs: int) -> tuple[dict[int, int], int]:
    """({pair: the output from which it is at rest}, outputs the engine computed) of a halting deck's run."""
    log = run_dir / LOG_NAME
    rest = pairs_deck.rest_outputs(log.read_text(errors="replace"), per_output) if log.is_file() else {}
    if any(not 0 < j <= outputs for j in rest.values()) or not set(rest) <= set(range(num_pairs)):
        raise EngineError("The engine log names a pair or an output that the deck does not have.", run_dir=run_dir,
                          fix="read the deck and the log in that directory.")
    computed = max(rest.values()) if len(rest) == num_pairs else outputs
    return rest, computed


def _repeat_at_rest(values: dict, contact: np.ndarray, still: int | None, outputs: int) -> tuple[dict, np.ndarray]:
    """A pair's values on all outputs + 1 outputs: after the output from which it is at rest, that output."""
    if still is None:
        return values, contact
    keep = np.minimum(np.arange(outputs + 1), still)
    return {name: v[keep] for name, v in values.items()}, contact[keep]


def simulate_many(param_sets: list[PairParameters], *, t_end: float, output_interval: float,
                  run_dir: str | Path | None = None, engine: Engine | None = None,
                  timeout_s: float = 600.0, halt: bool = True) -> list[Curve]:
    """Simulate every parameter set; sets sharing a time grid run in one engine launch.

    halt: stop simulating a pair once it is at rest (decks/pairs.py), repeating its last output; False runs
    every step to t_end (the same curves within 1e-12 in a/R; tests/test_engine.py).
    """
    if not param_sets:
        return []
    engine = engine or find_engine()
    temporary = run_dir is None
    base = Path(tempfile.mkdtemp(prefix="sinterflow-")) if temporary else Path(run_dir)
    base.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple, list[int]] = {}
    for index, p in enumerate(param_sets):
        groups.setdefault(_group_key(p, t_end, output_interval), []).append(index)
    curves: list[Curve | None] = [None] * len(param_sets)
    for g, (key, members) in enumerate(groups.items()):
        schedule = key
        dt, per_output, outputs = schedule.dt, schedule.per_output, schedule.outputs
        group_dir = base if len(groups) == 1 else base / f"group_{g:03d}"
        group_dir.mkdir(parents=True, exist_ok=True)
        pairs = [param_sets[i] for i in members]
        (group_dir / DECK_NAME).write_text(render_deck(pairs, dt=dt, steps_per_output=per_output,
                                                       outputs=outputs, halt=halt, schedule=schedule,
                                                       liggghts_version=engine.liggghts_version))
        growing = pairs_deck.dumps_atoms(pairs)
        result = run_deck(engine, group_dir, DECK_NAME, timeout_s=timeout_s,
                          outputs=(DUMP_NAME, pairs_deck.ATOM_DUMP_NAME) if growing else (DUMP_NAME,))
        rest, computed = _rest_outputs(group_dir, len(pairs), schedule, outputs)
        data = pairs_deck.read_pairs(group_dir, len(pairs), computed + 1)
        _check_steps(data["step"], schedule, computed, group_dir)
        if growing:
            atom_steps, radii, _ = pairs_deck.read_radii(group_dir, len(pairs), computed + 1)
            _check_steps(atom_steps, schedule, computed, group_dir)
        times = np.arange(outputs + 1) * output_interval
        for local, index in enumerate(members):
            p = pairs[local]
            still = rest.get(local)
            values, contact = _repeat_at_rest({name: data[name][local] for name in CONTACT_VALUES},
                                              data["in_contact"][local], still, outputs)
            bad = [name for name, v in values.items() if not np.all(np.isfinite(v))]
            if bad:
                raise EngineError(f"The engine wrote non-finite values ({', '.join(bad)}) for pair {local + 1} "
                                  f"(fluidity {p.fluidity:g}, separation_distance {p.separation_distance:g} m).",
                                  run_dir=group_dir, fix="check these parameters; a much smaller time step "
                                  "fraction may be needed for extreme values.")
            if not np.all(contact):
                missing = np.nonzero(~contact)[0]
                raise EngineError(f"Pair {local + 1} is not in contact at {len(missing)} of {len(contact)} outputs "
                                  f"(first at t = {times[missing[0]]:.6g} s): a pair that does not touch has no "
                                  "neck, and no curve is written for it.", run_dir=group_dir,
                                  fix="read the deck and the dump in that directory; the particles must start "
                                      "(1 - 1e-5)(R1 + R2) apart.")
            overlap = values["overlap"]
            regime = np.maximum(values["regime"], 1.0).astype(int)
            curves[index] = Curve(
                params=p, time_s=times, neck_ratio=np.sqrt(np.maximum(overlap, 0.0) / p.diameter), regime=regime,
                plastic_overlap=values["plastic_overlap"], normal_force=values["normal_force"], overlap=overlap,
                in_contact=contact, dt=dt, steps=schedule.step_at(computed if still is None else still),
                radii=radii[local] if p.mass_conservation else None,
                info={"engine_hash": engine.hash, "engine_path": engine.path, "pairs_in_launch": len(pairs),
                      "schedule": schedule.to_dict(),
                      "launch_wall_time_s": result.wall_time_s, "run_dir": str(group_dir),
                      "unchanging": None if still is None else {
                          "from_s": float(times[still]),
                          "about": f"at rest from t = {times[still]:.6g} s (its overlap moved by at most "
                                   f"{pairs_deck.HALT_TOLERANCE:g} D over the output interval ending there and "
                                   "its particles approach by less than that per interval: fully merged, or "
                                   "stopped for another reason), so nothing changes any more: the outputs after "
                                   "it repeat that output, and the engine stopped simulating this pair there"}},
            )
    if temporary:
        shutil.rmtree(base, ignore_errors=True)
    return curves  # type: ignore[return-value]


def _import_plots_in_background(plot: bool, module: str = "sinterflow.plots") -> threading.Thread | None:
    if not plot:
        return None
    # importing matplotlib costs about as much as a short engine run: do it while the engine works.
    # logging is imported here first: imported by matplotlib in the thread while the engine launch forks (where
    # run_deck needs a preexec_fn, which runs the at-fork handlers), its handler could release a lock it never
    # took ("Exception ignored in _releaseLock" on stderr)
    import logging  # noqa: F401
    loader = threading.Thread(target=importlib.import_module, args=(module,), daemon=True)
    loader.start()
    return loader


def write_temperature_csv(path: Path, times: np.ndarray, params: PairParameters, program=None,
                          rheology=None) -> dict:
    """temperature.csv: the program at the output times (T, η where known, and the factors the engine used)."""
    table = params.temperature_factors
    factors = np.array([table.at(float(t)) for t in times])
    columns = [("time_s", "s", times), ("fluidity_factor", "1", factors[:, 0]),
               ("fluidity_1_per_Pa_s", "1/(Pa s)", params.fluidity * factors[:, 0]),
               ("tension_factor", "1", factors[:, 1]),
               ("surface_tension_N_per_m", "N/m", params.surface_tension * factors[:, 1])]
    if program is not None:
        temps = program(times)
        columns.insert(1, ("temperature_K", "K", temps))
        if rheology is not None and rheology.reference_viscosity is not None:
            columns.append(("viscosity_Pa_s", "Pa s", rheology.viscosity(temps)))
    header = ["# sinterflow temperature program of the pair: C1(t) = C1_ref * fluidity_factor, "
              "gamma(t) = gamma_ref * tension_factor (the factors are the engine's, linear between knots)",
              "# units: " + ", ".join(f"{name} [{unit}]" for name, unit, _ in columns),
              ",".join(name for name, _, _ in columns)]
    rows = [",".join(f"{v:.10g}" for v in row) for row in np.column_stack([c for _, _, c in columns])]
    atomic_write_text(path, "\n".join(header + rows) + "\n")
    reduced = table.reduced_time(np.asarray([times[-1]]))[0]
    return {"program": None if program is None else program.to_dict(),
            "rheology": None if rheology is None else rheology.to_dict(), "knots": len(table.times),
            "reduced_time_at_end_s": float(reduced),
            "fluidity_factor_range": [float(factors[:, 0].min()), float(factors[:, 0].max())],
            "file": path.name}


def simulate_to_dir(params: PairParameters, output_dir: str | Path, *, t_end: float, output_interval: float,
                    engine: Engine | None = None, timeout_s: float = 600.0, config: dict | None = None,
                    plot: bool = True, program=None, rheology=None,
                    figure_formats: tuple[str, ...] = ()) -> tuple[Curve, dict]:
    """Run one pair in output_dir and leave curve.csv, summary.json, curve.png, the deck and the log
    (with a temperature program also temperature.csv and temperature.png; program/rheology name T(t) and η).

    curve.png is drawn by quickplot (Pillow, no matplotlib import); figure_formats ("pdf", "svg") add
    curve.pdf/.svg drawn by matplotlib (plots.plot_curve), which then draws the PNG too, so that all match.
    """
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    engine = engine or find_engine()
    started = time.perf_counter()
    full = bool(figure_formats) or params.temperature_factors is not None   # needs matplotlib
    loader = _import_plots_in_background(plot, "sinterflow.plots" if full else "sinterflow.quickplot")
    curve = simulate_many([params], t_end=t_end, output_interval=output_interval, run_dir=output_dir,
                          engine=engine, timeout_s=timeout_s)[0]
    wall = time.perf_counter() - started
    write_curve_csv(curve, output_dir / "curve.csv")
    summary = {
        "units": "SI (m, s, kg, N, Pa); neck ratio a/R dimensionless",
        **curve.characteristic_times(),
        "parameters": {k: v for k, v in params.to_dict().items() if k != "temperature_factors"},
        "derived": {"mass_kg": params.mass, "pair_mass_kg": params.pair_mass,
                    "collision_time_s": params.collision_time,
                    "stiff_collision_time_s": params.stiff_collision_time,
                    "effective_radius_m": params.effective_radius, "D_m": params.diameter,
                    "fluid_limit_overlap_m": curve.fluid_limit_overlap,
                    "compliance_definition": "C0 = 1/(2E) (paper Table 2)"},
        "t_end_s": float(curve.time_s[-1]),
        "t_end_requested_s": t_end,
        "output_interval_s": output_interval,
        "timestep_s": curve.dt,
        "time_steps": curve.info.get("schedule"),
        "engine_steps": curve.steps,
        "unchanging": curve.info.get("unchanging"),
        "engine": engine.to_dict(),
        "engine_hash": engine.hash,
        "wall_time_s": wall,
        "engine_wall_time_s": curve.info["launch_wall_time_s"],
        "files": {"curve": "curve.csv", "deck": DECK_NAME, "log": LOG_NAME, "plot": "curve.png" if plot else None,
                  "figures": [f"curve.{fmt}" for fmt in ("png", *figure_formats)] if plot else []},
    }
    if params.temperature_factors is not None:
        summary["temperature"] = write_temperature_csv(output_dir / "temperature.csv", curve.time_s, params,
                                                       program, rheology)
        summary["files"]["temperature"] = "temperature.csv"
    if config is not None:
        summary["config"] = config
    atomic_write_text(output_dir / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
    if loader is not None:
        loader.join()
        if figure_formats or params.temperature_factors is not None:
            from sinterflow.plots import plot_curve

            for fmt in ("png", *figure_formats):
                plot_curve(curve, output_dir / f"curve.{fmt}", times=summary)
        else:
            from sinterflow.quickplot import curve_png

            curve_png(curve, output_dir / "curve.png", times=summary)
        if params.temperature_factors is not None:
            from sinterflow.plots import plot_temperature

            plot_temperature(output_dir / "temperature.csv", curve, output_dir / "temperature.png")
    return curve, summary


PairFactory = Callable[[float, float], PairParameters]


def _pair_factory(params: PairParameters | PairFactory) -> PairFactory:
    if isinstance(params, PairParameters):
        return params.for_radii
    return params


def _run_deck(engine: Engine, run_dir: Path, deck: str, *, timeout_s: float, ranks: int):
    """run_deck of a particle deck: its two dumps must be written by this launch."""
    outputs = (particles_deck.CONTACT_DUMP_NAME, particles_deck.ATOM_DUMP_NAME)
    if ranks == 1:
        return run_deck(engine, run_dir, deck, timeout_s=timeout_s, outputs=outputs)
    if "ranks" not in inspect.signature(run_deck).parameters:
        raise ConfigError(f"{ranks} MPI ranks were asked for, but this sinterflow runs the serial engine only.",
                          field="ranks", fix="use ranks=1.")
    return run_deck(engine, run_dir, deck, timeout_s=timeout_s, ranks=ranks, outputs=outputs)


def simulate_particles(particles: ParticleSet, params: PairParameters | PairFactory, *, t_end: float,
                       output_interval: float, run_dir: str | Path | None = None, engine: Engine | None = None,
                       timeout_s: float = 600.0, ranks: int = 1) -> ParticleRun:
    """Sinter N particles in one engine run; params gives the law (a PairParameters is rescaled per radius
    pair with PairParameters.for_radii; a callable (R1, R2) -> PairParameters is used as it is)."""
    particles_deck.validate(particles)
    engine = engine or find_engine()
    factory = _pair_factory(params)
    radii, types = particles.radius_classes()
    if len(radii) > particles_deck.MAX_RADIUS_CLASSES:
        raise ConfigError(f"the particles have {len(radii)} distinct radii; one deck takes at most "
                          f"{particles_deck.MAX_RADIUS_CLASSES} (each is an atom type).", field="particles",
                          fix="round the radii to fewer classes.")
    matrix = [[factory(float(radii[i]), float(radii[j])) for j in range(len(radii))] for i in range(len(radii))]
    if any(p.mass_conservation for row in matrix for p in row):
        raise ConfigError(doublet.PAIRS_ONLY, field="mass_conservation",
                          fix="set mass_conservation false for particle sets, or simulate the pair of two radii.")
    densities = {p.density for row in matrix for p in row}
    if len(densities) != 1:
        raise ConfigError("the particles must share one density.", field="density", fix="use one material.")
    # the time step resolves the collisions of every radius pair that touches at the start
    near, _ = particles_deck.neighbour_pairs(particles)
    classes = {tuple(sorted((int(types[i]) - 1, int(types[j]) - 1))) for i, j in near} or {(0, 0)}
    grids = [time_grid(matrix[i][j], t_end, output_interval) for i, j in sorted(classes)]
    dt, per_output, outputs = min(grids, key=lambda g: g[0])
    temporary = run_dir is None
    base = Path(tempfile.mkdtemp(prefix="sinterflow-")) if temporary else Path(run_dir)
    base.mkdir(parents=True, exist_ok=True)
    box = particles.simulation_box()
    atomic_write_text(base / particles_deck.DATA_NAME, particles_deck.data_file(particles, densities.pop(), box))
    atomic_write_text(base / particles_deck.DECK_NAME, particles_deck.render_deck(
        particles, matrix, dt=dt, steps_per_output=per_output, outputs=outputs,
        liggghts_version=engine.liggghts_version))
    result = _run_deck(engine, base, particles_deck.DECK_NAME, timeout_s=timeout_s, ranks=ranks)
    table = particles_deck.read_contacts(base, outputs + 1)
    _check_steps(table.steps, per_output, outputs, base)
    steps, positions = particles_deck.read_positions(base, len(particles), outputs + 1)
    _check_steps(steps, per_output, outputs, base)
    bad = [name for name, v in table.values.items() if not np.all(np.isfinite(v))]
    if bad or not np.all(np.isfinite(positions)):
        raise EngineError(f"The engine wrote non-finite values ({', '.join(bad) or 'positions'}).", run_dir=base,
                          fix="check the parameters; a smaller time step fraction may be needed.")
    if not table.in_contact.any():
        raise EngineError("The engine reports no contact at any output: nothing sintered, and no result is "
                          "written.", run_dir=base, fix="read the deck and the dumps in that directory; touching "
                          "particles must start (1 - 1e-5)(R1 + R2) apart.")
    run = ParticleRun(particles=particles, radius_classes=radii, matrix=matrix,
                      time_s=np.arange(outputs + 1) * output_interval, contacts=table, positions=positions, dt=dt,
                      steps=per_output * outputs,
                      info={"engine_hash": engine.hash, "engine_path": engine.path, "ranks": ranks,
                            "engine_wall_time_s": result.wall_time_s, "run_dir": str(base)})
    if temporary:
        shutil.rmtree(base, ignore_errors=True)
    return run


def simulate_particles_to_dir(particles: ParticleSet, params: PairParameters | PairFactory,
                              output_dir: str | Path, *, t_end: float, output_interval: float,
                              engine: Engine | None = None, timeout_s: float = 600.0, ranks: int = 1,
                              config: dict | None = None, plot: bool = True) -> tuple[ParticleRun, dict]:
    """Run the particles in output_dir; leave contacts.csv(.gz), positions.csv(.gz), block.csv, the atom dumps
    (LIGGGHTS atoms.dump for OVITO, vtk/ for ParaView), summary.json, particles.png, the deck and the log."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    engine = engine or find_engine()
    started = time.perf_counter()
    loader = _import_plots_in_background(plot)
    run = simulate_particles(particles, params, t_end=t_end, output_interval=output_interval, run_dir=output_dir,
                             engine=engine, timeout_s=timeout_s, ranks=ranks)
    files = write_particle_results(run, output_dir)
    summary = {
        "units": "SI (m, s, kg, N, Pa); neck ratios dimensionless",
        **run.summary(),
        "t_end_s": float(run.time_s[-1]), "t_end_requested_s": t_end, "output_interval_s": output_interval,
        "timestep_s": run.dt, "engine_steps": run.steps, "engine": engine.to_dict(), "engine_hash": engine.hash,
        "wall_time_s": time.perf_counter() - started, "engine_wall_time_s": run.info["engine_wall_time_s"],
        "files": {**files, "deck": particles_deck.DECK_NAME, "data": particles_deck.DATA_NAME, "log": LOG_NAME,
                  "atom_dump": particles_deck.ATOM_DUMP_NAME, "contact_dump": particles_deck.CONTACT_DUMP_NAME,
                  "plot": "particles.png" if plot else None},
    }
    if config is not None:
        summary["config"] = config
    atomic_write_text(output_dir / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
    if loader is not None:
        loader.join()
        from sinterflow.plots import plot_particle_run

        plot_particle_run(run, output_dir / "particles.png")
    return run, summary


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and math.isnan(value):
        return None
    raise TypeError(f"not JSON serialisable: {type(value)}")

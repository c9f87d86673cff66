"""Command line: parses arguments and hands over to the library."""

from __future__ import annotations

import atexit
import contextlib
import functools
import gc
import json
import math
import os
import signal
import sys
from pathlib import Path

import click

from sinterflow.errors import SinterflowError

# At exit Python's finalisation runs full cyclic collections over every object the imports made (numpy, matplotlib,
# click...): measured 0.15-0.2 s at the end of a calibration and about 0.04 s at the end of a pair, on the critical
# path of every command.  Frozen objects are left out of those collections.  sinterflow's writers close their files
# themselves, the other exit handlers (registered later) run before this one, and the memory goes back with the process.
atexit.register(gc.freeze)


class Terminated(KeyboardInterrupt):
    """SIGTERM (what schedulers and time-outs send), raised like Ctrl-C so that every clean-up runs."""


def _terminate(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one clean-up, however often the signal comes
    raise Terminated()


def user_errors(func):
    """Print a SinterflowError as one paragraph and exit with its code, without a traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except SinterflowError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except OSError as exc:  # a file operation outside fileio's writers: still one paragraph, never a traceback
            import errno

            from sinterflow.fileio import output_error

            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS):
                error = output_error(Path(exc.filename or "a result file"), exc)
                click.echo(f"Error: {error}", err=True)
                sys.exit(error.exit_code)
            where = f"{exc.filename}: " if exc.filename else ""
            click.echo(f"Error: {where}{exc.strerror or exc}. Fix: check the path and its permissions.", err=True)
            sys.exit(1)
        except Terminated:
            click.echo("Terminated (SIGTERM); the engine runs were stopped and everything already computed is "
                       "kept on disk (a calibration continues with --resume).", err=True)
            sys.exit(128 + signal.SIGTERM)
        except KeyboardInterrupt:
            click.echo("Interrupted; everything already computed is kept on disk.", err=True)
            sys.exit(130)

    return wrapper


@contextlib.contextmanager
def claimed(output: Path, command: str, own_names: tuple[str, ...], previous_results: tuple[str, ...] = (),
            signature: tuple[str, ...] = ()):
    """Hold OUTPUT for one command (one writer, a directory sinterflow created); its old results removed first.

    A failed run therefore never leaves an earlier run's curve that would look like its result.
    """
    from sinterflow.locking import claim_directory

    lock = claim_directory(output, command, own_names, signature)
    try:
        for name in previous_results:
            (Path(output) / name).unlink(missing_ok=True)
        yield
    finally:
        lock.release()


@click.group()
@click.version_option(package_name="sinterflow")
def main() -> None:
    """sinterflow: DEM sintering of polymer particle pairs on LIGGGHTS, and its Bayesian calibration."""
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _terminate)


@main.group()
def engine() -> None:
    """Build and inspect the LIGGGHTS engine with the sintering contact model."""


@engine.command("build")
@click.option("--source", type=click.Path(path_type=Path), default=None,
              help="An already downloaded liggghts orig tarball or an unpacked LIGGGHTS tree (offline machines).")
@click.option("--jobs", "-j", type=int, default=None, help="Parallel compile jobs (default: all cores).")
@click.option("--force", is_flag=True, help="Rebuild even if the cached engine is up to date.")
@click.option("--mpi", is_flag=True,
              help="Build the OpenMPI binary (needs libopenmpi-dev and openmpi-bin) instead of the serial one.")
@user_errors
def engine_build(source: Path | None, jobs: int | None, force: bool, mpi: bool) -> None:
    """Obtain LIGGGHTS 3.8.0 from Debian's source package, add the sintering model, compile and cache it."""
    from sinterflow.engine.build import build_engine

    manifest = build_engine(source, jobs=jobs, force=force, mpi=mpi)
    click.echo(manifest["path"])


@engine.command("info")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary to use instead of the cached one.")
@click.option("--mpi-engine", "mpi_engine_path", default=None,
              help="An MPI LIGGGHTS binary to use instead of the cached `engine build --mpi` one.")
@user_errors
def engine_info(as_json: bool, engine_path: str | None, mpi_engine_path: str | None) -> None:
    """Show the engines that sinterflow will run: the serial one and (key 'mpi') the MPI one, if there is one."""
    from sinterflow.engine.profile import find_engine
    from sinterflow.errors import EngineError

    found = find_engine(engine_path).to_dict()
    try:
        found["mpi_engine"] = find_engine(mpi_engine_path, mpi=True).to_dict()
    except EngineError as exc:
        if mpi_engine_path:
            raise
        found["mpi_engine"] = None
        found["mpi_engine_missing"] = str(exc)
    if as_json:
        click.echo(json.dumps(found, indent=2))
    else:
        for key, value in found.items():
            if isinstance(value, dict):
                click.echo(f"{key}:")
                for sub, item in value.items():
                    click.echo(f"  {sub}: {item}")
            else:
                click.echo(f"{key}: {value}")


def _overrides(radius, fluidity, separation_distance, formulation, radius2=None) -> dict:
    return {"radius": radius, "fluidity": fluidity, "separation_distance": separation_distance,
            "formulation": formulation, "radius2": radius2}


def _check_positive(name: str, value: float | None) -> None:
    from sinterflow.errors import ConfigError

    if value is not None and not (value > 0 and math.isfinite(value)):
        raise ConfigError(f"must be a positive finite number, got {value}.", field=name,
                          fix=f"give {name} > 0 in SI units.")


def _check_options(**options: float | None) -> None:
    """Check --radius, --t-end, ... against the bounds of the config keys they override."""
    from sinterflow.config import check_option

    keys = {"radius": "radius", "radius2": "radius2", "fluidity": "parameters.fluidity",
            "separation_distance": "parameters.separation_distance", "t_end": "t_end", "timeout": "engine.timeout_s"}
    for name, value in options.items():
        check_option(keys[name], value, "--" + name.replace("_", "-"))


def _check_output(path: Path, *, create: bool) -> None:
    """Refuse, before any engine run, an --output that is a file or cannot be written (read-only, full disk)."""
    import tempfile

    from sinterflow.errors import OutputError
    from sinterflow.fileio import output_error

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"--output {path} exists and is not a directory.",
                          fix="choose another --output (sinterflow never replaces a file it did not write).")
    probe_dir = path
    try:
        if create:
            path.mkdir(parents=True, exist_ok=True)
        else:
            while not probe_dir.exists():
                probe_dir = probe_dir.parent
            if not probe_dir.is_dir():
                raise OutputError(f"--output {path}: {probe_dir} is not a directory.", fix="choose another --output.")
        fd, probe = tempfile.mkstemp(prefix=".sinterflow-probe-", dir=probe_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise output_error(probe_dir, exc) from None


_MATERIALS_OPTION = click.option(
    "--materials", "materials_file", type=click.Path(path_type=Path), default=None,
    help="A materials file (laid out like data/materials.yaml: each value with unit and source) instead of the "
         "config's `materials:` or the shipped one.")


def _config_path(config: Path) -> Path:
    """CONFIG as given, or a shipped config of that name (pa12_virgin, pa12_virgin.yaml) when no such file exists."""
    from sinterflow.paths import CONFIGS_DIR

    config = Path(config)
    if config.exists() or len(config.parts) != 1:
        return config
    shipped = CONFIGS_DIR / (config.name if config.suffix == ".yaml" else f"{config.name}.yaml")
    return shipped if shipped.is_file() else config


def _check_calibration_runs(cfg, formulation: str | None) -> None:
    """The engine runs of a calibration are runnable: radius, t_end, output interval (before any engine run)."""
    from sinterflow.config import check_run

    settings = cfg.calibration
    if settings is None or not settings.data:
        return
    formulation = formulation or cfg.formulation
    boxes = settings.boxes.get(formulation, ())
    lowest = {b.name: b.param_min for b in boxes}
    t_end = max([cfg.t_end] + [d.time_s[-1] for d in settings.data])
    for data in settings.data:
        params = cfg.pair(radius=data.radius, formulation=formulation, dataset=data,
                          fluidity=lowest.get("fluidity", 1.0),
                          separation_distance=lowest.get("separation_distance", 1e-9))
        check_run(params, t_end, cfg.output_interval, where=f"measured curve {data.label}", path=cfg.path)


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True, help="Directory for the results.")
@click.option("--radius", type=float, default=None, help="Particle radius R [m] (R1 of an unequal pair).")
@click.option("--radius2", type=float, default=None, help="Radius R2 [m] of the second particle (default: R).")
@click.option("--fluidity", type=float, default=None, help="Fluidity C1 [1/(Pa s)].")
@click.option("--separation-distance", type=float, default=None, help="Separation distance δc [m].")
@click.option("--formulation", type=click.Choice(["reference", "consistent"]), default=None,
              help="Rate formulation of the contact law (spec section 3).")
@click.option("--t-end", type=float, default=None, help="Simulated time [s].")
@click.option("--timeout", type=float, default=None, help="Engine time-out [s].")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@click.option("--ranks", type=int, default=1, show_default=True,
              help="MPI ranks for a particle set (> 1 runs the MPI engine of `sinterflow engine build --mpi`).")
@click.option("--no-plot", is_flag=True, default=False, help="Write no figure (curve.png / particles.png).")
@click.option("--figure-format", "figure_formats", type=click.Choice(["pdf", "svg"]), multiple=True,
              help="Also write a pair's curve figure as PDF and/or SVG (repeatable; drawn by matplotlib).")
@_MATERIALS_OPTION
@user_errors
def simulate(config: Path, output: Path, radius, radius2, fluidity, separation_distance, formulation, t_end,
             timeout, engine_path, ranks, no_plot, figure_formats, materials_file) -> None:
    """Simulate a particle pair (curve.csv) or a config's particle set (contacts.csv, ...) into OUTPUT.

    CONFIG is a YAML file, or the name of a shipped config (e.g. pa12_virgin) when no such file exists.
    """
    from sinterflow.config import check_run, load_config
    from sinterflow.engine.profile import find_engine
    from sinterflow.errors import ConfigError
    from sinterflow.simulate import simulate_particles_to_dir, simulate_to_dir

    _check_options(radius=radius, radius2=radius2, fluidity=fluidity, separation_distance=separation_distance,
                   t_end=t_end, timeout=timeout)
    from sinterflow.decks import particles as particles_deck
    from sinterflow.engine.run import LAUNCH_NAME, LOG_NAME, SCREEN_NAME
    from sinterflow.simulate import DECK_NAME, DUMP_NAME

    if ranks < 1:
        raise ConfigError(f"must be at least 1, got {ranks}.", field="--ranks", fix="give --ranks 1 or more.")
    cfg = load_config(_config_path(config), materials_file=materials_file, need_data=False)
    if cfg.packing is None and ranks > 1:
        raise ConfigError("--ranks applies to particle sets; a pair runs on one process.", path=cfg.path,
                          field="--ranks", fix="leave out --ranks, or give the config particles: or lattice:.")
    if figure_formats and no_plot:
        raise ConfigError("--figure-format asks for figures that --no-plot leaves out.", field="--figure-format",
                          fix="leave out one of --no-plot and --figure-format.")
    if cfg.packing is not None:
        if figure_formats:
            raise ConfigError("--figure-format applies to a pair's curve; a particle set writes particles.png.",
                              path=cfg.path, field="--figure-format", fix="leave out --figure-format.")
        if radius is not None or radius2 is not None:
            raise ConfigError("--radius and --radius2 apply to pairs; this config gives a particle set.",
                              path=cfg.path, field="particles", fix="edit the radii in the particle file or "
                              "the config's radius (lattice), and leave out --radius/--radius2.")
        factory = cfg.pair_for_radii(fluidity=fluidity, separation_distance=separation_distance,
                                     formulation=formulation)
        found = find_engine(engine_path, mpi=ranks > 1)
        _check_output(output, create=True)
        results = ("summary.json", "contacts.csv", "contacts.csv.gz", "positions.csv", "block.csv",
                   "particles.png", "particles.pdf", "particles.svg", "vtk")
        engine_files = (particles_deck.DECK_NAME, particles_deck.DATA_NAME, particles_deck.CONTACT_DUMP_NAME,
                        particles_deck.ATOM_DUMP_NAME, LOG_NAME, SCREEN_NAME, LAUNCH_NAME)
        with claimed(output, "simulate", (*results, *engine_files), results,
                     signature=("summary.json", particles_deck.DECK_NAME)):
            _, summary = simulate_particles_to_dir(cfg.packing, factory, output, t_end=t_end or cfg.t_end,
                                                   output_interval=cfg.output_interval, engine=found,
                                                   timeout_s=timeout or cfg.timeout_s, ranks=ranks,
                                                   config={"file": str(cfg.path), "content": cfg.raw},
                                                   plot=not no_plot)
        shrink = ", ".join(f"{k} {100 * v:.3g} %" for k, v in summary["linear_shrinkage_final"].items())
        click.echo(f"{output}: {summary['particles']} particles, {summary['contacts_final']} contacts at the end, "
                   f"mean a/R = {summary['final_neck_ratio']['mean']:.4f}, shrinkage {shrink or 'n/a'}, "
                   f"{summary['engine_steps']} steps in {summary['wall_time_s']:.2f} s")
        return
    params = cfg.pair(horizon=t_end or cfg.t_end,
                      **_overrides(radius, fluidity, separation_distance, formulation, radius2))
    check_run(params, t_end or cfg.t_end, cfg.output_interval, path=cfg.path)
    found = find_engine(engine_path)
    _check_output(output, create=True)
    from sinterflow.decks.pairs import ATOM_DUMP_NAME

    # the atom dump (radii) exists only with mass conservation: an earlier run's is removed with the results
    results = ("summary.json", "curve.csv", "curve.png", "curve.pdf", "curve.svg", ATOM_DUMP_NAME, "temperature.csv",
               "temperature.png")
    with claimed(output, "simulate", (*results, DECK_NAME, DUMP_NAME, LOG_NAME, SCREEN_NAME, LAUNCH_NAME), results,
                 signature=("summary.json", DECK_NAME)):
        _, summary = simulate_to_dir(params, output, t_end=t_end or cfg.t_end, output_interval=cfg.output_interval,
                                     engine=found, timeout_s=timeout or cfg.timeout_s,
                                     config={"file": str(cfg.path), "content": cfg.raw}, plot=not no_plot,
                                     program=cfg.temperature, rheology=cfg.rheology,
                                     figure_formats=tuple(dict.fromkeys(figure_formats)))

    def fmt(v):
        return "not reached" if v is None else f"{v:.4g} s"

    click.echo(f"{output}: final a/R = {summary['final_neck_ratio']:.4f}, t_vis = {fmt(summary['t_vis_s'])}, "
               f"a/R = 1 at {fmt(summary['t_neck_ratio_1_s'])}, {summary['engine_steps']} steps in "
               f"{summary['wall_time_s']:.2f} s"
               + (f" (at rest from {summary['unchanging']['from_s']:.4g} s, where the engine stopped: later "
                  "outputs repeat that one)" if summary.get("unchanging") else ""))
    if summary["mass_conservation"]:
        radius = summary["final_radii_m"][0] / summary["parameters"]["radius"]
        click.echo(f"mass conservation: final geometric neck a_geo/R0 = {summary['final_geometric_neck_ratio']:.4f}, "
                   f"R1/R10 = {radius:.4f}, doublet volume within "
                   f"{summary['doublet_volume_change_max_abs']:.1e} of its initial value")


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.argument("table", type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True, help="Directory for the results.")
@click.option("--formulation", type=click.Choice(["reference", "consistent"]), default=None)
@click.option("--t-end", type=float, default=None, help="Simulated time [s].")
@click.option("--radius2", type=float, default=None,
              help="Radius R2 [m] of the second particle of every set (default: R; a radius2 column wins).")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@_MATERIALS_OPTION
@user_errors
def batch(config: Path, table: Path, output: Path, formulation, t_end, radius2, engine_path, materials_file) -> None:
    """Simulate every parameter set of TABLE (CSV: fluidity, separation_distance, radius, radius2) in few launches."""
    from sinterflow.batch import read_parameter_table, run_table
    from sinterflow.config import check_run, load_config
    from sinterflow.engine.profile import find_engine

    _check_options(t_end=t_end, radius2=radius2)
    cfg = load_config(_config_path(config), materials_file=materials_file, need_data=False)
    if cfg.packing is not None:
        from sinterflow.errors import ConfigError

        raise ConfigError("batch runs parameter sets of a pair; this config gives a particle set.", path=cfg.path,
                          field="particles", fix="use `sinterflow simulate` for particle sets, or a pair config.")
    rows = read_parameter_table(table)
    for number, row in enumerate(rows, start=2):
        row_params = {"radius2": radius2, **row} if radius2 is not None else row
        check_run(cfg.pair(formulation=formulation, **row_params), t_end or cfg.t_end, cfg.output_interval,
                  where=f"{table}, row {number}", path=cfg.path)
    _check_output(output, create=True)
    found = find_engine(engine_path)
    with claimed(output, "batch", ("batch.json", "curves.csv", "engine"), ("batch.json", "curves.csv"),
                 signature=("batch.json", "engine")):
        summary = run_table(cfg, rows, output, formulation=formulation, t_end=t_end, engine=found, radius2=radius2)
    click.echo(f"{output}: {len(rows)} parameter sets in {summary['engine_launches']} engine launch(es), "
               f"{summary['wall_time_s']:.2f} s")


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True, help="Directory for the results.")
@click.option("--formulation", type=click.Choice(["reference", "consistent"]), default=None,
              help="Rate formulation (default: the config's, normally consistent).")
@click.option("--jobs", "-j", type=int, default=None, help="Local processes (default: all cores).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              help="Where samples run: local processes or a Dask distributed cluster.")
@click.option("--scheduler", default=None, help="Dask scheduler address, e.g. tcp://127.0.0.1:8786.")
@click.option("--resume", is_flag=True, help="Continue an interrupted calibration in OUTPUT.")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@click.option("--quiet", is_flag=True, help="No progress display.")
@click.option("--num-samples", type=int, default=None, help="Override calibration.num_samples.")
@click.option("--max-iterations", type=int, default=None, help="Override calibration.max_iterations.")
@click.option("--restart-if-changed", is_flag=True,
              help="With --resume: start afresh instead of refusing when the config or engine changed.")
@click.option("--figure-format", "figure_formats", type=click.Choice(["pdf", "svg"]), multiple=True,
              help="Also write the final figures in this format (PNG always); repeatable.")
@click.option("--log-log", is_flag=True, help="Also write prediction_loglog.png (t^(1/7) and t^(1/2) as slopes).")
@click.option("--iteration-figures", is_flag=True,
              help="Also draw each iteration's parameters.png and ensemble.png (about 1 s of CPU per iteration).")
@_MATERIALS_OPTION
@user_errors
def calibrate(config: Path, output: Path, formulation, jobs, executor, scheduler, resume, engine_path,
              quiet, num_samples, max_iterations, restart_if_changed, figure_formats, log_log, iteration_figures,
              materials_file) -> None:
    """Calibrate δc and C1 against the measured curve(s) of CONFIG with the iterative Bayesian filter."""
    from sinterflow.calibration.loop import Calibration, Progress
    from sinterflow.config import load_config
    from sinterflow.engine.profile import find_engine
    from sinterflow.executors import default_jobs, make_executor

    if jobs is not None and jobs < 1:
        from sinterflow.errors import ConfigError

        raise ConfigError(f"must be at least 1, got {jobs}.", field="--jobs", fix="give --jobs 1 or more.")
    cfg = load_config(_config_path(config), materials_file=materials_file)
    _check_calibration_runs(cfg, formulation)
    _check_output(output, create=False)
    found = find_engine(engine_path)
    pool = make_executor(executor, jobs=jobs or default_jobs(), scheduler=scheduler)
    try:
        cal = Calibration(cfg, output, formulation=formulation, executor=pool, engine=found, resume=resume,
                          progress=Progress(enabled=not quiet), num_samples=num_samples,
                          max_iterations=max_iterations, restart_if_changed=restart_if_changed,
                          figure_formats=figure_formats, log_log=log_log, iteration_plots=iteration_figures)
        result = cal.run()
    finally:
        pool.close()
    params = ", ".join(f"{n} = {v['mean']:.4g} ± {v['cv_percent']:.2g} % (90 %: {v['q05']:.3g} to {v['q95']:.3g})"
                       for n, v in result["parameters"].items())
    rmse = ", ".join(f"{k}: {v:.4f}" for k, v in result["rmse"].items())
    noise = ", ".join(f"{k}: {v['std']:.3g}" for k, v in result["noise"].items() if v.get("std") is not None)
    state = "converged" if result["converged"] else "NOT CONVERGED (see the warning above)"
    click.echo(f"{output}: {params}; noise std {noise}; RMSE {rmse}; {result['iterations']} iterations, {state}")


@main.command("fit-frenkel")
@click.argument("data", type=click.Path(path_type=Path), required=False)
@click.option("--radius", type=float, default=None, help="Particle radius R [m] (default: the data file header).")
@click.option("--material", default=None,
              help="Material for γ and the paper's η (default: the data file's '# material:' header).")
@_MATERIALS_OPTION
@click.option("--surface-tension", type=float, default=None, help="γ [N/m] instead of the material's.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Fit every measured curve of a config instead of DATA.")
@click.option("--method", type=click.Choice(["least_squares", "max_overlap", "both"]), default="least_squares",
              show_default=True, help="Fit method; 'both' (with --config) records both.")
@click.option("--output", "-o", type=click.Path(path_type=Path), default=None, help="Write the fits as JSON.")
@user_errors
def fit_frenkel(data, radius, material, surface_tension, config_path, method, output, materials_file) -> None:
    """Fit the viscosity η of the original and the modified Frenkel models to a measured curve (spec §6).

    DATA is a CSV file, or the file name of a shipped measured curve (data/neck_growth/, see its INDEX.md).
    """
    from sinterflow import materials
    from sinterflow.baselines import fit_frenkel as fit_one
    from sinterflow.baselines import fit_frenkel_for_config
    from sinterflow.config import read_curve
    from sinterflow.errors import ConfigError

    if config_path is not None:
        result = fit_frenkel_for_config(_config_path(config_path), method=method, materials_file=materials_file)
        fits = result["curves"]
        paper = result["paper_viscosity_Pa_s"]
    else:
        if data is None:
            raise ConfigError("needs a DATA file or --config.", field="DATA", fix="give a measured curve CSV.")
        _check_options(radius=radius)
        _check_positive("--surface-tension", surface_tension)
        if method == "both":
            raise ConfigError("'both' needs --config.", field="--method", fix="use least_squares or max_overlap.")
        from sinterflow.paths import shipped_curve

        data = shipped_curve(data)
        curve = read_curve(Path(data), radius=radius)
        name = material or curve.material
        known = materials.material_names(materials_file)
        if name is None and surface_tension is None:
            raise ConfigError("names no material in a '# material:' header line.", path=data, field="material",
                              fix=f"add '# material: NAME' ({', '.join(known)}) to the file, or pass --material NAME "
                                  "or --surface-tension.")
        if name is not None and name not in known:
            raise ConfigError(f"unknown material '{name}'.", path=data if material is None else None,
                              field="material" if material is None else "--material",
                              fix=f"use one of {', '.join(known)}, pass --materials FILE with it, or give "
                                  "--surface-tension.")
        gamma = surface_tension or materials.material(name, materials_file)["surface_tension"]
        fits = [fit_one(curve, gamma, method=method)]
        state = curve.state or "virgin"
        paper = (materials.frenkel_viscosity(name, state)
                 if name is not None and materials_file is None and surface_tension is None else None)
        result = {"material": name, "state": state, "paper_viscosity_Pa_s": paper, "curves": fits}
    for item in fits:
        click.echo(f"{item['label']} (R = {item['radius_m'] * 1e6:.4g} µm, {item['method']}):")
        for name, fit in item["fits"].items():
            label = fit.get("name", name)
            click.echo(f"  {label:34s} η = {fit['viscosity']:10.4g} Pa s   RMSE {fit['rmse']:.4f}")
    if paper is not None:
        click.echo(f"  {'paper':34s} η = {paper:10.4g} Pa s")
    if output is not None:
        from sinterflow.fileio import write_json

        if Path(output).is_dir():
            raise ConfigError("is a directory.", path=output, field="--output", fix="give a JSON file name.")
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        write_json(output, result)


@main.command()
@click.argument("calibration_dir", type=click.Path(path_type=Path))
@click.argument("data", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True)
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@click.option("--figure-format", "figure_formats", type=click.Choice(["pdf", "svg"]), multiple=True,
              help="Also write prediction.<fmt> (PNG always); repeatable.")
@click.option("--log-log", is_flag=True, help="Also write prediction_loglog.png.")
@click.option("--jobs", "-j", type=int, default=None,
              help="Local processes, one engine launch per curve (default: all cores).")
@user_errors
def predict(calibration_dir: Path, data, output: Path, engine_path, figure_formats, log_log, jobs) -> None:
    """Predict measured curves DATA from their radius alone: posterior-mean curve and 5/50/95 % bands."""
    from sinterflow.calibration.predict import load_calibration, predict_from_calibration
    from sinterflow.config import read_curve
    from sinterflow.engine.profile import find_engine
    from sinterflow.errors import ConfigError
    from sinterflow.executors import default_jobs

    if jobs is not None and jobs < 1:
        raise ConfigError(f"must be at least 1, got {jobs}.", field="--jobs", fix="give --jobs 1 or more.")
    load_calibration(calibration_dir)            # the one-paragraph error before any engine run
    for path in data:
        read_curve(Path(path))
    found = find_engine(engine_path)
    results = ("prediction.json", "prediction.csv", *(f"{stem}.{fmt}" for stem in ("prediction", "prediction_loglog")
                                                      for fmt in ("png", "pdf", "svg")))
    with claimed(output, "predict", (*results, "engine"), results, signature=("prediction.json", "engine")):
        summary = predict_from_calibration(calibration_dir, list(data), output, engine=found,
                                           figure_formats=figure_formats, log_log=log_log,
                                           jobs=jobs or default_jobs())
    for row in summary["curves"]:
        click.echo(f"{row['label']}: R = {row['radius_m'] * 1e6:.4g} µm, RMSE {row['rmse']:.4f}, "
                   f"{100 * row['inside_90_predictive']:.0f} % of {row['points']} points inside the 90 % "
                   f"predictive band ({100 * row['inside_90_credible']:.0f} % inside the credible band)")


@main.command()
@click.argument("paper_dir", type=click.Path(path_type=Path))
@user_errors
def report(paper_dir: Path) -> None:
    """Tables, figures and report.md of a `make paper` campaign directory."""
    from sinterflow.report import build_report

    path = build_report(paper_dir)
    click.echo(str(path))



@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True, help="Directory for the results.")
@click.option("--ranks", type=int, default=1, show_default=True,
              help="MPI ranks (> 1 runs the MPI engine of `sinterflow engine build --mpi`).")
@click.option("--resume", is_flag=True, help="Continue an interrupted bed run from its last restart file.")
@click.option("--from-calibration", "calibration_dir", type=click.Path(path_type=Path), default=None,
              help="Take δc and C1 (posterior mean) and the formulation from DIR/calibration.json.")
@click.option("--allow-engine-change", is_flag=True,
              help="With --from-calibration: use the parameters even if they were calibrated with another contact "
                   "law (engine); recorded in summary.json.")
@click.option("--emit-job", "emit_job", type=click.Choice(["slurm", "pbs"]), default=None,
              help="Write a cluster job script for this bed into OUTPUT instead of running it.")
@click.option("--figure-format", "figure_formats", type=click.Choice(["pdf", "svg"]), multiple=True,
              help="Also write the figures in this format (PNG always; repeatable).")
@click.option("--timeout", type=float, default=None, help="Engine time-out per stage [s].")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@_MATERIALS_OPTION
@user_errors
def bed(config: Path, output: Path, ranks: int, resume: bool, calibration_dir: Path | None,
        allow_engine_change: bool, emit_job: str | None,
        figure_formats: tuple[str, ...], timeout: float | None, engine_path: str | None, materials_file) -> None:
    """Deposit a powder layer by gravity on a build plate and sinter it (bed.csv, summary.json, figures).

    CONFIG is a YAML file with a `bed:` section, or the name of a shipped config (e.g. pa12_layer).
    """
    from sinterflow.bed.plan import make_plan
    from sinterflow.config import load_config
    from sinterflow.engine.profile import find_engine
    from sinterflow.errors import ConfigError

    if ranks < 1:
        raise ConfigError(f"must be at least 1, got {ranks}.", field="--ranks", fix="give --ranks 1 or more.")
    cfg = load_config(_config_path(config), materials_file=materials_file, need_data=False)
    if cfg.bed is None:
        raise ConfigError("has no bed: section.", path=cfg.path, field="bed",
                          fix="add a bed: section (see configs/pa12_layer.yaml), or use `sinterflow simulate`.")
    overrides: dict = {}
    calibration_note = None
    if calibration_dir is not None:
        from sinterflow.bed.calibrated import calibrated_parameters

        overrides, calibration_note = calibrated_parameters(calibration_dir)
    plan = make_plan(cfg, **overrides)
    from sinterflow.bed.pipeline import RESULT_NAMES, run_bed
    from sinterflow.bed.run import DEPOSIT_DIR, PLAN_NAME, SINTER_DIR
    from sinterflow.decks import bed as bed_deck

    own = (*RESULT_NAMES, DEPOSIT_DIR, SINTER_DIR, PLAN_NAME, bed_deck.RESTART_DIR, bed_deck.SETTLED_DATA,
           "job.slurm", "job.pbs")
    if emit_job is not None:
        from sinterflow.bed.jobs import emit_bed_job

        _check_output(output, create=True)
        with claimed(output, "bed", own):
            script = emit_bed_job(emit_job, config=cfg.path, output_dir=output, ranks=ranks,
                                  particles=len(plan.radii), steps=plan.total_steps)
        click.echo(f"{script}: `sinterflow bed` on {ranks} rank(s) for {len(plan.radii)} particles, "
                   f"{plan.total_steps} steps (the wall time asked for is an estimate from the measured rate)")
        return
    found = find_engine(engine_path, mpi=ranks > 1)
    if calibration_note is not None:
        from sinterflow.bed.calibrated import check_engine

        calibration_note["engine_check"] = check_engine(calibration_note, found, allow_change=allow_engine_change)
        if calibration_note["engine_check"]["allowed_change"]:
            click.echo(f"Warning: {calibration_dir} was calibrated with another engine "
                       f"({calibration_note['engine_check']['detail']}); --allow-engine-change uses its parameters "
                       "anyway.", err=True)
    _check_output(output, create=True)
    with claimed(output, "bed", own):
        if not resume and any((output / name).exists() for name in (PLAN_NAME, DEPOSIT_DIR, SINTER_DIR)):
            raise ConfigError(f"{output} already holds a bed run.", field="--output",
                              fix="add --resume to continue it, or choose a new --output.")
        raw = dict(cfg.raw)
        if calibration_note is not None:
            raw["from_calibration"] = calibration_note
        summary = run_bed(plan, output, found, cfg_raw=raw, config_file=str(cfg.path), ranks=ranks,
                          timeout_s=timeout or cfg.timeout_s, resume=resume, figure_formats=("png", *figure_formats))
    click.echo(f"{output}: {summary['particles']} particles, packing fraction {summary['settled_packing_fraction']:.4f}"
               f" settled -> {summary['final_packing_fraction']:.4f} at t = {summary['t_end_s']:.4g} s, shrinkage "
               f"{100 * summary['final_linear_shrinkage']:.3g} %, mean a/R {summary['final_neck_ratio_mean']:.4f}, "
               f"{summary['wall_time_s']:.1f} s on {ranks} rank(s)")
    ensemble = summary.get("realisations")
    if ensemble:
        phi = ensemble["final"]["packing_fraction"]
        click.echo(f"{output}: {phi['n']} realisations of the settled layer: final packing fraction "
                   f"{phi['mean']:.4f} ± {phi['se']:.2g} (standard error; spread sd {phi['sd']:.2g}), "
                   f"in realisations.csv")


if __name__ == "__main__":
    main()

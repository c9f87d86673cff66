"""Command line: parses arguments and hands over to the library."""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

import click

from sinterflow.errors import SinterflowError


def user_errors(func):
    """Print a SinterflowError as one paragraph and exit with its code, without a traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except SinterflowError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("Interrupted; everything already computed is kept on disk.", err=True)
            sys.exit(130)

    return wrapper


@click.group()
@click.version_option(package_name="sinterflow")
def main() -> None:
    """sinterflow: DEM sintering of polymer particle pairs on LIGGGHTS, and its Bayesian calibration."""


@main.group()
def engine() -> None:
    """Build and inspect the LIGGGHTS engine with the sintering contact model."""


@engine.command("build")
@click.option("--source", type=click.Path(path_type=Path), default=None,
              help="An already downloaded liggghts orig tarball or an unpacked LIGGGHTS tree (offline machines).")
@click.option("--jobs", "-j", type=int, default=None, help="Parallel compile jobs (default: all cores).")
@click.option("--force", is_flag=True, help="Rebuild even if the cached engine is up to date.")
@user_errors
def engine_build(source: Path | None, jobs: int | None, force: bool) -> None:
    """Obtain LIGGGHTS 3.8.0 from Debian's source package, add the sintering model, compile and cache it."""
    from sinterflow.engine.build import build_engine

    manifest = build_engine(source, jobs=jobs, force=force)
    click.echo(manifest["path"])


@engine.command("info")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary to use instead of the cached one.")
@user_errors
def engine_info(as_json: bool, engine_path: str | None) -> None:
    """Show the engine that sinterflow will run."""
    from sinterflow.engine.profile import find_engine

    found = find_engine(engine_path).to_dict()
    if as_json:
        click.echo(json.dumps(found, indent=2))
    else:
        for key, value in found.items():
            click.echo(f"{key}: {value}")


def _overrides(radius, fluidity, separation_distance, formulation) -> dict:
    return {"radius": radius, "fluidity": fluidity, "separation_distance": separation_distance,
            "formulation": formulation}


def _check_positive(name: str, value: float | None) -> None:
    from sinterflow.errors import ConfigError

    if value is not None and not value > 0:
        raise ConfigError(f"must be positive, got {value}.", field=name, fix=f"give {name} > 0 in SI units.")


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True, help="Directory for the results.")
@click.option("--radius", type=float, default=None, help="Particle radius R [m].")
@click.option("--fluidity", type=float, default=None, help="Fluidity C1 [1/(Pa s)].")
@click.option("--separation-distance", type=float, default=None, help="Separation distance δc [m].")
@click.option("--formulation", type=click.Choice(["reference", "consistent"]), default=None,
              help="Rate formulation of the contact law (spec section 3).")
@click.option("--t-end", type=float, default=None, help="Simulated time [s].")
@click.option("--timeout", type=float, default=None, help="Engine time-out [s].")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@user_errors
def simulate(config: Path, output: Path, radius, fluidity, separation_distance, formulation, t_end, timeout,
             engine_path) -> None:
    """Simulate one particle pair and write curve.csv, summary.json and curve.png to OUTPUT."""
    from sinterflow.config import load_config
    from sinterflow.engine.profile import find_engine
    from sinterflow.simulate import simulate_to_dir

    for name, value in (("--radius", radius), ("--fluidity", fluidity),
                        ("--separation-distance", separation_distance), ("--t-end", t_end),
                        ("--timeout", timeout)):
        _check_positive(name, value)
    cfg = load_config(config)
    params = cfg.pair(**_overrides(radius, fluidity, separation_distance, formulation))
    found = find_engine(engine_path)
    _, summary = simulate_to_dir(params, output, t_end=t_end or cfg.t_end, output_interval=cfg.output_interval,
                                 engine=found, timeout_s=timeout or cfg.timeout_s,
                                 config={"file": str(cfg.path), "content": cfg.raw})
    def fmt(v):
        return "not reached" if v is None else f"{v:.4g} s"

    click.echo(f"{output}: final a/R = {summary['final_neck_ratio']:.4f}, t_vis = {fmt(summary['t_vis_s'])}, "
               f"a/R = 1 at {fmt(summary['t_neck_ratio_1_s'])}, {summary['engine_steps']} steps in "
               f"{summary['wall_time_s']:.2f} s")


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.argument("table", type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True, help="Directory for the results.")
@click.option("--formulation", type=click.Choice(["reference", "consistent"]), default=None)
@click.option("--t-end", type=float, default=None, help="Simulated time [s].")
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@user_errors
def batch(config: Path, table: Path, output: Path, formulation, t_end, engine_path) -> None:
    """Simulate every parameter set of TABLE (CSV: fluidity, separation_distance, radius) in few engine launches."""
    from sinterflow.batch import read_parameter_table, run_table
    from sinterflow.config import load_config
    from sinterflow.engine.profile import find_engine

    _check_positive("--t-end", t_end)
    cfg = load_config(config)
    rows = read_parameter_table(table)
    summary = run_table(cfg, rows, output, formulation=formulation, t_end=t_end, engine=find_engine(engine_path))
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
@user_errors
def calibrate(config: Path, output: Path, formulation, jobs, executor, scheduler, resume, engine_path,
              quiet, num_samples, max_iterations, restart_if_changed, figure_formats, log_log) -> None:
    """Calibrate δc and C1 against the measured curve(s) of CONFIG with the iterative Bayesian filter."""
    from sinterflow.calibration.loop import Calibration, Progress
    from sinterflow.config import load_config
    from sinterflow.engine.profile import find_engine
    from sinterflow.executors import default_jobs, make_executor

    if jobs is not None and jobs < 1:
        from sinterflow.errors import ConfigError

        raise ConfigError(f"must be at least 1, got {jobs}.", field="--jobs", fix="give --jobs 1 or more.")
    cfg = load_config(config)
    found = find_engine(engine_path)
    pool = make_executor(executor, jobs=jobs or default_jobs(), scheduler=scheduler)
    try:
        cal = Calibration(cfg, output, formulation=formulation, executor=pool, engine=found, resume=resume,
                          progress=Progress(enabled=not quiet), num_samples=num_samples,
                          max_iterations=max_iterations, restart_if_changed=restart_if_changed,
                          figure_formats=figure_formats, log_log=log_log)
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
@click.option("--material", default="PA12", show_default=True, help="Material of data/materials.yaml (for γ).")
@click.option("--surface-tension", type=float, default=None, help="γ [N/m] instead of the material's.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Fit every measured curve of a config instead of DATA.")
@click.option("--method", type=click.Choice(["least_squares", "max_overlap", "both"]), default="least_squares",
              show_default=True, help="Fit method; 'both' (with --config) records both.")
@click.option("--output", "-o", type=click.Path(path_type=Path), default=None, help="Write the fits as JSON.")
@user_errors
def fit_frenkel(data, radius, material, surface_tension, config_path, method, output) -> None:
    """Fit the viscosity η of the original and the modified Frenkel models to a measured curve (spec §6)."""
    from sinterflow import materials
    from sinterflow.baselines import fit_frenkel as fit_one
    from sinterflow.baselines import fit_frenkel_for_config
    from sinterflow.config import read_curve
    from sinterflow.errors import ConfigError

    if config_path is not None:
        result = fit_frenkel_for_config(config_path, method=method)
        fits = result["curves"]
        paper = result["paper_viscosity_Pa_s"]
    else:
        if data is None:
            raise ConfigError("needs a DATA file or --config.", field="DATA", fix="give a measured curve CSV.")
        _check_positive("--radius", radius)
        _check_positive("--surface-tension", surface_tension)
        if method == "both":
            raise ConfigError("'both' needs --config.", field="--method", fix="use least_squares or max_overlap.")
        gamma = surface_tension or materials.material(material)["surface_tension"]
        fits = [fit_one(read_curve(data, radius=radius), gamma, method=method)]
        paper = materials.frenkel_viscosity(material)
        result = {"material": material, "paper_viscosity_Pa_s": paper, "curves": fits}
    for item in fits:
        click.echo(f"{item['label']} (R = {item['radius_m'] * 1e6:.4g} µm, {item['method']}):")
        for name, fit in item["fits"].items():
            click.echo(f"  {name:18s} η = {fit['viscosity']:10.4g} Pa s   RMSE {fit['rmse']:.4f}")
    if paper is not None:
        click.echo(f"  paper              η = {paper:10.4g} Pa s")
    if output is not None:
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        Path(output).write_text(json.dumps(result, indent=2) + "\n")


@main.command()
@click.argument("calibration_dir", type=click.Path(path_type=Path))
@click.argument("data", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--output", "-o", type=click.Path(path_type=Path), required=True)
@click.option("--engine", "engine_path", default=None, help="A LIGGGHTS binary instead of the cached build.")
@click.option("--figure-format", "figure_formats", type=click.Choice(["pdf", "svg"]), multiple=True,
              help="Also write prediction.<fmt> (PNG always); repeatable.")
@click.option("--log-log", is_flag=True, help="Also write prediction_loglog.png.")
@user_errors
def predict(calibration_dir: Path, data, output: Path, engine_path, figure_formats, log_log) -> None:
    """Predict measured curves DATA from their radius alone: posterior-mean curve and 5/50/95 % bands."""
    from sinterflow.calibration.predict import load_calibration, predict_from_calibration
    from sinterflow.config import read_curve
    from sinterflow.engine.profile import find_engine

    load_calibration(calibration_dir)            # the one-paragraph error before any engine run
    for path in data:
        read_curve(Path(path))
    summary = predict_from_calibration(calibration_dir, list(data), output, engine=find_engine(engine_path),
                                       figure_formats=figure_formats, log_log=log_log)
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


if __name__ == "__main__":
    main()

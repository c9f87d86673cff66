"""Pair simulations on the engine: one deck for many parameter sets, parsed into neck-growth curves.

`simulate_many` is the batch API: parameter sets that share a time grid run as independent pairs
in one deck (one engine launch), each pair with its own atom type and its own parameters; the
pairs never touch, so each curve is bitwise the curve of a run on its own.
"""

from __future__ import annotations

import importlib
import json
import math
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import jinja2
import numpy as np

from sinterflow.engine.dump import read_local_dump
from sinterflow.engine.profile import Engine, find_engine
from sinterflow.engine.run import LOG_NAME, run_deck
from sinterflow.errors import EngineError
from sinterflow.fileio import atomic_write_text
from sinterflow.paths import TEMPLATES_DIR
from sinterflow.physics.parameters import PairParameters, time_grid

DECK_TEMPLATE = "pairs.in.j2"
DECK_NAME = "in.pairs"
DUMP_NAME = "contacts.dump"
INITIAL_OVERLAP = 1e-5  # centres at +-(1 - 1e-5) R (spec 4)
MERGED_FRACTION = 1.0 - 1e-6  # full merging: delta_p >= (1 - 1e-6) delta_f


@dataclass
class Curve:
    """A simulated neck-growth curve of one pair (SI units)."""

    params: PairParameters
    time_s: np.ndarray
    neck_ratio: np.ndarray          # a/R
    regime: np.ndarray              # 1 adhesive, 2 visco-elastic, 3 viscous
    plastic_overlap: np.ndarray     # delta_p [m]
    normal_force: np.ndarray        # f_n = f_e - gamma_n v_n [N] (without the constant adhesion)
    overlap: np.ndarray             # delta [m]
    in_contact: np.ndarray
    dt: float
    steps: int
    info: dict = field(default_factory=dict)

    @property
    def contact_radius(self) -> np.ndarray:
        """a [m]."""
        return self.neck_ratio * self.params.radius

    @property
    def sintering_stress(self) -> np.ndarray:
        """sigma_t = k_s gamma with k_s = 2R / a^2 [Pa] (paper eq. 19); NaN without contact."""
        a = self.contact_radius
        with np.errstate(divide="ignore"):
            return np.where(a > 0, self.params.surface_tension * 2.0 * self.params.radius / np.where(a > 0, a, 1.0)**2,
                            np.nan)

    @property
    def fluid_limit_overlap(self) -> float:
        """delta_f [m] (spec 2 step 1)."""
        p = self.params
        k2 = p.unloading_ratio
        factor = k2 / (k2 - 1.0) if p.fluid_limit == "reference" else 1.0
        return factor * p.plasticity_depth * p.radius

    def regime_thresholds(self) -> dict[int, float]:
        """a/R at which regimes 2 and 3 begin (spec 3a: rho = 2 a/R for equal spheres; spec 3b: a0, a_vis)."""
        p = self.params
        r_star = p.radius / 2.0
        if p.formulation == "reference":
            rho0 = (9.0 * math.pi * p.compliance * p.surface_tension / r_star) ** (1.0 / 3.0)
            rho_vis = (63.0 * math.pi**3) ** 0.2 * (p.separation_distance / (4.0 * r_star)) ** 0.4
            return {2: rho0 / 2.0, 3: rho_vis / 2.0}
        from sinterflow.physics import analytic

        a0 = analytic.jkr_neck_ratio(p.radius, p.compliance, p.surface_tension)
        _, a_vis = analytic.viscous_transition(p.radius, p.fluidity, p.separation_distance, p.surface_tension)
        return {2: a0, 3: max(a_vis, a0)}

    def characteristic_times(self) -> dict:
        """Regime-change times, the time a/R reaches 1.0, full merging and the plateau (spec 5)."""
        t, y, regime = self.time_s, self.neck_ratio, self.regime
        out: dict = {"time_resolution_s": float(t[1] - t[0]) if len(t) > 1 else None}
        # The regime changes happen at known neck ratios (spec 3): locate them between outputs by
        # interpolating a/R, and keep the first output in each regime as well.
        thresholds = self.regime_thresholds()
        for name, r in (("t_viscoelastic", 2), ("t_vis", 3)):
            hits = np.nonzero(regime >= r)[0]
            out[f"{name}_first_output_s"] = float(t[hits[0]]) if len(hits) else None
            out[f"{name}_s"] = regime_start_time(t, y, thresholds[r]) if len(hits) else None
        out["neck_ratio_at_t_vis"] = thresholds[3] if out["t_vis_s"] is not None else None
        out["t_neck_ratio_1_s"] = crossing_time(t, y, 1.0)
        merged = np.nonzero(self.plastic_overlap >= MERGED_FRACTION * self.fluid_limit_overlap)[0]
        out["t_full_merging_s"] = float(t[merged[0]]) if len(merged) else None
        out["final_neck_ratio"] = float(y[-1])
        out["max_neck_ratio"] = float(np.max(y))
        return out


def regime_start_time(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """When y reaches a regime's starting level: the previous regime's power law a ~ t^n, fitted on the two
    outputs before the crossing, extrapolated to the level (exact while that regime holds)."""
    above = np.nonzero(y >= level)[0]
    if not len(above):
        return None
    k = above[0]
    if k >= 3 and y[k - 2] > 0 and y[k - 1] > y[k - 2]:
        exponent = math.log(y[k - 1] / y[k - 2]) / math.log(t[k - 1] / t[k - 2])
        estimate = t[k - 1] * (level / y[k - 1]) ** (1.0 / exponent)
        return float(min(max(estimate, t[k - 1]), t[k]))
    return crossing_time(t, y, level)


def crossing_time(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First time y reaches level, interpolated between outputs (log-log where possible), or None."""
    above = np.nonzero(y >= level)[0]
    if not len(above):
        return None
    k = above[0]
    if k == 0:
        return float(t[0])
    if t[k - 1] > 0 and y[k - 1] > 0:
        # log-log interpolation: exact for the power laws a ~ t^(1/7) and a ~ t^(1/2) of stages 2 and 3
        fraction = math.log(level / y[k - 1]) / math.log(y[k] / y[k - 1])
        return float(t[k - 1] * (t[k] / t[k - 1]) ** fraction)
    return float(t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1]))


_ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES_DIR)), undefined=jinja2.StrictUndefined,
                          keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)

# Deck property name -> how to get it from PairParameters (all peratomtypepair).
PROPERTIES = (
    ("sinterLoadingStiffness", lambda p: p.loading_stiffness),
    ("sinterUnloadingRatio", lambda p: p.unloading_ratio),
    ("sinterCohesionRatio", lambda p: p.cohesion_ratio),
    ("sinterPlasticityDepth", lambda p: p.plasticity_depth),
    ("sinterDamping", lambda p: p.damping),
    ("sinterAdhesion", lambda p: p.adhesion),
    ("sinterSurfaceTension", lambda p: p.surface_tension),
    ("sinterCompliance", lambda p: p.compliance),
    ("sinterFluidity", lambda p: p.fluidity),
    ("sinterSeparationDistance", lambda p: p.separation_distance),
    ("sinterFormulation", lambda p: 1.0 if p.formulation == "consistent" else 0.0),
    ("sinterFluidLimit", lambda p: 1.0 if p.fluid_limit == "reference" else 0.0),
)


def render_deck(pairs: list[PairParameters], *, dt: float, steps_per_output: int, outputs: int,
                liggghts_version: str = "3.8.0") -> str:
    """The LIGGGHTS input deck for independent pairs sharing one time step."""
    r_max = max(p.radius for p in pairs)
    spacing = 4.0 * r_max
    properties = []
    n = len(pairs)
    for name, get in PROPERTIES:
        values = [get(p) for p in pairs]
        matrix = " ".join("%.17g" % values[min(i, j)] for i in range(n) for j in range(n))
        properties.append({"name": name, "matrix": matrix})
    margin = 3.0 * r_max
    steps = steps_per_output * outputs
    context = {
        "pairs": [{"radius": p.radius, "density": p.density, "half_gap": (1.0 - INITIAL_OVERLAP) * p.radius,
                   "y": k * spacing} for k, p in enumerate(pairs)],
        "spacing": spacing,
        "box": {"xlo": "%.17g" % -margin, "xhi": "%.17g" % margin, "ylo": "%.17g" % -margin,
                "yhi": "%.17g" % ((n - 1) * spacing + margin), "zlo": "%.17g" % -margin, "zhi": "%.17g" % margin},
        "skin": 0.1 * min(p.radius for p in pairs),
        "properties": properties,
        "dt": dt,
        "steps_per_output": steps_per_output,
        "steps": steps,
        "thermo_every": max(steps_per_output, steps_per_output * max(1, outputs // 10)),
        "dump_file": DUMP_NAME,
        "liggghts_version": liggghts_version,
    }
    try:
        return _ENV.get_template(DECK_TEMPLATE).render(**context)
    except jinja2.UndefinedError as exc:
        raise EngineError(f"The deck template {TEMPLATES_DIR / DECK_TEMPLATE} uses an undefined variable ({exc}).",
                          fix="correct the template.") from exc


def _group_key(p: PairParameters, t_end: float, output_interval: float) -> tuple:
    dt, per_output, outputs = time_grid(p, t_end, output_interval)
    return (dt, per_output, outputs)


def simulate_many(param_sets: list[PairParameters], *, t_end: float, output_interval: float,
                  run_dir: str | Path | None = None, engine: Engine | None = None,
                  timeout_s: float = 600.0) -> list[Curve]:
    """Simulate every parameter set; sets sharing a time grid run in one engine launch."""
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
        dt, per_output, outputs = key
        group_dir = base if len(groups) == 1 else base / f"group_{g:03d}"
        group_dir.mkdir(parents=True, exist_ok=True)
        pairs = [param_sets[i] for i in members]
        (group_dir / DECK_NAME).write_text(render_deck(pairs, dt=dt, steps_per_output=per_output,
                                                       outputs=outputs,
                                                       liggghts_version=engine.liggghts_version))
        result = run_deck(engine, group_dir, DECK_NAME, timeout_s=timeout_s, outputs=(DUMP_NAME,))
        data = read_local_dump(group_dir / DUMP_NAME, len(pairs), outputs + 1)
        # output k is step k * per_output, i.e. time k * output_interval (exact multiples of the interval)
        if not np.array_equal(data["step"], np.arange(outputs + 1) * per_output):
            raise EngineError("The engine's dump steps are not the expected output steps.", run_dir=group_dir,
                              fix="read the deck and the dump in that directory.")
        times = np.arange(outputs + 1) * output_interval
        for local, index in enumerate(members):
            p = pairs[local]
            values = {name: data[name][local] for name in ("plastic_overlap", "regime", "normal_force", "overlap")}
            contact = data["in_contact"][local]
            bad = [name for name, v in values.items() if not np.all(np.isfinite(v))]
            if bad:
                raise EngineError(f"The engine wrote non-finite values ({', '.join(bad)}) for pair {local + 1} "
                                  f"(fluidity {p.fluidity:g}, separation_distance {p.separation_distance:g} m).",
                                  run_dir=group_dir, fix="check these parameters; a much smaller time step "
                                  "fraction may be needed for extreme values.")
            overlap = np.where(contact, values["overlap"], 0.0)
            regime = np.where(contact, np.maximum(values["regime"], 1.0), 0.0).astype(int)
            curves[index] = Curve(
                params=p, time_s=times, neck_ratio=np.sqrt(np.maximum(overlap, 0.0) / p.radius), regime=regime,
                plastic_overlap=values["plastic_overlap"], normal_force=values["normal_force"], overlap=overlap,
                in_contact=contact, dt=dt, steps=per_output * outputs,
                info={"engine_hash": engine.hash, "engine_path": engine.path, "pairs_in_launch": len(pairs),
                      "launch_wall_time_s": result.wall_time_s, "run_dir": str(group_dir)},
            )
    if temporary:
        shutil.rmtree(base, ignore_errors=True)
    return curves  # type: ignore[return-value]


CURVE_COLUMNS = (
    ("time_s", "s"), ("a_over_R", "1"), ("regime", "1"), ("plastic_overlap_m", "m"), ("normal_force_N", "N"),
    ("sintering_stress_Pa", "Pa"), ("overlap_m", "m"),
)


def write_curve_csv(curve: Curve, path: Path) -> None:
    """curve.csv: one row per output time, SI units in the '#' header lines."""
    columns = np.column_stack([curve.time_s, curve.neck_ratio, curve.regime, curve.plastic_overlap,
                               curve.normal_force, curve.sintering_stress, curve.overlap])
    header = ["# sinterflow simulated neck growth of two equal spheres",
              "# units: " + ", ".join(f"{name} [{unit}]" for name, unit in CURVE_COLUMNS),
              "# regime: 1 adhesive (JKR), 2 visco-elastic, 3 viscous; normal_force_N is f_n = f_e - gamma_n v_n",
              f"# radius_m: {curve.params.radius!r}  formulation: {curve.params.formulation}",
              ",".join(name for name, _ in CURVE_COLUMNS)]
    rows = [",".join(f"{v:.10g}" if j != 2 else f"{int(v)}" for j, v in enumerate(row)) for row in columns]
    atomic_write_text(path, "\n".join(header + rows) + "\n")


def simulate_to_dir(params: PairParameters, output_dir: str | Path, *, t_end: float, output_interval: float,
                    engine: Engine | None = None, timeout_s: float = 600.0, config: dict | None = None,
                    plot: bool = True) -> tuple[Curve, dict]:
    """Run one pair in output_dir and leave curve.csv, summary.json, curve.png, the deck and the log."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    engine = engine or find_engine()
    started = time.perf_counter()
    loader = None
    if plot:
        # importing matplotlib costs about as much as the engine run: do it while the engine works
        loader = threading.Thread(target=importlib.import_module, args=("sinterflow.plots",), daemon=True)
        loader.start()
    curve = simulate_many([params], t_end=t_end, output_interval=output_interval, run_dir=output_dir,
                          engine=engine, timeout_s=timeout_s)[0]
    wall = time.perf_counter() - started
    write_curve_csv(curve, output_dir / "curve.csv")
    summary = {
        "units": "SI (m, s, kg, N, Pa); neck ratio a/R dimensionless",
        **curve.characteristic_times(),
        "parameters": params.to_dict(),
        "derived": {"mass_kg": params.mass, "collision_time_s": params.collision_time,
                    "fluid_limit_overlap_m": curve.fluid_limit_overlap,
                    "compliance_definition": "C0 = 1/(2E) (paper Table 2)"},
        "t_end_s": float(curve.time_s[-1]),
        "t_end_requested_s": t_end,
        "output_interval_s": output_interval,
        "timestep_s": curve.dt,
        "engine_steps": curve.steps,
        "engine": engine.to_dict(),
        "engine_hash": engine.hash,
        "wall_time_s": wall,
        "engine_wall_time_s": curve.info["launch_wall_time_s"],
        "files": {"curve": "curve.csv", "deck": DECK_NAME, "log": LOG_NAME, "plot": "curve.png" if plot else None},
    }
    if config is not None:
        summary["config"] = config
    atomic_write_text(output_dir / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
    if plot:
        loader.join()
        from sinterflow.plots import plot_curve

        plot_curve(curve, output_dir / "curve.png", times=summary)
    return curve, summary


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

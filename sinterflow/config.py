"""YAML configuration → validated, typed objects.  Errors name the file, the line, the field and the fix.

The config is validated once, here; everything below trusts it.  Every scalar key is declared once in KEYS
(name, type, default, bounds, unit, description): the table drives the parser, the dataclass defaults and the
README's key list (tests/test_errors.py checks the README against `keys_markdown()`).  Adding a key is one
line in KEYS plus the line that reads it.  Parameter names follow GrainLearning where its users know them
(num_samples, param_min, param_max, ess_target, sigma_tol).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sinterflow import materials
from sinterflow.errors import ConfigError
from sinterflow.physics.analytic import FULL_COALESCENCE_NECK_RATIO
from sinterflow.physics.parameters import FLUID_LIMITS, FORMULATIONS, PairParameters, make_pair_parameters
from sinterflow.yamlnodes import Node, finite_float, load_yaml, read_text

__all__ = ["KEYS", "Key", "Node", "Section", "Config", "CalibrationSettings", "DataSet", "ParameterBox",
           "load_config", "load_yaml", "read_curve", "check_option", "check_run", "keys_markdown", "default"]

CALIBRATED_PARAMETERS = ("separation_distance", "fluidity")
PARAMETER_UNITS = {"separation_distance": "m", "fluidity": "1/(Pa s)", "activation_energy": "J/mol",
                   "wlf_c1": "1", "wlf_c2": "K", "cooling_time": "s", "heat_transfer_coefficient": "W/(m^2 K)",
                   "absorbed_energy": "J", "pulse_duration": "s"}
"""Every parameter a calibration may vary, with its SI unit: δc and C1, and the temperature dependence."""
# Values from data/materials.yaml that a config's `contact:` block may override, with their SI unit.
SYSTEM_KEYS = {name: unit for name, (unit, _) in materials.SYSTEM_PROPERTIES.items()}
MATERIAL_KEYS = {"surface_tension": "N/m", "compliance": "1/Pa"}


# ----------------------------------------------------------------------------- the key table


@dataclass(frozen=True)
class Key:
    """One config key: dotted name, type, default, bounds [low, high] (open where flagged), unit, description."""

    name: str
    kind: str                       # number | integer | choice | boolean | string | block
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False          # value must be > low (else >= low)
    high_open: bool = False         # value must be < high (else <= high)
    choices: tuple[str, ...] = ()
    why: str = ""                   # why the bounds are what they are (said in the error)
    type_text: str = ""             # the type as the README shows it, when not derived from kind

    @property
    def leaf(self) -> str:
        """The key's name inside its section."""
        return self.name.rsplit(".", 1)[-1]

    def bounds_text(self) -> str:
        """The bounds as an interval, e.g. '(0, 3600]'."""
        if self.low is None and self.high is None:
            return ""
        def text(x: float) -> str:
            return str(x) if isinstance(x, int) else f"{x:g}"

        low = "-inf" if self.low is None else text(self.low)
        high = "inf" if self.high is None else text(self.high)
        opening = "(" if self.low_open or self.low is None else "["
        closing = ")" if self.high_open or self.high is None else "]"
        return f"{opening}{low}, {high}{closing}"

    def check(self, value: float, fail) -> None:
        """Raise fail(message, fix) when value is not finite or lies outside the bounds."""
        if not math.isfinite(value):
            fail(f"must be finite, got {value}.", f"give a finite value{' in ' + self.unit if self.unit else ''}.")
        below = self.low is not None and (value <= self.low if self.low_open else value < self.low)
        above = self.high is not None and (value >= self.high if self.high_open else value > self.high)
        if below or above:
            unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
            why = f" ({self.why})" if self.why else ""
            if self.low == 0 and self.low_open and self.high is None:
                fail(f"must be positive{unit and ' in' + unit}, got {value:g}.", "give a value > 0.")
            fail(f"{value:g}{unit} lies outside {self.bounds_text()}{unit}{why}.",
                 f"give a value in {self.bounds_text()}{unit}.")


# Bounds with their reasons.  Radius: polymer powders for powder-bed fusion are 10-150 µm; below 0.1 µm the
# JKR neck alone exceeds a/R ~ 0.15 and the DEM pair is no longer a powder pair; above 1 mm it is no powder.
_RADIUS_WHY = "a powder particle radius in m: 1e-7 (0.1 µm) to 1e-3 (1 mm)"
# t_end: the slowest shipped curve (PA12 second aged) reaches a/R = 1 at 13 s and every measured curve ends by
# 20 s; one hour is two orders beyond any curve's need and already ~1e8 engine steps for PA12.
# Temperatures in kelvin: polymers are processed between ~200 K and ~800 K; a value below 200 is most likely
# in °C, one above 1000 K would have decomposed any polymer.
_KELVIN_WHY = "a polymer's temperature in K: 200 to 1000 (°C + 273.15)"
_T_END_WHY = "one hour is two orders beyond any measured curve (all end by 20 s) and ~1e8 engine steps"
_DIAMETER_WHY = "a powder particle diameter in m: 2e-7 (0.2 µm) to 2e-3 (2 mm)"
MAX_ENGINE_STEPS = 2e8
"""A run needing more steps (t_end / Δt) is refused: about 5 min of engine time at ~1.5 µs per step."""
MASS_CONSERVATION_MARGIN = 0.999
"""With mass conservation, δf may reach this fraction of the doublet's largest overlap (physics.doublet)."""
MAX_DATA_NECK_RATIO = 1.2 * FULL_COALESCENCE_NECK_RATIO
"""A measured a/R above this (20 % above full coalescence, 2^(1/3)) is not a neck ratio (a/D? percent?)."""

KEYS: tuple[Key, ...] = (
    Key("description", "string", None, "free text"),
    Key("material", "block", None, "a material of data/materials.yaml, of the `materials` file, or an inline "
        "block {name, surface_tension, compliance, ...} each {value, unit, source}", type_text="name or mapping"),
    Key("materials", "string", None, "a materials file (same format as data/materials.yaml), relative to the "
        "config; `--materials FILE` overrides it"),
    Key("state", "string", "virgin", "virgin, aged1, aged2 (selects the paper's published values)"),
    Key("radius", "number", None, "particle radius R (default: the first measured curve's)", "m",
        low=1e-7, high=1e-3, why=_RADIUS_WHY),
    Key("radius2", "number", None, "radius R2 of the second particle of an unequal pair (default: equal spheres)",
        "m", low=1e-7, high=1e-3, why=_RADIUS_WHY),
    Key("particles", "string", None, "a CSV of particles (columns x, y, z, radius in m), relative to the config, "
        "instead of a pair"),
    Key("lattice", "block", None, "a generated lattice {type: sc or fcc, n: [nx, ny, nz]} of spheres of `radius` "
        "instead of a pair"),
    Key("boundary", "block", None, "with particles/lattice: periodic or free, or one per axis [x, y, z]",
        type_text="string or list"),
    Key("box", "block", None, "with particles/lattice: [[xlo, xhi], [ylo, yhi], [zlo, zhi]] in m", type_text="list"),
    Key("formulation", "choice", "consistent", "rate formulation of the contact law", choices=FORMULATIONS),
    Key("fluid_limit", "choice", "reference", "fluid limit of the plastic overlap", choices=FLUID_LIMITS),
    Key("mass_conservation", "boolean", False, "a pair's radii grow in the run so that each particle keeps its "
        "volume (the doublet's volume stays 4/3 π (R1³ + R2³)); pairs only"),
    Key("parameters", "block", None, "`separation_distance` [m] (< R) and `fluidity` [1/(Pa s)], optionally per "
        "formulation"),
    Key("parameters.separation_distance", "number", None, "separation distance δc (must be < R)", "m",
        low=0.0, low_open=True),
    Key("parameters.fluidity", "number", None, "fluidity C1", "1/(Pa s)", low=0.0, low_open=True),
    Key("t_end", "number", 20.0, "simulated time", "s", low=0.0, high=3600.0, low_open=True, why=_T_END_WHY),
    Key("output_interval", "number", 1.0 / 6.0, "time between outputs (>= the time step, <= t_end)", "s",
        low=0.0, low_open=True),
    Key("contact", "block", None, "overrides of data/materials.yaml: " + ", ".join(SYSTEM_KEYS) + ", "
        + ", ".join(MATERIAL_KEYS)),
    Key("temperature", "block", None, "temperature program T(t) of the pair (absent: isothermal); needs a "
        "rheology", type_text="mapping"),
    Key("temperature.program", "choice", None, "constant, ramp, table (points or file) or laser (lumped pulse)",
        choices=("constant", "ramp", "table", "laser")),
    Key("temperature.temperature", "number", None, "constant: T", "K", low=200.0, high=1000.0, why=_KELVIN_WHY),
    Key("temperature.start", "number", None, "ramp: T at t = 0", "K", low=200.0, high=1000.0, why=_KELVIN_WHY),
    Key("temperature.rate", "number", None, "ramp: heating rate dT/dt (negative: cooling)", "K/s",
        low=-1e6, high=1e6),
    Key("temperature.end", "number", None, "ramp: T held once reached (default: none)", "K", low=200.0,
        high=1000.0, why=_KELVIN_WHY),
    Key("temperature.points", "block", None, "table: [[t, T], ...] in s and K (linear between points, held "
        "after the last)", type_text="list"),
    Key("temperature.file", "string", None, "table: a CSV with columns time_s,temperature_K, relative to the "
        "config"),
    Key("temperature.chamber_temperature", "number", None, "laser: chamber (and initial) temperature T_ch", "K",
        low=200.0, high=1000.0, why=_KELVIN_WHY),
    Key("temperature.absorbed_energy", "number", None, "laser: energy E absorbed by the pair in one pulse", "J",
        low=0.0, low_open=True),
    Key("temperature.pulse_duration", "number", None, "laser: pulse duration t_p (constant power E/t_p)", "s",
        low=0.0, low_open=True),
    Key("temperature.pulse_start", "number", 0.0, "laser: time of the pulse's start", "s", low=0.0),
    Key("temperature.heat_capacity", "number", None, "laser: heat capacity C of the pair", "J/K", low=0.0,
        low_open=True),
    Key("temperature.specific_heat_capacity", "number", None, "laser: c_p, with density instead of "
        "heat_capacity (C = c_p ρ 4/3 π (R1³ + R2³))", "J/(kg K)", low=0.0, low_open=True),
    Key("temperature.density", "number", None, "laser: the polymer's density for heat capacity from c_p",
        "kg/m^3", low=0.0, low_open=True),
    Key("temperature.cooling_time", "number", None, "laser: time constant τ of the loss to the chamber "
        "(C dT/dt = P - C (T - T_ch)/τ)", "s", low=0.0, low_open=True),
    Key("temperature.heat_transfer_coefficient", "number", None, "laser: h instead of cooling_time, τ = C/(h A) "
        "with A = 4π (R1² + R2²)", "W/(m^2 K)", low=0.0, low_open=True),
    Key("rheology", "block", None, "T-dependent rheology (overrides the material's): C1(T) = C1 η(T_ref)/η(T), "
        "γ(T) linear", type_text="mapping"),
    Key("rheology.model", "choice", None, "arrhenius (activation_energy) or wlf (wlf_c1, wlf_c2)",
        choices=("arrhenius", "wlf")),
    Key("rheology.reference_temperature", "number", None, "T_ref, at which the config's fluidity C1 holds", "K",
        low=200.0, high=1000.0, why=_KELVIN_WHY),
    Key("rheology.activation_energy", "number", None, "arrhenius: E_a of η = η_ref exp(E_a/R (1/T - 1/T_ref))",
        "J/mol", low=0.0, high=1e6, why="flow activation energies of polymer melts are 20-500 kJ/mol"),
    Key("rheology.wlf_c1", "number", None, "wlf: C1_WLF of log10(η/η_ref) = -C1 (T - T_ref)/(C2 + T - T_ref)",
        "1", low=0.0, low_open=True),
    Key("rheology.wlf_c2", "number", None, "wlf: C2_WLF", "K", low=0.0, low_open=True),
    Key("rheology.reference_viscosity", "number", None, "η(T_ref), reported beside the factors (optional)",
        "Pa s", low=0.0, low_open=True),
    Key("rheology.surface_tension_slope", "number", None, "dγ/dT of γ(T) = γ + slope (T - T_γ) (default 0)",
        "N/(m K)", low=-1e-2, high=1e-2),
    Key("rheology.surface_tension_temperature", "number", None, "T_γ, at which the material's surface_tension "
        "holds", "K", low=200.0, high=1000.0, why=_KELVIN_WHY),
    Key("engine.timeout_s", "number", 600.0, "engine time-out", "s", low=0.0, high=1e6, low_open=True),
    Key("calibration", "block", None, "the Bayesian calibration (only `calibrate` needs it)"),
    Key("calibration.data", "block", None, "measured curves, each {file, radius [m], label, temperature (a "
        "program as `temperature`; default: the config's)}; several are calibrated jointly", type_text="list"),
    Key("calibration.parameters", "block", None, "prior boxes {param_min, param_max, log_scale} per parameter "
        "(separation_distance, fluidity, and with a temperature program activation_energy, wlf_c1, wlf_c2, "
        "cooling_time, heat_transfer_coefficient, absorbed_energy, pulse_duration), optionally per formulation"),
    Key("calibration.num_samples", "integer", 50, "samples per iteration", low=2, high=100_000),
    Key("calibration.max_iterations", "integer", 10, "iterations at most", low=1, high=1000),
    Key("calibration.ess_target", "number", 0.3, "target effective sample size fraction", low=0.0, high=1.0,
        low_open=True, high_open=True),
    Key("calibration.tol", "number", 0.05, "convergence: the posterior mean and std move by less than tol "
        "posterior stds in an iteration and the posterior ESS is at least 1/tol²",
        low=0.0, low_open=True),
    Key("calibration.sigma_tol", "number", 1e-4, "stop when σ falls below this", low=0.0, low_open=True),
    Key("calibration.sigma_start", "number", 0.7, "first σ of the likelihood (relative)", low=0.0, low_open=True),
    Key("calibration.max_components", "integer", 1, "Gaussian-mixture components at most; or per formulation, "
        "e.g. {reference: 2} (an unnamed formulation keeps 1)", low=1, high=100,
        type_text="integer or mapping"),
    Key("calibration.covariance_type", "choice", "full", "mixture covariance",
        choices=("full", "tied", "diag", "spherical")),
    Key("calibration.inside_box", "boolean", True, "keep resampled points inside the box"),
    Key("calibration.skip_zero_time", "boolean", True, "leave the t = 0 points out of the likelihood and the RMSE"),
    Key("calibration.seed", "integer", 0, "random seed (numpy's range)", low=0, high=2**32 - 1),
    Key("calibration.pairs_per_launch", "integer", 25, "samples per engine launch at most (a pair at rest is "
        "parked and costs nothing more, so a launch costs about the sum of its pairs' steps; the results do not "
        "depend on it; fewer: more launches, less work redone after a kill)", low=1, high=100_000),
    # a powder layer for `sinterflow bed` (sinterflow/bed/settings.py reads the section)
    Key("bed", "block", None, "a powder layer on a build plate for `sinterflow bed` (periodic in x and y)"),
    Key("bed.sizes", "block", None, "particle sizes of a powder layer: `kind` and its values (README: Powder "
        "layers)"),
    Key("bed.sizes.kind", "choice", None, "monodisperse (radius), lognormal (d10, d50, d90 or d50, gsd), measured "
        "(file); default: the kind of the keys given", choices=("monodisperse", "lognormal", "measured")),
    Key("bed.sizes.radius", "number", None, "monodisperse: particle radius R", "m", low=1e-7, high=1e-3,
        why=_RADIUS_WHY),
    Key("bed.sizes.d10", "number", None, "lognormal: volume-weighted D10 (10 % of the volume is finer)", "m",
        low=2e-7, high=2e-3, why=_DIAMETER_WHY),
    Key("bed.sizes.d50", "number", None, "lognormal: volume-weighted median diameter D50", "m", low=2e-7, high=2e-3,
        why=_DIAMETER_WHY),
    Key("bed.sizes.d90", "number", None, "lognormal: volume-weighted D90", "m", low=2e-7, high=2e-3,
        why=_DIAMETER_WHY),
    Key("bed.sizes.gsd", "number", None, "lognormal with d50: geometric standard deviation σg", "1", low=1.0,
        high=5.0, low_open=True, why="σg = 1 is monodisperse; polymer powders have σg of 1.2 to 2"),
    Key("bed.sizes.file", "string", None, "measured: CSV of diameter_m, cumulative_volume_fraction (volume "
        "undersize, as laser diffraction reports it), relative to the config"),
    Key("bed.sizes.d_min", "number", None, "truncation: smallest diameter", "m", low=2e-7, high=2e-3,
        why=_DIAMETER_WHY),
    Key("bed.sizes.d_max", "number", None, "truncation: largest diameter", "m", low=2e-7, high=2e-3,
        why=_DIAMETER_WHY),
    Key("bed.particles", "integer", None, "number of particles in the layer", low=2, high=10_000_000),
    Key("bed.box", "block", None, "[Lx, Ly] of the periodic box in m", type_text="list"),
    Key("bed.box_diameters", "block", None, "[nx, ny]: the box in sampled D50 diameters (instead of bed.box)",
        type_text="list"),
    Key("bed.height", "number", None, "height of the simulation box above the plate (default: what the loose "
        "fill needs)", "m", low=0.0, low_open=True),
    Key("bed.seed", "integer", 0, "random seed of the sizes and the loose fill", low=0, high=2**32 - 1),
    Key("bed.radius_classes", "integer", 8, "radius classes (atom types) of the contact law's parameters",
        low=1, high=32),
    Key("bed.gravity", "number", 9.81, "gravitational acceleration (deposition; scaled in sintering)", "m/s^2",
        low=0.0, high=100.0),
    Key("bed.sintering_gravity", "boolean", True, "gravity during sintering, in the model's force units"),
    Key("bed.initial_fraction", "number", 0.3, "packing fraction of the loose fill the particles fall from",
        low=0.0, high=0.35, low_open=True, why="random sequential placement jams near 0.38"),
    Key("bed.settle_energy", "number", 1e-6, "settled when the translational kinetic energy per particle is below "
        "this times "
        "m g R of the D50 particle", low=0.0, low_open=True),
    Key("bed.max_deposition_time", "number", 0.5, "deposition gives up after this simulated time", "s",
        low=0.0, high=100.0, low_open=True),
    Key("bed.timestep_fraction", "number", 0.01, "sintering stage: Δt / tc of the smallest radius class (tc/100, "
        "half the pairs' step; its evidence, on a layer's statistics: README, Powder beds)", "1", low=0.0,
        high=0.1, low_open=True),
    Key("bed.realisations", "integer", 1, "sintering runs of the settled layer: the layer itself and realisations "
        "with every particle moved by 1e-9 m, for the spread of a chaotic layer (README, Powder beds)", low=1,
        high=1000),
    Key("bed.friction", "number", None, "sliding friction coefficient (default: data/materials.yaml)",
        low=0.0, high=10.0),
    Key("bed.rolling_friction", "number", None, "rolling friction coefficient of rolling_friction cdt "
        "(default: data/materials.yaml)", low=0.0, high=10.0),
    Key("bed.deposition_youngs_modulus", "number", None, "Young's modulus of the deposition contact "
        "(default: data/materials.yaml)", "Pa", low=1e4, high=1e12),
    Key("bed.target_packing", "number", None, "summary.json gives the time at which the packing fraction "
        "reaches this", low=0.0, high=1.0, low_open=True, high_open=True),
    Key("bed.sampling_margin", "number", 1.0, "margin of the central sampling region from the plate and the "
        "layer's top, in D50", low=0.0, high=10.0),
    Key("bed.renderer", "choice", "auto", "snapshot renderer (OVITO's Python module, or matplotlib)",
        choices=("auto", "ovito", "matplotlib")),
)
_BY_NAME = {k.name: k for k in KEYS}


def default(name: str) -> Any:
    """The default of a key of KEYS (dotted name)."""
    return _BY_NAME[name].default


def _keys_under(prefix: str) -> set[str]:
    depth = prefix.count(".") + 1 if prefix else 0
    return {k.name.split(".")[depth] for k in KEYS
            if (k.name.startswith(prefix + ".") if prefix else True) and k.name.count(".") >= depth}


def keys_markdown() -> str:
    """The README's key list, generated from KEYS."""
    lines = ["| key | type | default | unit | bounds | meaning |", "|---|---|---|---|---|---|"]
    for k in KEYS:
        kind = k.type_text or ("/".join(k.choices) if k.kind == "choice" else
                               "mapping" if k.kind == "block" else k.kind)
        shown = "–" if k.default is None else (f"{k.default:.6g}" if isinstance(k.default, float) else
                                               str(k.default).lower() if isinstance(k.default, bool) else k.default)
        lines.append(f"| `{k.name}` | {kind} | {shown} | {k.unit or '–'} | {k.bounds_text() or '–'} | "
                     f"{k.description} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- typed access to a mapping


class Section:
    """Typed access to a mapping node; unknown keys are errors."""

    def __init__(self, node: Node, allowed: set[str], prefix: str | None = None):
        if not isinstance(node.value, dict):
            shown = "nothing" if node.value is None else repr(node.value)
            raise node.error(f"must be a mapping of keys to values, got {shown}.",
                             fix="write key: value pairs under it.")
        self.node = node
        self.prefix = node.name if prefix is None else prefix
        for key, child in node.value.items():
            if key not in allowed:
                raise ConfigError("unknown key.", path=child.path, line=child.line, field=child.name,
                                  fix=f"remove it or use one of: {', '.join(sorted(allowed))}.")

    def get(self, key: str) -> Node | None:
        return self.node.value.get(key)

    def read(self, key: Key | str) -> Any:
        """The value of a key of KEYS (or its default), read by its declared type and checked against its bounds."""
        spec = key if isinstance(key, Key) else _BY_NAME[f"{self.prefix}.{key}" if self.prefix else key]
        if spec.kind == "number":
            return self.number(spec.leaf, spec.default, unit=spec.unit, spec=spec)
        if spec.kind == "integer":
            return self.integer(spec.leaf, spec.default, spec=spec)
        if spec.kind == "choice":
            return self.choice(spec.leaf, spec.default, spec.choices)
        if spec.kind == "boolean":
            return self.boolean(spec.leaf, spec.default)
        if spec.kind == "string":
            return self.string(spec.leaf, spec.default)
        raise ValueError(f"{spec.name} is a block; read it with section()")

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonnegative: bool = False, unit: str = "", spec: Key | None = None) -> float | None:
        child = self.get(key)
        if child is None:
            return default
        unit_text = f" in {unit}" if unit and unit != "1" else ""
        value = finite_float(child, unit_text)
        if positive and value <= 0:
            raise child.error(f"must be positive{unit_text}, got {value}.", fix="give a value > 0.")
        if nonnegative and value < 0:
            raise child.error(f"must not be negative{unit_text}, got {value}.", fix="give a value >= 0.")
        if spec is not None:
            spec.check(value, lambda message, fix: _raise(child.error(message, fix=fix)))
        return value

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None,
                maximum: int | None = None, spec: Key | None = None) -> int | None:
        child = self.get(key)
        if child is None:
            return default
        if isinstance(child.value, bool) or not isinstance(child.value, int):
            shown = "nothing" if child.value is None else repr(child.value)
            raise child.error(f"must be an integer, got {shown}.", fix="write a whole number, e.g. 50.")
        if spec is not None:
            minimum = spec.low if minimum is None else minimum
            maximum = spec.high if maximum is None else maximum
        why = f" ({spec.why})" if spec is not None and spec.why else ""
        if minimum is not None and child.value < minimum:
            raise child.error(f"must be at least {minimum}, got {_short_int(child.value)}{why}.",
                              fix=f"give a whole number >= {minimum}.")
        if maximum is not None and child.value > maximum:
            raise child.error(f"must be at most {maximum}, got {_short_int(child.value)}{why}.",
                              fix=f"give a whole number <= {maximum}.")
        return int(child.value)

    def choice(self, key: str, default: str, choices: tuple[str, ...]) -> str:
        child = self.get(key)
        if child is None:
            return default
        if not isinstance(child.value, str) or child.value not in choices:
            raise child.error(f"must be one of {', '.join(choices)}, got {child.value!r}.",
                              fix=f"use one of {', '.join(choices)}.")
        return str(child.value)

    def string(self, key: str, default: str | None = None) -> str | None:
        child = self.get(key)
        if child is None:
            return default
        if not isinstance(child.value, (str, int, float)) or isinstance(child.value, bool):
            shown = "nothing" if child.value is None else repr(child.value)
            raise child.error(f"must be text, got {shown}.", fix="write a plain text value.")
        return str(child.value)

    def boolean(self, key: str, default: bool) -> bool:
        child = self.get(key)
        if child is None:
            return default
        if not isinstance(child.value, bool):
            raise child.error(f"must be true or false, got {child.value!r}.", fix="write true or false.")
        return child.value

    def section(self, key: str, allowed: set[str]) -> Section | None:
        child = self.get(key)
        return None if child is None else Section(child, allowed)


def _raise(error: Exception):
    raise error


def _short_int(value: int) -> str:
    text = str(value)
    return text if len(text) <= 20 else f"a {len(text)}-digit integer"


# ----------------------------------------------------------------------------- typed config


@dataclass(frozen=True)
class DataSet:
    """One measured neck-growth curve: file, radius and its points."""

    path: Path
    radius: float
    time_s: tuple[float, ...]
    neck_ratio: tuple[float, ...]
    label: str
    material: str | None = None      # the '# material:' header's first word, if any
    state: str | None = None         # the '# state:' header's first word, if any
    neck_ratio_err: tuple[float, ...] | None = None   # optional a_over_R_err column: 1-σ error of a/R [-]
    temperature: Any = None          # its TemperatureProgram (None: the config's)


@dataclass(frozen=True)
class ParameterBox:
    """A calibrated parameter and its prior box."""

    name: str
    param_min: float
    param_max: float
    log_scale: bool


@dataclass(frozen=True)
class CalibrationSettings:
    """The filter's settings (bayesian-filter.md); defaults from KEYS."""

    data: tuple[DataSet, ...]
    boxes: dict[str, tuple[ParameterBox, ...]]   # formulation -> parameter boxes
    num_samples: int = default("calibration.num_samples")
    max_iterations: int = default("calibration.max_iterations")
    ess_target: float = default("calibration.ess_target")
    tol: float = default("calibration.tol")
    sigma_tol: float = default("calibration.sigma_tol")
    sigma_start: float = default("calibration.sigma_start")
    seed: int = default("calibration.seed")
    max_components: int | dict = default("calibration.max_components")   # or {formulation: int}
    covariance_type: str = default("calibration.covariance_type")
    inside_box: bool = default("calibration.inside_box")
    skip_zero_time: bool = default("calibration.skip_zero_time")
    pairs_per_launch: int = default("calibration.pairs_per_launch")
    missing_data: tuple[str, ...] = ()           # data files that were absent (load_config(need_data=False))

    def parameters(self, formulation: str) -> tuple[ParameterBox, ...]:
        """The boxes for a formulation."""
        return self.boxes[formulation]

    def components(self, formulation: str) -> int:
        """Gaussian-mixture components at most for a formulation (max_components may be given per formulation)."""
        if isinstance(self.max_components, dict):
            return int(self.max_components.get(formulation, default("calibration.max_components")))
        return int(self.max_components)


@dataclass(frozen=True)
class Config:
    """A validated sinterflow configuration."""

    path: Path | None
    material: str
    state: str
    radius: float
    formulation: str
    fluid_limit: str
    parameter_values: dict[str, dict[str, float]]   # formulation -> {fluidity, separation_distance}
    t_end: float
    output_interval: float
    system: dict[str, float]
    material_values: dict[str, float]
    timeout_s: float
    calibration: CalibrationSettings | None = None
    raw: dict = field(default_factory=dict, compare=False)
    materials_file: Path | None = None               # a user's materials file, None for data/materials.yaml
    custom_material: bool = False                    # an inline material block or a user's materials file
    radius2: float | None = None                    # R2 [m] of a pair; None: equal spheres
    packing: Any = None                             # a ParticleSet (particles: or lattice:), else None: a pair
    mass_conservation: bool = False                 # the pair's radii grow so that each particle keeps its volume
    temperature: Any = None                         # a TemperatureProgram (temperature:), None: isothermal
    rheology: Any = None                            # a Rheology (rheology: or the material's), or None
    bed: Any = None                                 # a BedSettings (bed:), else None

    @property
    def horizon(self) -> float:
        """The longest simulated time [s] a run of this config needs (t_end, or a measured curve's end)."""
        ends = [d.time_s[-1] for d in self.calibration.data] if self.calibration is not None else []
        return max([self.t_end] + ends)

    def program_for(self, dataset: DataSet | None = None):
        """The temperature program of a measured curve (its own, else the config's), or None."""
        if dataset is not None and dataset.temperature is not None:
            return dataset.temperature
        return self.temperature

    def temperature_factors(self, program, horizon: float | None = None, **changes):
        """The FactorTable of a program with this config's rheology; changes: calibrated rheology constants
        (activation_energy, wlf_c1, wlf_c2) and laser settings (cooling_time, heat_transfer_coefficient,
        absorbed_energy, pulse_duration)."""
        from sinterflow.physics.temperature import factor_table
        from sinterflow.thermal import CALIBRATED_PROGRAM, CALIBRATED_RHEOLOGY

        rheology = self.rheology.with_values(**{k: v for k, v in changes.items() if k in CALIBRATED_RHEOLOGY})
        laser = {k: v for k, v in changes.items() if k in CALIBRATED_PROGRAM}
        if laser and program.kind == "laser":
            program = program.with_values(**laser)
        return factor_table(program, rheology, self.material_values["surface_tension"], horizon or self.horizon)

    def values_for(self, formulation: str | None = None) -> dict[str, float]:
        """δc and C1 for a formulation: the config's, else (reference) the paper's Table 4/5."""
        formulation = formulation or self.formulation
        values = dict(self.parameter_values.get(formulation, {}))
        if len(values) < 2 and formulation == "reference" and not self.custom_material:
            published = materials.published(self.material, self.state, self.radius)
            if published is not None:
                values.setdefault("fluidity", float(published["fluidity"]))
                values.setdefault("separation_distance", float(published["separation_distance"]))
        missing = [k for k in CALIBRATED_PARAMETERS if k not in values]
        if missing:
            block = "parameters" if formulation == self.formulation else f"parameters.{formulation}"
            raise ConfigError(f"gives no {', '.join(missing)} for the {formulation} formulation.", path=self.path,
                              field=block, fix=f"add {block}: {{separation_distance: M, fluidity: 1/(Pa s)}} "
                              "(simulate also takes --fluidity and --separation-distance; a batch table, columns "
                              "of those names).")
        return values

    def pair(self, **overrides) -> PairParameters:
        """The pair parameters of this config, with optional overrides (radius, fluidity, formulation...).

        dataset: a measured curve whose temperature program applies; horizon [s]: the run's length (default
        self.horizon); activation_energy, wlf_c1, wlf_c2, cooling_time, heat_transfer_coefficient,
        absorbed_energy, pulse_duration: calibrated values.
        """
        from sinterflow.thermal import CALIBRATED_PROGRAM, CALIBRATED_RHEOLOGY

        dataset = overrides.pop("dataset", None)
        horizon = overrides.pop("horizon", None)
        changes = {k: overrides.pop(k) for k in (*CALIBRATED_RHEOLOGY, *CALIBRATED_PROGRAM) if k in overrides}
        program = self.program_for(dataset)
        if program is not None:
            overrides["temperature_factors"] = self.temperature_factors(program, horizon, **changes)
        formulation = overrides.get("formulation") or self.formulation
        values = {"radius": self.radius, "radius2": self.radius2, "formulation": formulation,
                  "mass_conservation": self.mass_conservation}
        if overrides.get("fluidity") is None or overrides.get("separation_distance") is None:
            values.update(self.values_for(formulation))
        values.update({k: v for k, v in overrides.items() if v is not None})
        return make_pair_parameters(system=self.system, material=self.material_values,
                                    fluid_limit=self.fluid_limit, **values)

    def pair_for_radii(self, **overrides):
        """A function (R1 [m], R2 [m]) -> PairParameters of this config (for particle sets of any radii)."""
        return lambda radius1, radius2: self.pair(**{**overrides, "radius": radius1, "radius2": radius2})

    @property
    def fluidity(self) -> float:
        """C1 of the config's own formulation."""
        return self.values_for()["fluidity"]

    @property
    def separation_distance(self) -> float:
        """δc [m] of the config's own formulation."""
        return self.values_for()["separation_distance"]


TOP_KEYS = _keys_under("")


def _material(root: Section, path: Path, materials_file: Path | None) -> tuple[str, dict[str, float], Path | None]:
    """(name, {surface_tension, compliance, ...}, materials file) from `material:`, `materials:` or --materials."""
    node = root.get("material")
    file_node = root.get("materials")
    if materials_file is None and file_node is not None:
        text = root.string("materials")
        materials_file = (path.parent / text).resolve()
        if not materials_file.is_file():
            raise file_node.error(f"the materials file {materials_file} does not exist.",
                                  fix="give its path relative to the config, or pass --materials FILE.")
    if node is None:
        raise ConfigError("is missing.", path=path, field="material",
                          fix=f"name a material ({', '.join(materials.material_names(materials_file))}) or give an "
                              "inline block {name, surface_tension, compliance}, each {value, unit, source}.")
    if isinstance(node.value, dict):
        name_node = node.value.get("name")
        name = str(name_node.value) if name_node is not None and name_node.value is not None else "custom"
        return name, materials.parse_material(node), None
    if not isinstance(node.value, str) or not node.value:
        raise node.error(f"must name a material or be an inline block, got {node.value!r}.",
                         fix=f"use one of {', '.join(materials.material_names(materials_file))}.")
    names = materials.material_names(materials_file)
    if node.value not in names:
        where = str(materials_file) if materials_file else "data/materials.yaml"
        raise node.error(f"unknown material '{node.value}' (not in {where}).",
                         fix=f"use one of {', '.join(names)}, or give your own with --materials FILE, "
                             "'materials: FILE' or an inline 'material:' block.")
    return node.value, materials.material(node.value, materials_file), materials_file


def load_config(path: str | Path, *, materials_file: str | Path | None = None, need_data: bool = True) -> Config:
    """Load and validate a configuration file.

    materials_file (--materials) replaces the config's `materials:` file.  need_data=False (simulate, batch)
    skips measured curves that do not exist instead of refusing the config; only `calibrate` needs them.
    """
    path = Path(path).resolve()
    root = Section(load_yaml(path, fix="check the path; ready configs are in configs/ (sinterflow.paths.CONFIGS_DIR)."),
                   TOP_KEYS, prefix="")
    user_file = None if materials_file is None else Path(materials_file).resolve()
    if user_file is not None and not user_file.is_file():
        raise ConfigError("the materials file does not exist.", path=user_file, field="--materials",
                          fix="give the path of a YAML file laid out like data/materials.yaml.")
    name, material_values, used_file = _material(root, path, user_file)
    state = root.read("state")
    system = materials.system_defaults()
    contact = root.section("contact", set(SYSTEM_KEYS) | set(MATERIAL_KEYS))
    if contact is not None:
        for key, unit in SYSTEM_KEYS.items():
            system[key] = contact.number(key, system[key], positive=True, unit=unit)
        for key, unit in MATERIAL_KEYS.items():
            material_values[key] = contact.number(key, material_values[key], positive=True, unit=unit)
        if system["unloading_ratio"] <= 1.0:
            raise contact.get("unloading_ratio").error("must be larger than 1 (k2max > k1).",
                                                       fix="use 10 (spec section 4).")
        if not 0.0 < system["restitution"] < 1.0:
            raise contact.get("restitution").error("must lie strictly between 0 and 1.", fix="use 0.1 (paper Table 1).")
        if system["timestep_fraction"] > 0.1:
            raise contact.get("timestep_fraction").error("must be at most 0.1 (dt <= tc/10) to resolve "
                                                         "collisions.", fix="use 0.02 (tc/50).")
        if system["late_timestep_fraction"] > 0.1:
            raise contact.get("late_timestep_fraction").error(
                "must be at most 0.1 (dt <= tc/10): tc/10 is already unstable for some pairs.",
                fix="use 0.05 (tc/20), or timestep_fraction's value for one step throughout.")
    formulation = root.read("formulation")
    fluid_limit = root.read("fluid_limit")
    calibration = None
    cal_node = root.section("calibration", _keys_under("calibration"))
    if cal_node is not None:
        calibration = _calibration(cal_node, path, need_data=need_data)
    radius = root.read("radius")
    if radius is None and calibration is not None and calibration.data:
        radius = calibration.data[0].radius
    radius2, packing = _particles(root, path, radius)
    if radius is None and packing is not None:
        radius = float(packing.radii.min())
    bed = None
    if root.get("bed") is not None:
        from sinterflow.bed.settings import read_bed

        bed = read_bed(Section(root.get("bed"), _keys_under("bed")), path)
        radius = radius if radius is not None else bed.reference_radius
    if radius is None:
        raise ConfigError("is missing.", path=path, field="radius", fix="give the particle radius in m, "
                          "e.g. radius: 32.1e-6.")
    values = _parameter_values(root, formulation)
    for f, block in values.items():
        if block.get("separation_distance", 0.0) >= radius:
            where = root.get("parameters")
            raise (where or root.node).error(
                f"separation_distance δc = {block['separation_distance']:g} m ({f}) is not smaller than the radius "
                f"R = {radius:g} m; δc is a distance at the contact, a small fraction of R.",
                fix="give δc < R (calibrated values are 1e-8 to 1e-6 m for 30 µm particles).")
    if calibration is not None:
        smallest = min([radius] + [d.radius for d in calibration.data])
        for f, boxes in calibration.boxes.items():
            for box in boxes:
                if box.name == "separation_distance" and box.param_max >= smallest:
                    raise cal_node.node.error(
                        f"the {f} box of separation_distance reaches {box.param_max:g} m, not below the smallest "
                        f"radius {smallest:g} m; δc must stay smaller than R.",
                        fix=f"lower param_max of calibration.parameters ({f}) separation_distance below {smallest:g}.")
    t_end = root.read("t_end")
    output_interval = root.read("output_interval")
    if output_interval > t_end:
        raise root.get("output_interval").error(f"({output_interval} s) is longer than t_end ({t_end} s).",
                                                fix="shorten output_interval or lengthen t_end.")
    engine = root.section("engine", _keys_under("engine"))
    timeout_s = engine.read("timeout_s") if engine else default("engine.timeout_s")
    mass_conservation = root.read("mass_conservation")
    if mass_conservation and packing is not None:
        from sinterflow.physics.doublet import PAIRS_ONLY

        raise root.get("mass_conservation").error(
            PAIRS_ONLY, fix="remove mass_conservation (or set it false) for particles:/lattice: "
            "configs, or simulate the pair of two of their radii.")
    if mass_conservation:
        problem = mass_conservation_problem(make_pair_parameters(
            radius=radius, radius2=radius2, system=system, material=material_values, fluidity=1.0,
            separation_distance=0.0, formulation=formulation, fluid_limit=fluid_limit, mass_conservation=True))
        if problem:
            where = contact.get("plasticity_depth") if contact is not None else None
            raise (where or root.get("mass_conservation")).error(problem[0], fix=problem[1])
    temperature, rheology = _thermal(root, path, radius, radius2, name, used_file, calibration, t_end,
                                     material_values["surface_tension"])
    return Config(path=path, material=name, state=state, radius=radius, formulation=formulation,
                  fluid_limit=fluid_limit, parameter_values=values,
                  t_end=t_end, output_interval=output_interval, system=system,
                  material_values=material_values, timeout_s=timeout_s, calibration=calibration,
                  raw=root.node.plain(), materials_file=used_file,
                  custom_material=used_file is not None or isinstance(root.get("material").value, dict),
                  radius2=radius2, packing=packing, mass_conservation=mass_conservation, temperature=temperature,
                  rheology=rheology, bed=bed)



def _particles(root: Section, path: Path, radius: float | None) -> tuple[float | None, Any]:
    """(radius2, ParticleSet or None) from radius2:, or particles: FILE.csv / lattice: {type, n} with
    boundary: periodic|free (or one per axis) and box: [[xlo, xhi], [ylo, yhi], [zlo, zhi]] [m]."""
    import numpy as np

    from sinterflow.decks import particles as deck

    radius2 = root.read("radius2")
    if radius2 is not None and radius2 > 1e-2:
        raise root.get("radius2").error(f"{radius2} m is not a powder particle radius.",
                                        fix="give the radius in metres, e.g. 16.05e-6 for 16.05 µm.")
    file_node, lattice_node = root.get("particles"), root.get("lattice")
    if file_node is None and lattice_node is None:
        for key in ("boundary", "box"):
            if root.get(key) is not None:
                raise root.get(key).error("applies to particle sets only.", fix="add particles: FILE.csv or "
                                          "lattice: {type: sc, n: [4, 4, 4]}, or remove it.")
        return radius2, None
    for node in (radius2 is not None and root.get("radius2"), file_node is not None and lattice_node):
        if node:
            raise node.error("cannot be combined with particles:/lattice: (radii come from the particle set).",
                             fix="keep one way of giving the particles.")
    boundary = root.get("boundary")
    names = ["free"] * 3
    if boundary is not None:
        values = boundary.value if isinstance(boundary.value, list) else [boundary] * 3
        if len(values) != 3 or any(v.value not in ("periodic", "free") for v in values):
            raise boundary.error("must be periodic or free, or a list of three of them (x, y, z).",
                                 fix="write boundary: free, or boundary: [periodic, periodic, free].")
        names = [v.value for v in values]
    periodic = tuple(n == "periodic" for n in names)
    box = None
    box_node = root.get("box")
    if box_node is not None:
        rows = box_node.value
        try:
            box = np.array([[float(v.value) for v in row.value] for row in rows], dtype=float)
        except (TypeError, ValueError, AttributeError):
            box = None
        if box is None or box.shape != (3, 2) or not np.all(np.isfinite(box)) or not np.all(box[:, 1] > box[:, 0]):
            raise box_node.error("must be [[xlo, xhi], [ylo, yhi], [zlo, zhi]] in m with lo < hi.",
                                 fix="write e.g. box: [[0, 1.28e-4], [0, 1.28e-4], [0, 1.28e-4]].")
    if file_node is not None:
        if not isinstance(file_node.value, str):
            raise file_node.error("must be the path of a CSV file.", fix="write particles: chain.csv.")
        csv_path = (path.parent / file_node.value).resolve()
        return None, deck.read_particles_csv(csv_path, periodic=periodic, box=box)
    sec = Section(lattice_node, {"type", "n"})
    kind = sec.choice("type", "sc", deck.LATTICES)
    n_node = sec.get("n")
    counts = n_node.value if n_node is not None and isinstance(n_node.value, list) else [n_node] * 3
    if n_node is None or len(counts) != 3 or any(isinstance(c.value, bool) or not isinstance(c.value, int)
                                                 or c.value < 1 for c in counts):
        raise (n_node or lattice_node).error("must be a whole number >= 1 or three of them (x, y, z).",
                                             fix="write n: [4, 4, 4].")
    if radius is None:
        raise ConfigError("is missing.", path=path, field="radius", fix="give the lattice's particle radius in m.")
    if box is not None:
        raise box_node.error("is set by the lattice.", fix="remove box: (periodic lattices get their own box).")
    packing = deck.lattice(kind, tuple(int(c.value) for c in counts), radius, periodic=periodic)
    deck.validate(packing, path=path)
    return None, packing


def _thermal(root: Section, path: Path, radius: float, radius2: float | None, material_name: str,
             materials_file: Path | None, calibration: CalibrationSettings | None, t_end: float,
             surface_tension: float):
    """(TemperatureProgram or None, Rheology or None) of the config: `temperature:`, `rheology:` (else the
    material's), each data entry's own program; a program without a rheology, a calibrated temperature
    parameter without a program, and temperatures the rheology cannot take are refused here."""
    from sinterflow.thermal import CALIBRATED_PROGRAM, check_program, read_rheology, read_temperature

    node = root.get("temperature")
    temperature = read_temperature(node, path, radius=radius, radius2=radius2)
    rheology = read_rheology(root.get("rheology"))
    if rheology is None:
        inline = root.get("material")
        if isinstance(inline.value, dict):
            rheology = read_rheology(inline.value.get("rheology"), sourced=True)
        else:
            rheology = materials.material_rheology(material_name, materials_file)
    programs = [(temperature, node)] if temperature is not None else []
    ends = [t_end]
    if calibration is not None:
        ends += [d.time_s[-1] for d in calibration.data]
        programs += [(d.temperature, d.path) for d in calibration.data if d.temperature is not None]
    for program, where in programs:
        check_program(program, rheology, surface_tension, max(ends), where if isinstance(where, Node) else None,
                      path)
    if calibration is not None:
        thermal = {n for boxes in calibration.boxes.values() for n in (b.name for b in boxes)} - set(
            CALIBRATED_PARAMETERS)
        has_program = temperature is not None or any(d.temperature is not None for d in calibration.data)
        if thermal and not has_program:
            raise ConfigError(f"calibrates {', '.join(sorted(thermal))}, but no measured curve has a temperature "
                              "program, so the curves do not depend on it.", path=path,
                              field="calibration.parameters",
                              fix="give temperature: (to the config or to each calibration.data entry), or remove "
                                  "those parameters.")
        model_keys = {"arrhenius": {"activation_energy"}, "wlf": {"wlf_c1", "wlf_c2"}}
        wrong = thermal - set(CALIBRATED_PROGRAM) - (model_keys[rheology.model] if rheology else set())
        if wrong:
            raise ConfigError(f"calibrates {', '.join(sorted(wrong))}, which the rheology "
                              f"({rheology.model if rheology else 'none'}) does not have.", path=path,
                              field="calibration.parameters", fix="calibrate activation_energy with model: "
                              "arrhenius, or wlf_c1/wlf_c2 with model: wlf.")
        laser = [p for p in [temperature] + [d.temperature for d in calibration.data] if p is not None]
        if thermal & set(CALIBRATED_PROGRAM) and not any(p.kind == "laser" for p in laser):
            raise ConfigError("calibrates a laser setting, but no temperature program is a laser pulse.", path=path,
                              field="calibration.parameters", fix="use program: laser, or remove cooling_time, "
                              "heat_transfer_coefficient, absorbed_energy and pulse_duration from the calibrated "
                              "parameters.")
        for name, given in (("cooling_time", lambda p: p.cooling_time is not None),
                            ("heat_transfer_coefficient", lambda p: p.heat_transfer_coefficient is not None)):
            if name in thermal and not all(given(p) for p in laser if p.kind == "laser"):
                raise ConfigError(f"calibrates {name}, but a laser program gives its cooling the other way.",
                                  path=path, field="calibration.parameters",
                                  fix=f"give every laser program {name} (cooling_time and heat_transfer_coefficient "
                                      "exclude each other), or calibrate the one they give.")
    return temperature, rheology


def _values(sec: Section) -> dict[str, float]:
    out = {}
    for key in CALIBRATED_PARAMETERS:
        value = sec.read(_BY_NAME[f"parameters.{key}"])
        if value is not None:
            out[key] = value
    return out


def _parameter_values(root: Section, formulation: str) -> dict[str, dict[str, float]]:
    """parameters: {fluidity, separation_distance} for the config's formulation, and optional
    per-formulation blocks parameters.reference / parameters.consistent."""
    sec = root.section("parameters", set(CALIBRATED_PARAMETERS) | set(FORMULATIONS))
    result: dict[str, dict[str, float]] = {f: {} for f in FORMULATIONS}
    if sec is None:
        return result
    for f in FORMULATIONS:
        block = sec.section(f, set(CALIBRATED_PARAMETERS))
        if block is not None:
            result[f].update(_values(block))
    result[formulation].update(_values(sec))
    return result


def _boxes(node: Node) -> tuple[ParameterBox, ...]:
    params = Section(node, set(PARAMETER_UNITS))
    boxes = []
    for name in params.node.value:
        box = Section(params.get(name), {"param_min", "param_max", "log_scale"})
        unit = PARAMETER_UNITS[name]
        lo = box.number("param_min", None, positive=True, unit=unit)
        hi = box.number("param_max", None, positive=True, unit=unit)
        if lo is None or hi is None:
            raise box.node.error("needs both param_min and param_max.",
                                 fix="give {param_min: LOW, param_max: HIGH} in SI units.")
        if not hi > lo:
            raise box.get("param_max").error(f"param_max ({hi}) must be larger than param_min ({lo}); the box "
                                             "is inverted or empty.", fix="swap or widen the bounds.")
        boxes.append(ParameterBox(name, lo, hi, box.boolean("log_scale", False)))
    if not boxes:
        raise params.node.error("names no parameter.", fix="calibrate separation_distance and/or fluidity.")
    return tuple(boxes)


def _calibration(sec: Section, config_path: Path, *, need_data: bool = True) -> CalibrationSettings:
    data_node = sec.get("data")
    if data_node is None or not isinstance(data_node.value, list) or not data_node.value:
        raise (data_node or sec.node).error("needs a list of measured curves.",
                                            fix="write data: [{file: PATH, radius: M}].")
    data, missing = [], []
    for item in data_node.value:
        entry = Section(item, {"file", "radius", "label", "temperature"})
        file_node = entry.get("file")
        if file_node is None:
            raise item.error("has no 'file'.", fix="give the measured curve's CSV path.")
        file_path = (config_path.parent / entry.string("file")).resolve()
        radius = entry.read(_BY_NAME["radius"]) if entry.get("radius") is not None else None
        if not need_data and not file_path.is_file():
            missing.append(str(file_path))
            continue
        curve = read_curve(file_path, radius=radius, node=file_node, label=entry.string("label"))
        if entry.get("temperature") is not None:
            from sinterflow.thermal import read_temperature

            curve = replace(curve, temperature=read_temperature(entry.get("temperature"), config_path,
                                                                radius=curve.radius))
        data.append(curve)
    labels = [d.label for d in data]
    for label in labels:
        if labels.count(label) > 1:
            raise data_node.error(f"two measured curves share the label '{label}'.",
                                  fix="give each entry its own 'label:'.")
        if any(ch in label for ch in "\n\r") or not label.strip():
            raise data_node.error(f"the label {label!r} is empty or holds a line break.",
                                  fix="give the entry a plain 'label:' (letters, digits, _ - . and spaces).")
    params_node = sec.get("parameters")
    if params_node is None:
        raise sec.node.error("needs 'parameters' with their boxes.",
                             fix="write parameters: {consistent: {fluidity: {param_min: .., param_max: ..}, ...}}.")
    if not isinstance(params_node.value, dict):
        raise params_node.error("must be a mapping.", fix="map each parameter to {param_min, param_max}.")
    keys = set(params_node.value)
    boxes: dict[str, tuple[ParameterBox, ...]] = {}
    if keys & set(FORMULATIONS):
        per = Section(params_node, set(FORMULATIONS))
        for f in FORMULATIONS:
            if per.get(f) is not None:
                boxes[f] = _boxes(per.get(f))
    else:
        boxes = {f: _boxes(params_node) for f in FORMULATIONS}
    settings = {name: sec.read(name) for name in _keys_under("calibration")
                if _BY_NAME[f"calibration.{name}"].kind != "block" and name != "max_components"}
    settings["max_components"] = _mixture_components(sec)
    counts = settings["max_components"]
    for where, count in (counts.items() if isinstance(counts, dict) else [(None, counts)]):
        if count > settings["num_samples"]:
            node = sec.get("max_components")
            node = node if where is None else Section(node, set(FORMULATIONS)).get(where)
            raise node.error(f"({count}) exceeds num_samples ({settings['num_samples']}).",
                             fix="use fewer mixture components than samples (1 is usual).")
    return CalibrationSettings(data=tuple(data), boxes=boxes, missing_data=tuple(missing), **settings)


def _mixture_components(sec: Section) -> int | dict[str, int]:
    """calibration.max_components: one integer, or a mapping {formulation: integer} (a formulation it does not
    name keeps the default, 1)."""
    node = sec.get("max_components")
    if node is None or not isinstance(node.value, dict):
        return sec.read("max_components")
    if not node.value:
        raise node.error("is an empty mapping, which names no formulation.",
                         fix="give one integer (1 is usual), or name a formulation, e.g. {reference: 2}.")
    per = Section(node, set(FORMULATIONS), prefix="calibration.max_components")
    spec = _BY_NAME["calibration.max_components"]
    return {f: per.integer(f, spec.default, spec=spec) for f in FORMULATIONS if per.get(f) is not None}


# ----------------------------------------------------------------------------- command-line values and run checks


def check_option(name: str, value: float | None, option: str) -> None:
    """Check a command-line value (e.g. --radius) against the bounds of its config key; ConfigError if outside."""
    if value is None:
        return
    spec = _BY_NAME[name]
    unit = f" {spec.unit}" if spec.unit and spec.unit != "1" else ""
    if not math.isfinite(value):
        raise ConfigError(f"must be a finite number{unit and ' in' + unit}, got {value}.", field=option,
                          fix=f"give {option} a plain SI number{unit and ' in' + unit}.")
    if spec.low is None and spec.high is None and not value > 0:
        raise ConfigError(f"must be positive, got {value}.", field=option, fix=f"give {option} > 0 in SI units.")

    def fail(message: str, fix: str) -> None:
        raise ConfigError(message, field=option, fix=f"{fix[0].lower()}{fix[1:]}".replace("give a value",
                                                                                          f"give {option}"))
    spec.check(value, fail)


def mass_conservation_problem(params: PairParameters) -> tuple[str, str] | None:
    """(message, fix) when a volume-conserving pair's fluid limit lets it sinter past the geometry the rule
    describes (sinterflow.physics.doublet.largest_overlap), else None."""
    from sinterflow.physics import doublet, law

    if not params.mass_conservation:
        return None
    factor = law.fluid_limit_factor(params.unloading_ratio, params.fluid_limit)
    fluid = factor * params.plasticity_depth * params.diameter
    largest = doublet.largest_overlap(params.radius, params.second_radius)
    # the equilibrium overlap exceeds delta_p by about Fa/k2max ~ (a0/R)^2 D / 10 ~ 1e-4 D: keep 0.1 % of room
    allowed = MASS_CONSERVATION_MARGIN * largest
    if fluid <= allowed:
        return None
    return (f"mass_conservation: the fluid limit δf = {fluid:.4g} m (plasticity_depth φf = "
            f"{params.plasticity_depth:g}) lets the plastic overlap pass {allowed:.4g} m, 99.9 % of the largest "
            f"overlap {largest:.4g} m that two volume-conserving spheres of radii {params.radius:g} and "
            f"{params.second_radius:g} m reach (the centres would meet or one particle would engulf the other).",
            f"use contact: {{plasticity_depth: {allowed / (factor * params.diameter):.4g}}} or less.")


def check_run(params: PairParameters, t_end: float, output_interval: float, *, where: str = "",
              path: Path | None = None, line: int | None = None) -> None:
    """Refuse, before any engine run, a pair or time grid that LIGGGHTS cannot run or that gives nonsense."""
    prefix = f"{where}: " if where else ""
    problem = mass_conservation_problem(params)
    if problem:
        raise ConfigError(prefix + problem[0], path=path, line=line, field="contact.plasticity_depth",
                          fix=problem[1])
    _BY_NAME["radius"].check(params.radius, lambda m, f: _raise(ConfigError(
        prefix + "radius " + m, path=path, line=line, field="radius", fix=f)))
    if params.separation_distance >= params.radius:
        raise ConfigError(f"{prefix}separation_distance δc = {params.separation_distance:g} m is not smaller than "
                          f"the radius R = {params.radius:g} m; δc is a distance at the contact, a small fraction "
                          "of R.", path=path, line=line, field="separation_distance",
                          fix="give δc < R (calibrated values are 1e-8 to 1e-6 m for 30 µm particles).")
    _BY_NAME["t_end"].check(t_end, lambda m, f: _raise(ConfigError(prefix + "t_end " + m, path=path, field="t_end",
                                                                   fix=f + " (simulate and batch take --t-end)")))
    step = params.step_bound(params.timestep_fraction)
    if output_interval < step:
        raise ConfigError(f"{prefix}output_interval ({output_interval:g} s) is shorter than the time step "
                          f"Δt = {step:.3g} s ({params.timestep_fraction:g}·tc, at most tc2/5 with tc2 the collision "
                          "time at k2max): outputs finer than a step carry no "
                          "information and only multiply the steps.", path=path, field="output_interval",
                          fix=f"use output_interval >= {step:.3g} s.")
    steps = t_end / step
    if steps > MAX_ENGINE_STEPS:
        stiff = step < params.timestep_fraction * params.collision_time     # the stiff bound sets the step
        why = (f" (held to tc2/5 by the contact's stiffest branch: unloading_ratio {params.unloading_ratio:g}, "
               f"cohesion_ratio {params.cohesion_ratio:g} times k1)" if stiff else "")
        raise ConfigError(f"{prefix}t_end = {t_end:g} s needs {steps:.3g} engine steps of Δt = {step:.3g} s{why}, "
                          f"more than {MAX_ENGINE_STEPS:.0e} (hours of engine time).", path=path,
                          field="contact.unloading_ratio" if stiff else "t_end",
                          fix=(f"shorten t_end below {MAX_ENGINE_STEPS * step:.3g} s"
                               + (", or lower contact.unloading_ratio / contact.cohesion_ratio (10 and 1 in the "
                                  "shipped configs, spec section 4)." if stiff else ".")))


# ----------------------------------------------------------------------------- measured curves


def _header_value(text: str, key: str) -> str | None:
    """The first word after 'key:' on a '#' header line, or None."""
    if f"{key}:" not in text:
        return None
    rest = text.split(f"{key}:", 1)[1].split()
    return rest[0] if rest else None


def read_curve(path: Path, *, radius: float | None = None, node: Node | None = None,
               label: str | None = None) -> DataSet:
    """Read a measured a/R(t) CSV (columns time_s, a_over_R[, a_over_R_err]; '#' header with particle_radius_R_m).

    The optional third column a_over_R_err is the 1-σ measurement error of a/R [-] per point; without it the
    calibration treats the noise level of the file as unknown and estimates it (see calibration/posterior.py).
    """
    path = Path(path)

    def fail(message: str, fix: str, line: int | None = None, field_name: str | None = None) -> ConfigError:
        name = field_name or ("a_over_R" if "a/R" in message else None)
        return ConfigError(message, path=path, line=line, field=name, fix=fix)

    if not path.is_file():
        where = node.error if node is not None else (lambda m, fix=None: ConfigError(m, path=path, fix=fix))
        raise where(f"the data file {path} does not exist.", fix="check the path (it is relative to the "
                    "config file); the shipped measured curves are in data/neck_growth/ (see its INDEX.md).")
    header_radius = header_material = header_state = None
    times: list[float] = []
    ratios: list[float] = []
    errors: list[float] = []
    header_seen = False
    with_errors = False
    for number, line in enumerate(read_text(path, "data file").splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            word = _header_value(text, "particle_radius_R_m")
            if word is not None:
                try:
                    header_radius = float(word)
                except ValueError:
                    raise fail(f"the header particle_radius_R_m {word!r} is not a number.",
                               "write '# particle_radius_R_m: 3.21e-5' (metres).", number,
                               "particle_radius_R_m") from None
                _BY_NAME["radius"].check(header_radius, lambda m, f, n=number: _raise(fail(
                    "particle_radius_R_m " + m, f"write the radius in metres; {f}", n, "particle_radius_R_m")))
            if text.lstrip("# ").startswith("material:"):
                header_material = _header_value(text, "material")
            if text.lstrip("# ").startswith("state:"):
                header_state = _header_value(text, "state")
            continue
        cells = [c.strip() for c in text.split(",")]
        if not header_seen:
            header_seen = True
            if cells in (["time_s", "a_over_R"], ["time_s", "a_over_R", "a_over_R_err"]):
                with_errors = len(cells) == 3
                continue
            raise fail("should be the column header 'time_s,a_over_R' (or 'time_s,a_over_R,a_over_R_err').",
                       "add the header line; times in s, neck ratio a/R dimensionless.", number)
        try:
            t, y = float(cells[0]), float(cells[1])
            e = float(cells[2]) if with_errors else 1.0
        except (ValueError, IndexError):
            columns = "time_s,a_over_R,a_over_R_err" if with_errors else "time_s,a_over_R"
            raise fail(f"is not {'three' if with_errors else 'two'} numbers: {text[:80]!r}.",
                       f"each row is '{columns}' with plain numbers.", number) from None
        if not (math.isfinite(t) and math.isfinite(y) and math.isfinite(e)):
            raise fail("holds a non-finite value.", "remove or correct it.", number)
        if t < 0:
            raise fail(f"time {t} s is negative.", "times start at 0 s (the first contact).", number, "time_s")
        if not e > 0:
            raise fail(f"a_over_R_err = {e} is not positive.",
                       "give each point's 1-sigma error of a/R (> 0), or drop the column.", number, "a_over_R_err")
        if y < 0:
            raise fail(f"a/R = {y} is negative.", "a neck ratio is >= 0; correct the value.",
                       number)
        if y > MAX_DATA_NECK_RATIO:
            raise fail(f"a/R = {y} lies far above full coalescence (2^(1/3) = {FULL_COALESCENCE_NECK_RATIO:.3f}; "
                       f"at most {MAX_DATA_NECK_RATIO:.3f} is accepted).",
                       "give the neck radius over the particle radius a/R (not a/D, not percent).", number)
        if times and t <= times[-1]:
            raise fail(f"time {t} s does not increase (previous {times[-1]} s); times must be "
                       "strictly increasing.", "sort the rows by time and remove duplicates.", number)
        times.append(t)
        ratios.append(y)
        errors.append(e)
    if not times:
        raise fail("the data file has no data rows.", "add rows 'time_s,a_over_R' after the header.")
    chosen = radius if radius is not None else header_radius
    if chosen is None:
        raise fail("gives no particle radius.", "add radius: M to its entry in the config, or a "
                   "'# particle_radius_R_m: ...' header line.")
    return DataSet(path=path, radius=chosen, time_s=tuple(times), neck_ratio=tuple(ratios),
                   label=label or path.stem, material=header_material, state=header_state,
                   neck_ratio_err=tuple(errors) if with_errors else None)

"""YAML configuration → validated, typed objects.  Errors name the file, the line, the field and the fix.

The config is validated once, here; everything below trusts it.  Parameter names follow
GrainLearning where its users know them (num_samples, param_min, param_max, ess_target, sigma_tol).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sinterflow import materials
from sinterflow.errors import ConfigError
from sinterflow.physics.parameters import FLUID_LIMITS, FORMULATIONS, PairParameters, make_pair_parameters

CALIBRATED_PARAMETERS = ("separation_distance", "fluidity")
# Values from data/materials.yaml that a config may override, with their SI unit.
SYSTEM_KEYS = {
    "density": "kg/m^3", "stiffness_per_radius": "N/m^2", "unloading_ratio": "1", "cohesion_ratio": "1",
    "restitution": "1", "plasticity_depth": "1", "adhesion_ratio": "1/m", "timestep_fraction": "1",
}
MATERIAL_KEYS = {"surface_tension": "N/m", "compliance": "1/Pa"}


# ----------------------------------------------------------------------------- YAML with line numbers

# YAML 1.1 (PyYAML) reads an exponent without a dot, e.g. 3e-5, as text; YAML 1.2 reads it as a number.
_YAML12_FLOAT = re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$")


class Node:
    """A YAML value with the file and line it came from."""

    def __init__(self, value: Any, path: Path, line: int, name: str):
        self.value, self.path, self.line, self.name = value, path, line, name

    def __repr__(self) -> str:
        return repr(self.value)

    def error(self, message: str, fix: str | None = None) -> ConfigError:
        """A ConfigError pointing at this value."""
        return ConfigError(message, path=self.path, line=self.line, field=self.name, fix=fix)


def _convert(node: yaml.Node, path: Path, name: str) -> Node:
    line = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Node] = {}
        for key_node, value_node in node.value:
            key = str(key_node.value)
            full = f"{name}.{key}" if name else key
            if key in out:
                raise ConfigError("the key appears twice.", path=path, line=key_node.start_mark.line + 1,
                                  field=full, fix="keep one of them.")
            out[key] = _convert(value_node, path, full)
        return Node(out, path, line, name)
    if isinstance(node, yaml.SequenceNode):
        return Node([_convert(v, path, f"{name}[{i}]") for i, v in enumerate(node.value)], path, line, name)
    value = yaml.safe_load(yaml.serialize(node))
    if isinstance(value, str) and node.style is None and _YAML12_FLOAT.match(value):
        value = float(value)
    return Node(value, path, line, name)


def load_yaml(path: str | Path) -> Node:
    """Parse a YAML file into Nodes that remember their lines."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("the configuration file does not exist.", path=path,
                          fix="check the path; ready configs are in configs/.")
    try:
        root = yaml.compose(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise ConfigError(f"is not valid YAML ({getattr(exc, 'problem', exc)}).", path=path,
                          line=mark.line + 1 if mark else None, fix="correct the YAML syntax.") from None
    if root is None or not isinstance(root, yaml.MappingNode):
        raise ConfigError("must be a YAML mapping of keys to values.", path=path, line=1,
                          fix="start from one of the files in configs/.")
    return _convert(root, path, "")


class Section:
    """Typed access to a mapping node; unknown keys are errors."""

    def __init__(self, node: Node, allowed: set[str]):
        if not isinstance(node.value, dict):
            raise node.error("must be a mapping of keys to values.", fix="write key: value pairs under it.")
        self.node = node
        for key, child in node.value.items():
            if key not in allowed:
                raise ConfigError("unknown key.", path=child.path, line=child.line, field=child.name,
                                  fix=f"remove it or use one of: {', '.join(sorted(allowed))}.")

    def get(self, key: str) -> Node | None:
        return self.node.value.get(key)

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonnegative: bool = False, unit: str = "") -> float | None:
        child = self.get(key)
        if child is None:
            return default
        value = child.value
        unit_text = f" in {unit}" if unit else ""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise child.error(f"must be a number{unit_text}, got {value!r}.",
                              fix=f"write a plain SI number{unit_text}, e.g. 3.21e-5 (no unit suffix).")
        value = float(value)
        if not math.isfinite(value):
            raise child.error(f"must be finite, got {value}.")
        if positive and value <= 0:
            raise child.error(f"must be positive{unit_text}, got {value}.", fix="give a value > 0.")
        if nonnegative and value < 0:
            raise child.error(f"must not be negative{unit_text}, got {value}.", fix="give a value >= 0.")
        return value

    def integer(self, key: str, default: int, *, minimum: int | None = None) -> int:
        child = self.get(key)
        if child is None:
            return default
        if isinstance(child.value, bool) or not isinstance(child.value, int):
            raise child.error(f"must be an integer, got {child.value!r}.", fix="write a whole number, e.g. 50.")
        if minimum is not None and child.value < minimum:
            raise child.error(f"must be at least {minimum}, got {child.value}.", fix=f"give a value >= {minimum}.")
        return int(child.value)

    def choice(self, key: str, default: str, choices: tuple[str, ...]) -> str:
        child = self.get(key)
        if child is None:
            return default
        if child.value not in choices:
            raise child.error(f"must be one of {', '.join(choices)}, got {child.value!r}.",
                              fix=f"use one of {', '.join(choices)}.")
        return str(child.value)

    def string(self, key: str, default: str | None = None) -> str | None:
        child = self.get(key)
        if child is None:
            return default
        if not isinstance(child.value, (str, int, float)) or isinstance(child.value, bool):
            raise child.error(f"must be text, got {child.value!r}.", fix="write a plain text value.")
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


# ----------------------------------------------------------------------------- typed config


@dataclass(frozen=True)
class DataSet:
    """One measured neck-growth curve: file, radius and its points."""

    path: Path
    radius: float
    time_s: tuple[float, ...]
    neck_ratio: tuple[float, ...]
    label: str
    neck_ratio_err: tuple[float, ...] | None = None   # optional a_over_R_err column: 1-σ error of a/R [-]


@dataclass(frozen=True)
class ParameterBox:
    """A calibrated parameter and its prior box."""

    name: str
    param_min: float
    param_max: float
    log_scale: bool


@dataclass(frozen=True)
class CalibrationSettings:
    """The filter's settings (bayesian-filter.md)."""

    data: tuple[DataSet, ...]
    boxes: dict[str, tuple[ParameterBox, ...]]   # formulation -> parameter boxes
    num_samples: int = 50
    max_iterations: int = 10
    ess_target: float = 0.3
    tol: float = 0.05              # convergence: posterior mean/std moved < tol·std and ESS >= 1/tol²
    sigma_tol: float = 1e-4
    sigma_start: float = 0.7
    seed: int = 0
    max_components: int = 1
    covariance_type: str = "full"
    inside_box: bool = True
    skip_zero_time: bool = True

    def parameters(self, formulation: str) -> tuple[ParameterBox, ...]:
        """The boxes for a formulation."""
        return self.boxes[formulation]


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

    def values_for(self, formulation: str | None = None) -> dict[str, float]:
        """δc and C1 for a formulation: the config's, else (reference) the paper's Table 4/5."""
        formulation = formulation or self.formulation
        values = dict(self.parameter_values.get(formulation, {}))
        if len(values) < 2 and formulation == "reference":
            published = materials.published(self.material, self.state, self.radius)
            if published is not None:
                values.setdefault("fluidity", float(published["fluidity"]))
                values.setdefault("separation_distance", float(published["separation_distance"]))
        missing = [k for k in CALIBRATED_PARAMETERS if k not in values]
        if missing:
            block = "parameters" if formulation == self.formulation else f"parameters.{formulation}"
            raise ConfigError(f"gives no {', '.join(missing)} for the {formulation} formulation.", path=self.path,
                              field=block, fix=f"add {block}: {{separation_distance: M, fluidity: 1/(Pa s)}}, "
                              "or pass --fluidity and --separation-distance.")
        return values

    def pair(self, **overrides) -> PairParameters:
        """The pair parameters of this config, with optional overrides (radius, fluidity, formulation...)."""
        formulation = overrides.get("formulation") or self.formulation
        values = {"radius": self.radius, "formulation": formulation}
        if overrides.get("fluidity") is None or overrides.get("separation_distance") is None:
            values.update(self.values_for(formulation))
        values.update({k: v for k, v in overrides.items() if v is not None})
        return make_pair_parameters(system=self.system, material=self.material_values,
                                    fluid_limit=self.fluid_limit, **values)

    @property
    def fluidity(self) -> float:
        """C1 of the config's own formulation."""
        return self.values_for()["fluidity"]

    @property
    def separation_distance(self) -> float:
        """δc [m] of the config's own formulation."""
        return self.values_for()["separation_distance"]


TOP_KEYS = {"material", "state", "radius", "formulation", "fluid_limit", "parameters", "t_end",
            "output_interval", "contact", "engine", "calibration", "description"}


def load_config(path: str | Path) -> Config:
    """Load and validate a configuration file."""
    path = Path(path).resolve()
    root = Section(load_yaml(path), TOP_KEYS)
    material_node = root.get("material")
    if material_node is None:
        raise ConfigError("is missing.", path=path, field="material",
                          fix=f"name a material of data/materials.yaml ({', '.join(materials.material_names())}).")
    name = str(material_node.value)
    if name not in materials.material_names():
        raise material_node.error(f"unknown material '{name}'.",
                                  fix=f"use one of {', '.join(materials.material_names())} or add it to "
                                      "data/materials.yaml.")
    state = root.string("state", "virgin")
    system = materials.system_defaults()
    material_values = materials.material(name)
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
    formulation = root.choice("formulation", "consistent", FORMULATIONS)
    fluid_limit = root.choice("fluid_limit", "reference", FLUID_LIMITS)
    calibration = None
    cal_node = root.section("calibration", {"data", "parameters", "num_samples", "max_iterations",
                                            "ess_target", "tol", "sigma_tol", "sigma_start", "seed",
                                            "max_components", "covariance_type", "inside_box",
                                            "skip_zero_time"})
    if cal_node is not None:
        calibration = _calibration(cal_node, path)
    radius = root.number("radius", None, positive=True, unit="m")
    if radius is None and calibration is not None:
        radius = calibration.data[0].radius
    if radius is None:
        raise ConfigError("is missing.", path=path, field="radius", fix="give the particle radius in m, "
                          "e.g. radius: 32.1e-6.")
    if radius > 1e-2:
        raise root.get("radius").error(f"{radius} m is not a powder particle radius.",
                                       fix="give the radius in metres, e.g. 32.1e-6 for 32.1 µm.")
    values = _parameter_values(root, formulation)
    t_end = root.number("t_end", 20.0, positive=True, unit="s")
    output_interval = root.number("output_interval", 1.0 / 6.0, positive=True, unit="s")
    if output_interval > t_end:
        raise root.get("output_interval").error(f"({output_interval} s) is longer than t_end ({t_end} s).",
                                                    fix="shorten output_interval or lengthen t_end.")
    engine = root.section("engine", {"timeout_s"})
    timeout_s = engine.number("timeout_s", 600.0, positive=True, unit="s") if engine else 600.0
    return Config(path=path, material=name, state=state, radius=radius, formulation=formulation,
                  fluid_limit=fluid_limit, parameter_values=values,
                  t_end=t_end, output_interval=output_interval, system=system,
                  material_values=material_values, timeout_s=timeout_s, calibration=calibration,
                  raw=yaml.safe_load(path.read_text()))


def _values(sec: Section) -> dict[str, float]:
    out = {}
    for key, unit in (("fluidity", "1/(Pa s)"), ("separation_distance", "m")):
        value = sec.number(key, None, positive=True, unit=unit)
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
    params = Section(node, set(CALIBRATED_PARAMETERS))
    boxes = []
    for name in params.node.value:
        box = Section(params.get(name), {"param_min", "param_max", "log_scale"})
        lo = box.number("param_min", None, positive=True)
        hi = box.number("param_max", None, positive=True)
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


def _calibration(sec: Section, config_path: Path) -> CalibrationSettings:
    data_node = sec.get("data")
    if data_node is None or not isinstance(data_node.value, list) or not data_node.value:
        raise (data_node or sec.node).error("needs a list of measured curves.",
                                            fix="write data: [{file: PATH, radius: M}].")
    data = []
    for item in data_node.value:
        entry = Section(item, {"file", "radius", "label"})
        file_node = entry.get("file")
        if file_node is None:
            raise item.error("has no 'file'.", fix="give the measured curve's CSV path.")
        file_path = (config_path.parent / str(file_node.value)).resolve()
        radius = entry.number("radius", None, positive=True, unit="m")
        data.append(read_curve(file_path, radius=radius, node=file_node, label=entry.string("label")))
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
    ess = sec.number("ess_target", 0.3, positive=True)
    if ess >= 1.0:
        raise sec.get("ess_target").error("must lie in (0, 1).", fix="use 0.3 (GrainLearning's usual value).")
    return CalibrationSettings(
        data=tuple(data), boxes=boxes,
        num_samples=sec.integer("num_samples", 50, minimum=2),
        max_iterations=sec.integer("max_iterations", 10, minimum=1),
        ess_target=ess,
        tol=sec.number("tol", 0.05, positive=True),
        sigma_tol=sec.number("sigma_tol", 1e-4, positive=True),
        sigma_start=sec.number("sigma_start", 0.7, positive=True),
        seed=sec.integer("seed", 0, minimum=0),
        max_components=sec.integer("max_components", 1, minimum=1),
        covariance_type=sec.choice("covariance_type", "full", ("full", "tied", "diag", "spherical")),
        inside_box=sec.boolean("inside_box", True),
        skip_zero_time=sec.boolean("skip_zero_time", True),
    )


def read_curve(path: Path, *, radius: float | None = None, node: Node | None = None,
               label: str | None = None) -> DataSet:
    """Read a measured a/R(t) CSV (columns time_s, a_over_R[, a_over_R_err]; '#' header with particle_radius_R_m).

    The optional third column a_over_R_err is the 1-σ measurement error of a/R [-] per point; without it the
    calibration treats the noise level of the file as unknown and estimates it (see calibration/posterior.py).
    """
    def fail(message: str, fix: str, line: int | None = None) -> ConfigError:
        return ConfigError(message, path=path, line=line, field="a_over_R" if "a/R" in message else None, fix=fix)

    if not path.is_file():
        where = node.error if node is not None else (lambda m, fix=None: ConfigError(m, path=path, fix=fix))
        raise where(f"the data file {path} does not exist.", fix="check the path (it is relative to the "
                    "config file); the shipped measured curves are in data/neck_growth/ (see its INDEX.md).")
    header_radius = None
    times, ratios, errors = [], [], []
    header_seen = False
    with_errors = False
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            if "particle_radius_R_m:" in text:
                try:
                    header_radius = float(text.split("particle_radius_R_m:")[1].split()[0])
                except (ValueError, IndexError):
                    pass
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
            raise fail(f"is not {'three' if with_errors else 'two'} numbers: {text!r}.",
                       f"each row is '{columns}' with plain numbers.", number) from None
        if not (math.isfinite(t) and math.isfinite(y) and math.isfinite(e)):
            raise fail("holds a non-finite value.", "remove or correct it.", number)
        if not e > 0:
            raise ConfigError(f"a_over_R_err = {e} is not positive.", path=path, line=number, field="a_over_R_err",
                              fix="give each point's 1-sigma error of a/R (> 0), or drop the column.")
        if y < 0:
            raise fail(f"a/R = {y} is negative.", "a neck ratio is >= 0; correct the value.",
                       number)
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
                   label=label or path.stem, neck_ratio_err=tuple(errors) if with_errors else None)

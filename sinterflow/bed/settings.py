"""The `bed:` section of a config: a powder layer's sizes, box, deposition and sintering settings (validated once).

Every key is declared in sinterflow.config.KEYS (bed.*); the size distribution is read by
sinterflow.bed.sizes.parse_size_distribution; contact values default to data/materials.yaml (bed_contact).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sinterflow import materials
from sinterflow.errors import ConfigError

# keys read here by their declared type (KEYS), the blocks (sizes, box, box_diameters) aside
_SCALARS = ("particles", "height", "seed", "radius_classes", "gravity", "sintering_gravity", "initial_fraction",
            "settle_energy", "max_deposition_time", "timestep_fraction", "realisations", "friction",
            "rolling_friction", "deposition_youngs_modulus", "target_packing", "sampling_margin", "renderer")


@dataclass(frozen=True)
class BedSettings:
    """A validated `bed:` section (SI units)."""

    path: Path
    sizes: Any                                 # sinterflow.bed.sizes.SizeDistribution
    particles: int
    box: tuple[float, float] | None            # [Lx, Ly] [m]
    box_diameters: tuple[float, float] | None  # [nx, ny] in D50
    height: float | None                       # box height above the plate [m]
    seed: int
    radius_classes: int
    gravity: float                             # [m/s^2]
    sintering_gravity: bool
    initial_fraction: float
    settle_energy: float                       # KE per particle / (m g R) of the D50 particle [-]
    max_deposition_time: float                 # [s]
    timestep_fraction: float                   # sintering Δt / tc of the smallest radius class [-]
    realisations: int                          # sintering runs of the settled layer (sinterflow.bed.ensemble)
    friction: float
    rolling_friction: float
    tangential_ratio: float                    # kt / k1 of the sintering stage
    deposition_youngs_modulus: float           # [Pa]
    deposition_restitution: float
    target_packing: float | None
    sampling_margin: float                     # [D50]
    renderer: str

    @property
    def reference_radius(self) -> float:
        """Half the requested D50 [m]: the config's radius when it gives none."""
        return 0.5 * float(self.sizes.requested_quantiles()["d50"])


def _pair(sec, key: str, path: Path, *, integer: bool = False) -> tuple[float, float] | None:
    node = sec.get(key)
    if node is None:
        return None
    items = node.value if isinstance(node.value, list) else None
    what = "two whole numbers [nx, ny]" if integer else "two lengths [Lx, Ly] in m"
    if items is None or len(items) != 2:
        raise node.error(f"must be {what}.", fix=f"write {key}: " + ("[10, 10]." if integer else "[6.4e-4, 6.4e-4]."))
    values = []
    for item in items:
        value = item.value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or value != value \
                or value == float("inf"):
            raise item.error(f"must be a positive number, got {value!r}.", fix=f"write {key} as {what}.")
        values.append(float(value))
    return values[0], values[1]


def read_bed(sec, path: Path) -> BedSettings:
    """The bed section of the config at path (a config.Section over KEYS' bed.* keys)."""
    from sinterflow.bed.sizes import parse_size_distribution

    sizes_node = sec.get("sizes")
    if sizes_node is None:
        raise sec.node.error("has no sizes.", fix="give bed.sizes, e.g. sizes: {radius: 32.1e-6} (monodisperse) "
                             "or a log-normal {d10, d50, d90} in m.")
    sizes = parse_size_distribution(sizes_node, path)
    values = {key: sec.read(key) for key in _SCALARS}
    if values["particles"] is None:
        raise sec.node.error("has no particles.", fix="give bed.particles: N, the number of particles in the layer.")
    box = _pair(sec, "box", path)
    box_diameters = _pair(sec, "box_diameters", path)
    if (box is None) == (box_diameters is None):
        raise sec.node.error("needs exactly one of box ([Lx, Ly] in m) and box_diameters ([nx, ny] in D50)."
                             if box is None else "gives both box and box_diameters.",
                             fix="keep one: box: [6.4e-4, 6.4e-4] or box_diameters: [10, 10].")
    contact = materials.bed_contact_defaults()
    return BedSettings(
        path=path, sizes=sizes, particles=int(values["particles"]), box=box, box_diameters=box_diameters,
        height=values["height"], seed=int(values["seed"]), radius_classes=int(values["radius_classes"]),
        gravity=values["gravity"], sintering_gravity=values["sintering_gravity"],
        initial_fraction=values["initial_fraction"], settle_energy=values["settle_energy"],
        max_deposition_time=values["max_deposition_time"], timestep_fraction=values["timestep_fraction"],
        realisations=int(values["realisations"]),
        friction=contact["friction_coefficient"] if values["friction"] is None else values["friction"],
        rolling_friction=(contact["rolling_friction"] if values["rolling_friction"] is None
                          else values["rolling_friction"]),
        tangential_ratio=contact["tangential_stiffness_ratio"],
        deposition_youngs_modulus=(contact["deposition_youngs_modulus"] if values["deposition_youngs_modulus"]
                                   is None else values["deposition_youngs_modulus"]),
        deposition_restitution=contact["deposition_restitution"],
        target_packing=values["target_packing"], sampling_margin=values["sampling_margin"],
        renderer=values["renderer"],
    )


def bed_error(message: str, fix: str, settings: BedSettings, field: str) -> ConfigError:
    """A one-paragraph error about the bed section of the config."""
    return ConfigError(message, path=settings.path, field=f"bed.{field}", fix=fix)

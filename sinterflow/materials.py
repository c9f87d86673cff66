"""Materials and published parameters from data/materials.yaml (the single source of truth)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import yaml

from sinterflow.errors import ConfigError
from sinterflow.paths import DATA_DIR

MATERIALS_FILE = DATA_DIR / "materials.yaml"


@lru_cache(maxsize=4)
def load_tables(path: Path = MATERIALS_FILE) -> dict:
    """The parsed materials file."""
    with open(path) as handle:
        return yaml.safe_load(handle)


def system_defaults() -> dict[str, float]:
    """Paper Table 1 / spec section 4 system values, {name: SI value}."""
    return {name: float(entry["value"]) for name, entry in load_tables()["system"].items()}


def material(name: str) -> dict[str, float]:
    """Table 2 properties of one material, {name: SI value}."""
    materials = load_tables()["materials"]
    if name not in materials:
        raise ConfigError(f"unknown material '{name}'.", path=MATERIALS_FILE, field="material",
                          fix=f"use one of {', '.join(sorted(materials))} or add it to {MATERIALS_FILE}.")
    return {key: float(entry["value"]) for key, entry in materials[name].items() if isinstance(entry, dict)}


def material_names() -> list[str]:
    """Names of the materials in data/materials.yaml."""
    return sorted(load_tables()["materials"])


def published(material_name: str, state: str = "virgin", radius: float | None = None) -> dict | None:
    """The paper's calibrated δc and C1 (Tables 4/5, reference formulation) for a material and state."""
    rows = [r for r in load_tables()["published"] if r["material"] == material_name and r["state"] == state]
    if radius is not None and len(rows) > 1:
        rows.sort(key=lambda r: abs(r["radius"] - radius))
    return dict(rows[0]) if rows else None


def frenkel_viscosity(material_name: str, state: str = "virgin") -> float | None:
    """The paper's fitted Frenkel viscosity [Pa s], or None."""
    for row in load_tables()["frenkel_viscosity"]:
        if row["material"] == material_name and row["state"] == state:
            return float(row["value"])
    return None


def reported_times(material_name: str, state: str = "virgin", radius: float | None = None) -> dict | None:
    """The characteristic times the paper reports (spec section 7)."""
    rows = [r for r in load_tables()["reported_times"] if r["material"] == material_name and r["state"] == state]
    if radius is not None and len(rows) > 1:
        rows.sort(key=lambda r: abs(r.get("radius", radius) - radius))
    return dict(rows[0]) if rows else None

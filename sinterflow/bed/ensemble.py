"""Realisations of one settled layer, and the statistics of an ensemble of sintering runs.

A sintering powder layer is chaotic: displacing the particles of a settled layer by 1e-9 m (3e-5 R for PA12)
changes its packing fraction after 1 s by about as much as halving the time step does (README, "Powder beds",
time step).  A single trajectory is therefore not Δt-convergent, but the statistics of the layer are, and they
are what a time step must be checked on: `perturbed_layer` makes numerically equivalent starting layers (the
same settled layer, every particle moved by PERTURBATION_M in a random direction: 4 % of the settled overlaps of
the test layer, far below any physical length of the bed), and `ensemble`/`difference` give the mean, the
spread and the standard errors of an ensemble of runs.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sinterflow.decks import bed as deck
from sinterflow.errors import OutputError
from sinterflow.fileio import atomic_write_text

PERTURBATION_M = 1e-9      # m: the displacement of every particle of a perturbed realisation


def read_data_positions(path: Path, count: int | None = None) -> np.ndarray:
    """The positions [m] (N x 3, in id order) of a data file that sinterflow wrote (deck.data_file); an
    OutputError naming the file when it is not one (or, with count, holds another number of particles)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
        start = lines.index("Atoms") + 2
        rows = []
        for line in lines[start:]:
            fields = line.split()
            if len(fields) < 7:
                break
            rows.append((int(fields[0]), float(fields[4]), float(fields[5]), float(fields[6])))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise OutputError(f"{path} is not a settled layer that sinterflow wrote ({type(exc).__name__}).",
                          fix=_DATA_FIX) from None
    rows.sort()
    ids = [r[0] for r in rows]
    positions = np.array([r[1:] for r in rows], dtype=float).reshape(-1, 3)
    if ids != list(range(1, len(rows) + 1)) or (count is not None and len(rows) != count) \
            or not np.all(np.isfinite(positions)):
        raise OutputError(f"{path} does not hold the layer's {count or 'numbered'} particles with finite "
                          f"positions (it has {len(rows)}).", fix=_DATA_FIX)
    return positions


_DATA_FIX = ("delete it and run again with --resume (the deposition is run again: it is deterministic), or run "
             "into a new --output.")


def perturbed_layer(positions: np.ndarray, seed: int, amplitude: float = PERTURBATION_M) -> np.ndarray:
    """The positions with every particle moved by `amplitude` in an independent, uniformly random direction
    (seed 0: the positions unchanged, the ensemble's reference realisation)."""
    positions = np.asarray(positions, dtype=float)
    if seed == 0:
        return positions.copy()
    rng = np.random.default_rng([seed, 17])
    step = rng.normal(size=positions.shape)
    step *= amplitude / np.linalg.norm(step, axis=1, keepdims=True)
    return positions + step


def write_perturbed(source: Path, target: Path, layout: deck.Layout, density: float, seed: int,
                    amplitude: float = PERTURBATION_M) -> None:
    """Write realisation `seed` of the settled layer `source` (a settled.data) to `target`."""
    positions = perturbed_layer(read_data_positions(source, len(layout.radii)), seed, amplitude)
    title = "settled layer" if seed == 0 else \
        f"settled layer, realisation {seed} (every particle moved {amplitude:g} m)"
    atomic_write_text(Path(target), deck.data_file(positions, layout, density, title))


def ensemble(values) -> dict:
    """Mean, sample standard deviation and standard error of the mean of an ensemble's values."""
    v = np.asarray(values, dtype=float)
    n = len(v)
    sd = float(np.std(v, ddof=1)) if n > 1 else math.nan
    return {"n": n, "mean": float(np.mean(v)), "sd": sd, "se": sd / math.sqrt(n) if n > 1 else math.nan}


def difference(a: dict, b: dict) -> tuple[float, float]:
    """(mean of b - mean of a, its standard error) of two independent ensembles."""
    return b["mean"] - a["mean"], math.hypot(a["se"], b["se"])


ENSEMBLE_QUANTITIES = (("packing_fraction", "1"), ("linear_shrinkage", "1"), ("neck_ratio_mean", "1"),
                       ("coordination_mean", "1"), ("layer_height_m", "m"))


def ensemble_table(tables: list[dict[str, np.ndarray]]) -> tuple[list[tuple[str, str]], np.ndarray]:
    """(columns with units, rows): per output time, the mean, sample standard deviation and standard error of the
    mean of each ENSEMBLE_QUANTITIES column over the realisations' bed tables (same output times)."""
    times = np.asarray(tables[0]["time_s"], dtype=float)
    for table in tables[1:]:
        if not np.array_equal(np.asarray(table["time_s"], dtype=float), times):
            raise ValueError("the realisations' bed tables have other output times")
    columns = [("time_s", "s"), ("realisations", "1")]
    data = [times, np.full(len(times), float(len(tables)))]
    n = len(tables)
    for name, unit in ENSEMBLE_QUANTITIES:
        values = np.array([np.asarray(t[name], dtype=float) for t in tables])     # (realisation, time)
        sd = np.std(values, axis=0, ddof=1) if n > 1 else np.full(len(times), np.nan)
        columns += [(f"{name}_mean", unit), (f"{name}_sd", unit), (f"{name}_se", unit)]
        data += [np.mean(values, axis=0), sd, sd / math.sqrt(n)]
    return columns, np.column_stack(data)


def write_ensemble_csv(path: Path, columns: list[tuple[str, str]], rows: np.ndarray) -> None:
    """realisations.csv: the ensemble's statistics per output (SI units in the header)."""
    legend = ", ".join(f"{name} [{unit}]" for name, unit in columns)
    head = (f"# sinterflow bed: statistics over the realisations of the settled layer (realisation 0: the layer "
            f"itself, bed.csv; the others every particle moved by {PERTURBATION_M:g} m, realisations/rNNN/bed.csv); "
            "mean, sample standard deviation (sd) and standard error of the mean (se)\n"
            f"# columns: {legend}\n" + ",".join(name for name, _ in columns) + "\n")
    body = "\n".join(",".join("%.10g" % v for v in row) for row in rows)
    atomic_write_text(Path(path), head + body + "\n")

"""The result of a many-particle run: every contact's neck growth, the particles' positions, and their writers.

Ratios follow sinterflow.physics.law: a_over_R = a/D = sqrt(δ/D), D = 2R* = 2 R1 R2/(R1 + R2) (the paper's
a/R; a/R for equal spheres), a_over_Rmin = a/min(R1, R2), a_over_Rstar = a/R*, neck radius a = sqrt(δ D) [m].
ParaView opens the legacy-VTK point files vtk/particles_NNNN.vtk natively (as a file series; the JSON
particles.vtk.series gives their times) with `radius` as a point array for the Glyph filter (sphere,
scale by radius, factor 2); OVITO opens the engine's atoms.dump (LAMMPS dump with id type x y z radius).
"""

from __future__ import annotations

import gzip
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sinterflow.curve import NECK_RATIO_DEFINITION, Curve
from sinterflow.decks.particles import ContactTable, ParticleSet
from sinterflow.fileio import atomic_write_bytes, atomic_write_text, write_json
from sinterflow.physics.parameters import PairParameters

COMPRESS_ABOVE_ROWS = 200_000     # contacts.csv and positions.csv are gzipped above this many rows
CONTACT_CSV_COLUMNS = (
    ("time_s", "s"), ("id1", "1"), ("id2", "1"), ("R1_m", "m"), ("R2_m", "m"), ("overlap_m", "m"),
    ("plastic_overlap_m", "m"), ("regime", "1"), ("normal_force_N", "N"), ("neck_radius_m", "m"),
    ("a_over_R", "1"), ("a_over_Rmin", "1"), ("a_over_Rstar", "1"),
)


@dataclass
class ParticleRun:
    """Every contact and every particle of one many-particle run (SI units)."""

    particles: ParticleSet
    radius_classes: np.ndarray            # distinct radii [m]; atom type k + 1 has radius_classes[k]
    matrix: list[list[PairParameters]]    # parameters of each pair of radius classes
    time_s: np.ndarray                    # (T,)
    contacts: ContactTable
    positions: np.ndarray                 # (T, N, 3) [m]
    dt: float
    steps: int
    info: dict = field(default_factory=dict)

    @property
    def radius1(self) -> np.ndarray:
        """R1 [m] of each contact (particle id1)."""
        return self.particles.radii[self.contacts.id1 - 1]

    @property
    def radius2(self) -> np.ndarray:
        """R2 [m] of each contact (particle id2)."""
        return self.particles.radii[self.contacts.id2 - 1]

    @property
    def diameter(self) -> np.ndarray:
        """D = 2R* [m] of each contact (R for equal spheres, exactly)."""
        r1, r2 = self.radius1, self.radius2
        return np.where(r1 == r2, r1, 2.0 * r1 * r2 / (r1 + r2))

    @property
    def overlap(self) -> np.ndarray:
        """δ [m], (C, T); 0 where not in contact."""
        return np.where(self.contacts.in_contact, self.contacts.values["overlap"], 0.0)

    @property
    def neck_ratio(self) -> np.ndarray:
        """a/D = sqrt(δ/D), the paper's a/R, (C, T)."""
        return np.sqrt(np.maximum(self.overlap, 0.0) / self.diameter[:, None])

    @property
    def neck_radius(self) -> np.ndarray:
        """a = (a/D) D [m], (C, T)."""
        return self.neck_ratio * self.diameter[:, None]

    def pair_parameters(self, contact: int) -> PairParameters:
        """The law's parameters of one contact."""
        classes = list(self.radius_classes)
        i = classes.index(self.radius1[contact])
        j = classes.index(self.radius2[contact])
        return self.matrix[i][j]

    def curve(self, contact: int) -> Curve:
        """One contact as a Curve (the pair's derived times and writers apply)."""
        c = self.contacts
        return Curve(params=self.pair_parameters(contact), time_s=self.time_s,
                     neck_ratio=self.neck_ratio[contact], regime=c.values["regime"][contact].astype(int),
                     plastic_overlap=c.values["plastic_overlap"][contact],
                     normal_force=c.values["normal_force"][contact], overlap=self.overlap[contact],
                     in_contact=c.in_contact[contact], dt=self.dt, steps=self.steps, info=dict(self.info))

    def edge_lengths(self) -> np.ndarray:
        """Extent of the particle centres along x, y, z [m], (T, 3): a block's edge length between centres."""
        return self.positions.max(axis=1) - self.positions.min(axis=1)

    def summary(self) -> dict:
        """Counts, final neck ratios and the block's shrinkage, for summary.json."""
        c = self.contacts
        ratio = np.where(c.in_contact, self.neck_ratio, np.nan)
        lengths = self.edge_lengths()
        free = [axis for axis in range(3) if not self.particles.periodic[axis] and lengths[0, axis] > 0]
        shrinkage = (lengths[0] - lengths[-1]) / np.where(lengths[0] > 0, lengths[0], np.nan)
        count = c.in_contact.sum(axis=0)
        return {
            "particles": len(self.particles),
            "source": self.particles.source,
            "boundary": ["periodic" if p else "free" for p in self.particles.periodic],
            "radius_classes_m": self.radius_classes.tolist(),
            "contacts_initial": int(count[0]), "contacts_final": int(count[-1]),
            "contacts_ever": int(len(c.id1)),
            "contacts_opened": int(np.sum(c.in_contact[:, 0] & ~c.in_contact[:, -1])),   # initial ones lost
            "coordination_final": float(2.0 * count[-1] / len(self.particles)),
            "neck_ratio_definition": NECK_RATIO_DEFINITION,
            "final_neck_ratio": {"mean": float(np.nanmean(ratio[:, -1])), "min": float(np.nanmin(ratio[:, -1])),
                                 "max": float(np.nanmax(ratio[:, -1]))},
            "edge_length_initial_m": lengths[0].tolist(), "edge_length_final_m": lengths[-1].tolist(),
            "linear_shrinkage_final": {"xyz"[a]: float(shrinkage[a]) for a in free},
            "shrinkage_definition": "(L0 - L)/L0, L the extent of the particle centres along a free axis",
        }


def _format_rows(table: np.ndarray, fmt: str) -> list[str]:
    """One CSV line per row of a float table (plain Python floats format several times faster than numpy's)."""
    return [fmt % row for row in map(tuple, table.tolist())]


def _csv_bytes(path_stem: Path, header: list[str], rows: list[str]) -> tuple[Path, bytes | str]:
    text = "\n".join(header + rows) + "\n"
    if len(rows) > COMPRESS_ABOVE_ROWS:
        buffer = io.BytesIO()
        with gzip.GzipFile(fileobj=buffer, mode="wb", mtime=0, compresslevel=1) as handle:   # speed over size
            handle.write(text.encode())
        return path_stem.with_suffix(".csv.gz"), buffer.getvalue()
    return path_stem.with_suffix(".csv"), text


def _write(path: Path, payload: bytes | str) -> None:
    if isinstance(payload, bytes):
        atomic_write_bytes(path, payload)
    else:
        atomic_write_text(path, payload)


def write_contacts_csv(run: ParticleRun, output_dir: Path) -> str:
    """contacts.csv (gzipped when large): one row per contact per output while in contact."""
    c = run.contacts
    output, m = np.nonzero(c.in_contact.T)      # rows ordered by output, then by contact
    neck = run.neck_radius[m, output]
    r1, r2 = run.radius1[m], run.radius2[m]
    table = np.column_stack([run.time_s[output], c.id1[m], c.id2[m], r1, r2, c.values["overlap"][m, output],
                             c.values["plastic_overlap"][m, output], c.values["regime"][m, output],
                             c.values["normal_force"][m, output], neck, run.neck_ratio[m, output],
                             neck / np.minimum(r1, r2), neck / (run.diameter[m] / 2.0)])
    rows = _format_rows(table, "%.10g,%d,%d,%.10g,%.10g,%.10g,%.10g,%d,%.10g,%.10g,%.10g,%.10g,%.10g")
    header = ["# sinterflow per-contact neck growth of a many-particle run (one row per contact and output)",
              "# units: " + ", ".join(f"{n} [{u}]" for n, u in CONTACT_CSV_COLUMNS),
              f"# ratios: {NECK_RATIO_DEFINITION}",
              "# regime: 1 adhesive (JKR), 2 visco-elastic, 3 viscous; normal_force_N is f_n without the adhesion",
              ",".join(n for n, _ in CONTACT_CSV_COLUMNS)]
    path, payload = _csv_bytes(output_dir / "contacts", header, rows)
    _write(path, payload)
    return path.name


def write_positions_csv(run: ParticleRun, output_dir: Path) -> str:
    """positions.csv (gzipped when large): every particle's centre at every output."""
    n = len(run.particles)
    table = np.column_stack([np.repeat(run.time_s, n), np.tile(np.arange(1, n + 1), len(run.time_s)),
                             run.positions.reshape(-1, 3), np.tile(run.particles.radii, len(run.time_s))])
    rows = _format_rows(table, "%.10g,%d,%.17g,%.17g,%.17g,%.10g")
    header = ["# sinterflow particle centres of a many-particle run",
              "# units: time_s [s], id [1], x_m [m], y_m [m], z_m [m], radius_m [m]", "time_s,id,x_m,y_m,z_m,radius_m"]
    path, payload = _csv_bytes(output_dir / "positions", header, rows)
    _write(path, payload)
    return path.name


def write_block_csv(run: ParticleRun, output_dir: Path) -> str:
    """block.csv: contacts, neck-ratio statistics and edge lengths per output."""
    c = run.contacts
    ratio = np.where(c.in_contact, run.neck_ratio, np.nan)
    lengths = run.edge_lengths()
    rows = []
    for k, t in enumerate(run.time_s):
        column = ratio[:, k]
        has = np.isfinite(column).any()
        stats = (np.nanmean(column), np.nanmin(column), np.nanmax(column)) if has else (np.nan,) * 3
        rows.append(f"{t:.10g},{int(c.in_contact[:, k].sum())}," + ",".join(f"{v:.10g}" for v in stats) + ","
                    + ",".join(f"{v:.17g}" for v in lengths[k]))
    header = ["# sinterflow many-particle run: per output",
              "# units: time_s [s], contacts [1], a_over_R_mean/min/max [1] (a/D, see contacts.csv), "
              "Lx_m, Ly_m, Lz_m [m] (extent of the particle centres)",
              "time_s,contacts,a_over_R_mean,a_over_R_min,a_over_R_max,Lx_m,Ly_m,Lz_m"]
    atomic_write_text(output_dir / "block.csv", "\n".join(header + rows) + "\n")
    return "block.csv"


def vtk_points(positions: np.ndarray, radii: np.ndarray, time_s: float) -> str:
    """A legacy-VTK (ASCII) polydata of the particle centres with point arrays id and radius [m]."""
    n = len(radii)
    lines = ["# vtk DataFile Version 3.0", f"sinterflow particles at t = {time_s:.10g} s (SI units)", "ASCII",
             "DATASET POLYDATA", f"POINTS {n} double"]
    lines += ["%.17g %.17g %.17g" % xyz for xyz in map(tuple, positions.tolist())]
    lines.append(f"VERTICES {n} {2 * n}")
    lines += [f"1 {i}" for i in range(n)]
    lines += [f"POINT_DATA {n}", "SCALARS radius double 1", "LOOKUP_TABLE default"]
    lines += ["%.17g" % r for r in radii.tolist()]
    lines += ["SCALARS id int 1", "LOOKUP_TABLE default"] + [str(i + 1) for i in range(n)]
    return "\n".join(lines) + "\n"


def write_vtk_series(run: ParticleRun, output_dir: Path) -> str:
    """vtk/particles_NNNN.vtk per output and vtk/particles.vtk.series (ParaView's JSON list of times)."""
    folder = output_dir / "vtk"
    folder.mkdir(exist_ok=True)
    entries = []
    for k, t in enumerate(run.time_s):
        name = f"particles_{k:04d}.vtk"
        atomic_write_text(folder / name, vtk_points(run.positions[k], run.particles.radii, float(t)))
        entries.append({"name": name, "time": float(t)})
    write_json(folder / "particles.vtk.series", {"file-series-version": "1.0", "files": entries})
    return "vtk/particles.vtk.series"


def write_particle_results(run: ParticleRun, output_dir: Path) -> dict[str, str]:
    """Every result file of a many-particle run; returns {kind: file name}."""
    output_dir = Path(output_dir)
    return {"contacts": write_contacts_csv(run, output_dir), "positions": write_positions_csv(run, output_dir),
            "block": write_block_csv(run, output_dir), "paraview": write_vtk_series(run, output_dir)}

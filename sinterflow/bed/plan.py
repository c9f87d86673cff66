"""Everything a bed run needs, decided and checked before the engine starts: radii, box, classes, time steps,
the force scale.

Force scale (README "Powder beds"): the law's rate depends on fn/Fa, and Fa is a numerical scale set by the
pair's k1 = 10 N/m² D (≈ 4.5e-12 N for PA12 at R = 32 µm), far below a particle's weight (≈ 1.4e-9 N) and the
physical surface-tension force π γ D (≈ 4e-6 N). Forces that are not the law's own therefore enter the
sintering stage multiplied by s = Fa/(π γ D) of the reference pair (D = D50 of the request): gravity
becomes g s, so that the weight against the contacts' adhesion is the physical weight against π γ D. The
deposition is a separate, non-sintering stage under the real g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sinterflow.bed.settings import BedSettings, bed_error
from sinterflow.config import Config, check_run
from sinterflow.decks import bed as deck
from sinterflow.errors import ConfigError
from sinterflow.physics.contact import law_constants
from sinterflow.physics.parameters import PairParameters, sphere_mass, time_grid

DEPOSITION_TIMESTEP_FRACTION = 0.02       # Δt = tc/50 of the Hertz collision at the fall's impact speed
RAYLEIGH_FRACTION = 0.2                   # and at most 20 % of the Rayleigh time (LIGGGHTS' own check)
SETTLE_CHECK_TIME = 2e-3                  # [s] between the kinetic-energy checks of the settling loop


@dataclass(frozen=True)
class BedPlan:
    """A bed run, fully decided: sampled radii, layout, parameters, time grids (SI units)."""

    settings: BedSettings
    radii: np.ndarray
    layout: deck.Layout
    matrix: list[list[PairParameters]]       # law parameters per pair of radius classes
    reference: PairParameters                # the pair at the requested D50 (force scale)
    force_scale: float                       # s = Fa / (pi gamma D) of the reference pair
    fill_height: float                       # [m] the loose fill's height
    deposition_dt: float
    fall_steps: int
    settle_chunk: int
    settle_chunks: int
    settle_threshold_J: float
    dt: float                                # sintering Δt
    steps_per_output: int
    outputs: int
    output_interval: float
    poisson_ratio: float
    lateral: str = "periodic"

    @property
    def box_xy(self) -> tuple[float, float]:
        """(Lx, Ly) [m]."""
        box = self.layout.box
        return float(box[0, 1] - box[0, 0]), float(box[1, 1] - box[1, 0])

    @property
    def sintering_gravity(self) -> float | None:
        """g s [m/s^2] of the sintering stage, None when gravity is off there."""
        if not self.settings.sintering_gravity or self.settings.gravity == 0.0:
            return None
        return self.settings.gravity * self.force_scale

    def sinter_box(self) -> np.ndarray:
        """The sintering stage's box [m]: the deposition's, or (lateral 'free') one reaching beyond the layer."""
        box = self.layout.box.copy()
        if self.lateral == "free":
            lx, ly = self.box_xy
            box[0] = [box[0, 0] - lx, box[0, 1] + lx]
            box[1] = [box[1, 0] - ly, box[1, 1] + ly]
        return box

    @property
    def total_steps(self) -> int:
        """Engine steps of the whole run at most: deposition (fall, settling) and sintering."""
        return self.fall_steps + self.settle_chunk * self.settle_chunks + self.final_step

    @property
    def final_step(self) -> int:
        """The last step of the sintering stage."""
        return self.steps_per_output * self.outputs


def hertz_collision_time(radius: float, density: float, youngs_modulus: float, poisson_ratio: float,
                         speed: float) -> float:
    """Duration [s] of a Hertz collision of two equal spheres at the relative speed [m/s]."""
    m_eff = 0.5 * sphere_mass(density, radius)
    r_eff = 0.5 * radius
    e_eff = youngs_modulus / (2.0 * (1.0 - poisson_ratio**2))
    return 2.87 * (m_eff**2 / (r_eff * e_eff**2 * speed)) ** 0.2


def rayleigh_time(radius: float, density: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time [s] of a sphere: pi R sqrt(rho/G) / (0.1631 nu + 0.8766)."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def force_scale(p: PairParameters) -> float:
    """s = Fa / (pi gamma D): the model's adhesive force over the physical surface-tension force."""
    return law_constants(p).adhesive_force / (math.pi * p.surface_tension * p.diameter)


def make_plan(cfg: Config, *, fluidity: float | None = None, separation_distance: float | None = None,
              formulation: str | None = None, lateral: str = "periodic") -> BedPlan:
    """Sample the radii and decide the layout and time steps; ConfigError for a bed that cannot be run."""
    s = cfg.bed
    rng = np.random.default_rng(s.seed)
    radii = np.asarray(s.sizes.sample_radii(s.particles, rng), dtype=float)
    if radii.shape != (s.particles,) or not np.all(np.isfinite(radii)) or not np.all(radii > 0):
        raise bed_error("the size distribution gave radii that are not positive and finite.",
                        "check bed.sizes (sizes in m, > 0).", s, "sizes")
    rmax = float(np.max(radii))
    if s.box is not None:
        size = s.box
        field = "box"
    else:
        from sinterflow.bed.sizes import volume_quantiles

        d50 = float(volume_quantiles(radii)["d50"])
        size = (s.box_diameters[0] * d50, s.box_diameters[1] * d50)
        field = "box_diameters"
    if min(size) < 2.0 * rmax:
        raise bed_error(f"the box {size[0]:.4g} m x {size[1]:.4g} m is smaller than the largest sampled particle "
                        f"(diameter {2 * rmax:.4g} m); a periodic box must be wider than every particle.",
                        f"widen bed.{field} to at least {2 * rmax:.4g} m (several D90 for a layer worth "
                        "measuring), or truncate the size distribution.", s, field)
    volume = float(np.sum(4.0 / 3.0 * math.pi * radii**3))
    fill_height = volume / (s.initial_fraction * size[0] * size[1]) + 2.0 * rmax
    height = s.height if s.height is not None else fill_height + 4.0 * rmax
    if fill_height + rmax > height:
        most = int(s.initial_fraction * size[0] * size[1] * (height - 3.0 * rmax) / (volume / len(radii)))
        raise bed_error(f"more particles than fit: {s.particles} particles need a loose fill "
                        f"{fill_height:.4g} m high at bed.initial_fraction {s.initial_fraction:g}, but bed.height is "
                        f"{height:.4g} m (about {max(most, 0)} fit).",
                        f"raise bed.height above {fill_height + rmax:.4g} m, lower bed.particles, or widen the "
                        "box.", s, "height")
    from sinterflow.bed.figures import check_renderer

    try:
        check_renderer(s.renderer)
    except ConfigError as exc:
        raise bed_error(str(exc).split(": ", 1)[-1], exc.fix or "use renderer: auto.", s, "renderer") from None
    class_radii, types = deck.radius_classes(radii, s.radius_classes)
    factory = cfg.pair_for_radii(fluidity=fluidity, separation_distance=separation_distance,
                                 formulation=formulation)
    matrix = [[factory(float(a), float(b)) for b in class_radii] for a in class_radii]
    # the bed's own fraction of tc (bed.timestep_fraction; tc/100 by default, half the pairs' step: README,
    # Powder beds),
    # checked as a pair's run is (steps bounded, outputs no finer than a step)
    matrix = [[p.with_values(timestep_fraction=s.timestep_fraction) for p in row] for row in matrix]
    smallest = matrix[0][0]
    try:
        check_run(smallest, cfg.t_end, cfg.output_interval, path=cfg.path)
    except ConfigError as exc:
        if "engine steps" not in exc.message:
            raise
        raise bed_error(exc.message, f"raise bed.timestep_fraction (now {s.timestep_fraction:g}), or "
                        f"{exc.fix}", s, "timestep_fraction") from None
    dt, per_output, outputs = min((time_grid(p, cfg.t_end, cfg.output_interval) for row in matrix for p in row),
                                  key=lambda g: g[0])
    reference = factory(s.reference_radius, s.reference_radius)
    poisson = float(cfg.material_values.get("poisson_ratio", 0.3))
    density = smallest.density
    speed = math.sqrt(2.0 * max(s.gravity, 1e-3) * fill_height)
    rmin = float(np.min(radii))
    dep_dt = min(DEPOSITION_TIMESTEP_FRACTION * hertz_collision_time(rmin, density, s.deposition_youngs_modulus,
                                                                     poisson, speed),
                 RAYLEIGH_FRACTION * rayleigh_time(rmin, density, s.deposition_youngs_modulus, poisson))
    fall_time = math.sqrt(2.0 * fill_height / max(s.gravity, 1e-3))
    chunk = max(1, int(round(SETTLE_CHECK_TIME / dep_dt)))
    fall_steps = int(math.ceil(fall_time / dep_dt))
    chunks = max(1, int(math.ceil((s.max_deposition_time - fall_time) / (chunk * dep_dt))))
    r50 = s.reference_radius
    threshold = s.settle_energy * s.particles * sphere_mass(density, r50) * max(s.gravity, 1e-3) * r50
    box = np.array([[0.0, size[0]], [0.0, size[1]], [deck.PLATE_Z, deck.PLATE_Z + height]])
    layout = deck.Layout(radii=radii, types=types, class_radii=class_radii, box=box)
    return BedPlan(settings=s, radii=radii, layout=layout, matrix=matrix, reference=reference,
                   force_scale=force_scale(reference), fill_height=fill_height, deposition_dt=dep_dt,
                   fall_steps=fall_steps, settle_chunk=chunk, settle_chunks=chunks, settle_threshold_J=threshold,
                   dt=dt, steps_per_output=per_output, outputs=outputs, output_interval=cfg.output_interval,
                   poisson_ratio=poisson, lateral=lateral)

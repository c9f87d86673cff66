"""The contact-law parameters of one particle pair, derived once from material and system values."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

FORMULATIONS = ("reference", "consistent")
FLUID_LIMITS = ("reference", "paper")  # spec 2 step 1: k2max/(k2max-k1) phi_f D, or phi_f D


@dataclass(frozen=True)
class PairParameters:
    """Everything the sintering contact law needs for two equal spheres (SI units)."""

    radius: float                 # R [m], both particles
    density: float                # [kg/m^3]
    loading_stiffness: float      # k1 [N/m]
    unloading_ratio: float        # k2max / k1 [-]
    cohesion_ratio: float         # kc / k1 [-]
    plasticity_depth: float       # phi_f [-]
    damping: float                # gamma_n [kg/s]
    adhesion: float               # f_a, adhesion per unit length [N/m] (reference formulation)
    surface_tension: float        # gamma [N/m]
    compliance: float             # C0 [1/Pa]
    fluidity: float               # C1 [1/(Pa s)] (consistent) or the reference's nominal unit
    separation_distance: float    # delta_c [m]
    formulation: str              # "reference" or "consistent"
    fluid_limit: str              # "reference" or "paper"
    restitution: float            # e [-], the source of `damping`
    timestep_fraction: float      # dt / tc [-]

    @property
    def mass(self) -> float:
        """Mass of one particle [kg]."""
        return self.density * 4.0 / 3.0 * math.pi * self.radius**3

    @property
    def collision_time(self) -> float:
        """tc = pi / sqrt(k1/(m/2) - (gamma_n/m)^2) [s] (spec 2)."""
        m = self.mass
        return math.pi / math.sqrt(self.loading_stiffness / (0.5 * m) - (self.damping / m) ** 2)

    def to_dict(self) -> dict:
        """Plain SI values, for summaries."""
        return asdict(self)

    def with_values(self, **changes) -> PairParameters:
        """A copy with some values replaced (damping follows a changed radius, stiffness or density)."""
        updated = replace(self, **changes)
        if {"radius", "density", "loading_stiffness", "restitution"} & changes.keys() and "damping" not in changes:
            updated = replace(updated, damping=restitution_damping(updated.restitution, updated.mass,
                                                                     updated.loading_stiffness))
        return updated


def restitution_damping(restitution: float, mass: float, stiffness: float) -> float:
    """gamma_n = -ln(e) sqrt(2 m k1 / (pi^2 + ln^2 e)) [kg/s] (spec 2)."""
    log_e = math.log(restitution)
    return -log_e * math.sqrt(2.0 * mass * stiffness / (math.pi**2 + log_e**2))


def make_pair_parameters(*, radius: float, system: dict[str, float], material: dict[str, float],
                         fluidity: float, separation_distance: float, formulation: str,
                         fluid_limit: str = "reference") -> PairParameters:
    """Pair parameters from Table-1 system values and Table-2 material values."""
    density = system["density"]
    k1 = system["stiffness_per_radius"] * radius
    mass = density * 4.0 / 3.0 * math.pi * radius**3
    return PairParameters(
        radius=radius,
        density=density,
        loading_stiffness=k1,
        unloading_ratio=system["unloading_ratio"],
        cohesion_ratio=system["cohesion_ratio"],
        plasticity_depth=system["plasticity_depth"],
        damping=restitution_damping(system["restitution"], mass, k1),
        adhesion=system["adhesion_ratio"] * k1,
        surface_tension=material["surface_tension"],
        compliance=material["compliance"],
        fluidity=fluidity,
        separation_distance=separation_distance,
        formulation=formulation,
        fluid_limit=fluid_limit,
        restitution=system["restitution"],
        timestep_fraction=system["timestep_fraction"],
    )


def time_grid(params: PairParameters, t_end: float, output_interval: float) -> tuple[float, int, int]:
    """(dt, steps per output, number of outputs): dt <= fraction*tc and outputs land on exact steps."""
    per_output = max(1, math.ceil(output_interval / (params.timestep_fraction * params.collision_time)))
    dt = output_interval / per_output
    # whole output intervals covering t_end (t_end itself when it is a multiple of the interval)
    outputs = max(1, math.ceil(t_end / output_interval - 1e-9))
    return dt, per_output, outputs

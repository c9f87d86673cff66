"""The contact-law parameters of one particle pair, derived once from material and system values.

Two radii: R1 = `radius`, R2 = `radius2` (None: equal spheres). The law uses R* = R1 R2/(R1 + R2) and
D = 2 R* (sinterflow.physics.law); the loading stiffness is k1 = (stiffness per radius) · D, which is the
paper's k1 ∝ R for equal spheres, and damping and collision time use the reduced mass. With
`mass_conservation` the radii grow in the run (sinterflow.physics.doublet); every value here, and every
constant of the law, stays that of the initial radii R1, R2.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from sinterflow.physics import law
from sinterflow.physics.temperature import FactorTable

FORMULATIONS = ("reference", "consistent")
FLUID_LIMITS = ("reference", "paper")  # spec 2 step 1: k2max/(k2max-k1) phi_f D, or phi_f D
# every step is also at most this fraction of the stiff collision time tc2 (at k2max): the explicit update of a
# fully merged contact, whose stiffness is k2max, turns unstable between tc2/3.6 and tc2/3.1 (k2max = 10 k1:
# tc/14 runs, tc/12 does not; README "Speed").  At k2max = 10 k1 (every shipped config) tc2/5 = tc/19.3 is
# looser than both steps, so it changes no shipped run; k2max = 30 k1 ran unstable at tc/20 before it.
STIFF_TIMESTEP_FRACTION = 0.2


@dataclass(frozen=True)
class PairParameters:
    """Everything the sintering contact law needs for one pair of spheres (SI units)."""

    radius: float                 # R1 [m] (both particles when radius2 is None)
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
    timestep_fraction: float      # dt / tc [-] (the whole run, or its first collision times when a later step is set)
    radius2: float | None = None  # R2 [m]; None: equal spheres
    mass_conservation: bool = False   # the radii grow so that each particle keeps its volume (doublet.py)
    # temperature program: C1(t)/C1_ref and gamma(t)/gamma_ref at knots (None: isothermal, C1 and gamma constant)
    temperature_factors: FactorTable | None = None
    # the step after the first collision times (step_schedule): dt_late / tc [-]; None or <= timestep_fraction:
    # one step throughout
    late_timestep_fraction: float | None = None
    early_collision_times: float = 100.0   # the first step lasts at least this many tc, in whole output intervals
    stiff_timestep_fraction: float = STIFF_TIMESTEP_FRACTION   # every dt <= this * stiff_collision_time [-]

    def __post_init__(self):
        if isinstance(self.temperature_factors, dict):   # from to_dict() (executors send plain data)
            object.__setattr__(self, "temperature_factors", FactorTable(**self.temperature_factors))

    @property
    def second_radius(self) -> float:
        """R2 [m] (R1 for equal spheres)."""
        return self.radius if self.radius2 is None else self.radius2

    @property
    def equal(self) -> bool:
        """Whether both spheres have the same radius."""
        return self.second_radius == self.radius

    @property
    def effective_radius(self) -> float:
        """R* = R1 R2/(R1 + R2) [m]."""
        return law.effective_radius(self.radius, self.second_radius)

    @property
    def diameter(self) -> float:
        """D = 2 R* [m] (= R for equal spheres): the paper's a/R is sqrt(δ/D)."""
        return law.contact_diameter(self.radius, self.second_radius)

    @property
    def min_radius(self) -> float:
        """R_min [m]."""
        return min(self.radius, self.second_radius)

    @property
    def mass(self) -> float:
        """Mass of the first particle (radius R1) [kg]."""
        return sphere_mass(self.density, self.radius)

    @property
    def pair_mass(self) -> float:
        """Twice the reduced mass, 2 m1 m2/(m1 + m2) [kg] (= m for equal spheres)."""
        return pair_mass(self.density, self.radius, self.second_radius)

    @property
    def collision_time(self) -> float:
        """tc = pi / sqrt(k1/m_red - (gamma_n/(2 m_red))^2) [s] (spec 2; m_red = m/2 for equal spheres)."""
        m = self.pair_mass
        return math.pi / math.sqrt(self.loading_stiffness / (0.5 * m) - (self.damping / m) ** 2)

    @property
    def stiff_collision_time(self) -> float:
        """tc2: the collision time at the contact's stiffest branch, max(k2max, kc) (k2max = unloading_ratio * k1,
        on which a fully merged contact unloads, spec 2 step 2; kc = cohesion_ratio * k1, the cohesion branch of
        step 5), with the same damping [s]."""
        m = self.pair_mass
        stiffest = max(self.unloading_ratio, self.cohesion_ratio) * self.loading_stiffness
        return math.pi / math.sqrt(stiffest / (0.5 * m) - (self.damping / m) ** 2)

    def step_bound(self, fraction: float) -> float:
        """The largest step allowed by a fraction of tc: min(fraction * tc, stiff_timestep_fraction * tc2) [s]."""
        return min(fraction * self.collision_time, self.stiff_timestep_fraction * self.stiff_collision_time)

    def to_dict(self) -> dict:
        """Plain SI values, for summaries."""
        return asdict(self)

    def halved_steps(self) -> PairParameters:
        """The same pair with every time-step fraction halved (the Δt-convergence check)."""
        late = self.late_timestep_fraction
        return self.with_values(timestep_fraction=self.timestep_fraction / 2,
                                late_timestep_fraction=None if late is None else late / 2,
                                stiff_timestep_fraction=self.stiff_timestep_fraction / 2)

    def for_radii(self, radius1: float, radius2: float) -> PairParameters:
        """The same material and law for spheres R1, R2 [m]: k1 and f_a scale with D, damping with the mass."""
        second = None if radius2 == radius1 else radius2
        if radius1 == self.radius and second == self.radius2:
            return self
        scale = law.contact_diameter(radius1, radius2) / self.diameter
        return self.with_values(radius=radius1, radius2=second, loading_stiffness=self.loading_stiffness * scale,
                                adhesion=self.adhesion * scale)

    def with_values(self, **changes) -> PairParameters:
        """A copy with some values replaced (damping follows a changed radius, stiffness or density)."""
        updated = replace(self, **changes)
        if {"radius", "radius2", "density", "loading_stiffness", "restitution"} & changes.keys() \
                and "damping" not in changes:
            updated = replace(updated, damping=restitution_damping(updated.restitution, updated.pair_mass,
                                                                     updated.loading_stiffness))
        return updated


def sphere_mass(density: float, radius: float) -> float:
    """4/3 pi R^3 rho [kg]."""
    return density * 4.0 / 3.0 * math.pi * radius**3


def pair_mass(density: float, radius1: float, radius2: float) -> float:
    """2 m1 m2/(m1 + m2) [kg]: twice the reduced mass (exactly m for equal spheres)."""
    m1 = sphere_mass(density, radius1)
    if radius1 == radius2:
        return m1
    m2 = sphere_mass(density, radius2)
    return 2.0 * m1 * m2 / (m1 + m2)


def restitution_damping(restitution: float, mass: float, stiffness: float) -> float:
    """gamma_n = -ln(e) sqrt(2 m k1 / (pi^2 + ln^2 e)) [kg/s] with m = 2 m_red (spec 2)."""
    log_e = math.log(restitution)
    return -log_e * math.sqrt(2.0 * mass * stiffness / (math.pi**2 + log_e**2))


def make_pair_parameters(*, radius: float, system: dict[str, float], material: dict[str, float],
                         fluidity: float, separation_distance: float, formulation: str,
                         fluid_limit: str = "reference", radius2: float | None = None,
                         mass_conservation: bool = False,
                         temperature_factors: FactorTable | None = None) -> PairParameters:
    """Pair parameters from Table-1 system values and Table-2 material values (radius2: R2 [m], None = R1;
    mass_conservation: the radii grow so that each particle keeps its volume; temperature_factors: the
    tabulated temperature program, None for an isothermal pair)."""
    density = system["density"]
    if radius2 == radius:
        radius2 = None
    second = radius if radius2 is None else radius2
    k1 = system["stiffness_per_radius"] * law.contact_diameter(radius, second)
    mass = pair_mass(density, radius, second)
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
        radius2=radius2,
        mass_conservation=mass_conservation,
        temperature_factors=temperature_factors,
        late_timestep_fraction=system.get("late_timestep_fraction"),
        early_collision_times=system.get("early_collision_times", 100.0),
    )


def time_grid(params: PairParameters, t_end: float, output_interval: float) -> tuple[float, int, int]:
    """(dt, steps per output, number of outputs): dt <= fraction*tc (and <= the stiff bound, step_bound) and
    outputs land on exact steps."""
    per_output = max(1, math.ceil(output_interval / params.step_bound(params.timestep_fraction)))
    dt = output_interval / per_output
    # whole output intervals covering t_end (t_end itself when it is a multiple of the interval)
    outputs = max(1, math.ceil(t_end / output_interval - 1e-9))
    return dt, per_output, outputs


@dataclass(frozen=True)
class StepSchedule:
    """A pair run's time steps: dt for the first `early_outputs` outputs, then dt_late (SI units).

    Every output interval holds a whole number of steps (per_output, then per_output_late), so outputs land
    on exact multiples of the interval; per_output is a multiple of per_output_late, so that the dump's step
    frequency can change at the switch and still fall on every output.  early_outputs == outputs: one step.
    """

    dt: float
    per_output: int
    outputs: int
    early_outputs: int
    dt_late: float
    per_output_late: int

    @property
    def constant(self) -> bool:
        """Whether the run keeps one step throughout."""
        return self.early_outputs >= self.outputs

    def step_at(self, output: int) -> int:
        """The engine step of output k (0 ... outputs)."""
        early = min(output, self.early_outputs)
        return early * self.per_output + max(0, output - self.early_outputs) * self.per_output_late

    def steps(self, outputs: int):
        """The engine steps of outputs 0 ... outputs (a numpy array)."""
        import numpy as np

        return np.array([self.step_at(k) for k in range(outputs + 1)], dtype=np.int64)

    def output_of_step(self, step: int) -> int:
        """The output whose step this is (the last one at or before it)."""
        boundary = self.early_outputs * self.per_output
        if step <= boundary or self.constant:
            return step // self.per_output
        return self.early_outputs + (step - boundary) // self.per_output_late

    def to_dict(self) -> dict:
        """Plain values, for summaries."""
        return {"timestep_s": self.dt, "late_timestep_s": None if self.constant else self.dt_late,
                "late_from_output": None if self.constant else self.early_outputs,
                "steps_per_output": self.per_output,
                "late_steps_per_output": None if self.constant else self.per_output_late}


def step_schedule(params: PairParameters, t_end: float, output_interval: float) -> StepSchedule:
    """The steps of a pair run: time_grid's dt for the first collision times, then the larger late step.

    The first `early_collision_times` tc (in whole output intervals) carry the adhesive collision and its
    damped rebound, which need dt <= timestep_fraction * tc; after them the pair creeps quasi-statically and
    dt_late <= late_timestep_fraction * tc is as accurate (README "Speed": halving both changes a/R by less
    than 1e-4 for every shipped config).  A pair with a temperature program keeps one step (the engine reads
    the program at ntimestep * dt), as does one without a late fraction or with one no larger than the first.
    """
    dt, per_output, outputs = time_grid(params, t_end, output_interval)
    late = params.late_timestep_fraction
    tc = params.collision_time
    if late is None or late <= params.timestep_fraction or params.temperature_factors is not None:
        return StepSchedule(dt, per_output, outputs, outputs, dt, per_output)
    late_step = params.step_bound(late)
    if late_step <= params.step_bound(params.timestep_fraction):   # the stiff bound holds both: one step
        return StepSchedule(dt, per_output, outputs, outputs, dt, per_output)
    early = max(1, math.ceil(params.early_collision_times * tc / output_interval - 1e-9))
    if early >= outputs:
        return StepSchedule(dt, per_output, outputs, outputs, dt, per_output)
    per_late = max(1, math.ceil(output_interval / late_step))
    per_early = per_late * max(1, math.ceil(per_output / per_late))    # a multiple of per_late, dt <= fraction tc
    if per_early == per_late:
        return StepSchedule(dt, per_output, outputs, outputs, dt, per_output)
    return StepSchedule(output_interval / per_early, per_early, outputs, early, output_interval / per_late, per_late)

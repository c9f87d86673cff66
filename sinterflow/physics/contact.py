"""A plain-Python implementation of the sintering contact law, only to cross-check the engine.

It integrates two spheres (radii R1, R2; R* and D = 2 R* as in sinterflow.physics.law) the way
LIGGGHTS' fix nve/sphere does (velocity Verlet: half kick,
drift, force, half kick; the set-up force at step 0 does not update the contact history) with the
normal force of spec section 2 and the rates of spec section 3.  It is deliberately a scalar loop
written from the specification, separate from the C++ model, and never used to produce results.
With mass conservation both radii follow the centre distance (sinterflow.physics.doublet, the engine's
rule), the law's constants keep the initial radii, and the consistent rate sees the overlap's own rate
dδ/dt = -(1 - dR1/dd - dR2/dd) v_n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sinterflow.physics import doublet, law
from sinterflow.physics.analytic import jkr_neck_ratio
from sinterflow.physics.parameters import PairParameters, StepSchedule, sphere_mass, step_schedule

_cbrt = getattr(math, "cbrt", None) or (lambda x: float(np.cbrt(x)))   # math.cbrt from Python 3.11 (both: libm)
_CBRT_2 = _cbrt(2.0)
_CBRT_16 = _cbrt(16.0)


def cbrt_one_to_two(x: float) -> float:
    """The cube root of x in [1, 2], operation for operation the engine's cbrtOneToTwo (the same bits): a
    quadratic start, one Halley step, one Newton step in correction form; within 0.83 ulp of the exact root on
    [1, 2] (libm's cbrt 2.6 ulp) and a third of libm's time in the engine."""
    y = 0.6242545790901809 + x * (0.43554184989996936 - 0.0590105588925602 * x)
    y3 = y * y * y
    y = y * (y3 + 2.0 * x) / (2.0 * y3 + x)
    return y - (y * y * y - x) / (3.0 * y * y)


PI3 = math.pi**3


@dataclass(frozen=True)
class LawConstants:
    """Per-pair constants of the law, computed once (spec 2 and 3)."""

    k1: float
    k2max: float
    kc: float
    gamma_n: float
    fluid_limit: float      # delta_f [m]
    slope: float            # dk [1/m]
    adhesive_force: float   # Fa [N]
    r_star: float
    diameter: float         # D = 2 R*
    consistent: bool
    # reference formulation
    fhat: float
    rho0: float
    rho_vis: float
    k_visc: float           # K of regime 2
    rate3_prefactor: float  # 8 C1 gamma / R*
    # consistent formulation
    a0_squared: float       # (a0/R)^2
    stage2: float           # A in (a1/R)^7 = A t
    stage3: float           # B in (a2/R)^2 = B t


def law_constants(p: PairParameters) -> LawConstants:
    """The constants of the law for one pair of spheres (R1, R2)."""
    r_star = p.effective_radius
    diameter = p.diameter
    k1 = p.loading_stiffness
    k2max = p.unloading_ratio * k1
    fluid_limit = law.fluid_limit_overlap(p.unloading_ratio, p.plasticity_depth, diameter, p.fluid_limit)
    slope = (k2max / k1 - 1.0) / fluid_limit
    gamma, c1, dc, c0 = p.surface_tension, p.fluidity, p.separation_distance, p.compliance
    a0_squared = jkr_neck_ratio(diameter, c0, gamma) ** 2
    rho0, rho_vis = law.reference_thresholds(r_star, c0, gamma, dc)
    if p.formulation == "consistent":
        # spec 3b: Fa is the virgin-branch elastic force at delta0 = D (a0/R)^2
        delta0 = diameter * a0_squared
        dp0 = delta0 / (1.0 + 1.0 / (slope * delta0))
        adhesive_force = k1 * (1.0 + slope * dp0) * (delta0 - dp0)
    else:
        adhesive_force = p.adhesion * diameter
    return LawConstants(
        k1=k1, k2max=k2max, kc=p.cohesion_ratio * k1, gamma_n=p.damping, fluid_limit=fluid_limit, slope=slope,
        adhesive_force=adhesive_force, r_star=r_star, diameter=diameter, consistent=p.formulation == "consistent",
        fhat=p.adhesion,
        rho0=rho0,
        rho_vis=rho_vis,
        k_visc=(63.0 * PI3 / 16.0) ** (2.0 / 7.0) * (dc / r_star) ** (2.0 / 7.0) * (c1 * gamma / r_star) ** (2.0 / 7.0),
        rate3_prefactor=8.0 * c1 * gamma / r_star,
        a0_squared=a0_squared,
        stage2=law.VISCOELASTIC_PREFACTOR * (dc / diameter) ** 2 * (2.0 * c1 * gamma / diameter),
        stage3=8.0 * c1 * gamma / diameter,
    )


def plastic_rate(c: LawConstants, overlap: float, normal_force: float) -> tuple[float, int]:
    """(d delta_p / dt [m/s], regime) at the current overlap and visco-elastic force (spec 3)."""
    if c.consistent:
        ratio_sq = overlap / c.diameter
        if ratio_sq <= c.a0_squared:
            return 0.0, 1
        t2 = ratio_sq**3.5 / c.stage2
        t3 = ratio_sq / c.stage3
        if t2 <= t3:  # the smaller pseudo-time: the stage that reaches this overlap first
            return (2.0 / 7.0) * overlap / t2 * normal_force / c.adhesive_force, 2
        return c.diameter * c.stage3 * normal_force / c.adhesive_force, 3
    rs = c.r_star
    rho = math.sqrt(2.0 * overlap / rs)
    if rho < c.rho0:
        return 0.0, 1
    if rho <= c.rho_vis:
        pseudo_time = (8.0 * overlap / (rs * c.k_visc)) ** 3.5
        return rs * c.k_visc * (2.0 / 7.0) * pseudo_time ** (-5.0 / 7.0) * normal_force / c.fhat, 2
    # theta = atan(rho): cos = 1/sqrt(1 + rho^2), sin = rho cos, tan = rho, and the powers k/3 of (1 + cs) and
    # (2 - cs) from one cube root each: the engine's expressions (normal_model_sintering.h), operation for operation
    cs = 1.0 / math.sqrt(1.0 + rho * rho)
    sn = rho * cs
    u, v = cbrt_one_to_two(1.0 + cs), cbrt_one_to_two(2.0 - cs)
    k1t = rho / 2.0 - (sn / 6.0) * ((2.0 * (2.0 - cs) + (1.0 + cs)) / (1.0 + cs)) * (2.0 - cs)
    p53 = (2.0 - cs) * v * v
    p43 = (1.0 + cs) * u
    theta_dot = c.rate3_prefactor * 2.0 ** (-5.0 / 3.0) * cs * sn / (k1t * k1t * p53 * p43)
    g = (2.0 * rs * (_CBRT_16 / (p43 * v * v)) * sn * cs * theta_dot
         - 4.0 * _CBRT_2 * sn * sn * sn * theta_dot * (cs - 1.0)
         / ((1.0 + cs) * (1.0 + cs) * u * p53))
    return g * 2.0 * rs * normal_force / c.fhat, 3


def consistent_rate(c: LawConstants, overlap: float, fn: float, overlap_rate: float, k2hat: float,
                    dt: float) -> tuple[float, int]:
    """Mean d delta_p/dt over one step of the consistent law (spec 3b), integrated exactly for the
    linear relaxation of f_n.

    With g = d(delta_an)/dt at t*, the law d delta_p/dt = g f_n / Fa relaxes f_n at the rate
    lambda = g k2hat / Fa towards f_ss = Fa (d delta/dt) / g.  While the neck is small lambda dt >> 1
    (t* ~ 1e-9 s at a0) and an Euler step would overshoot; the exact solution over the step is
    Euler's step when lambda dt << 1 and follows the overlap when lambda dt >> 1.
    """
    speed, regime = plastic_rate(c, overlap, c.adhesive_force)   # g [m/s]
    if speed <= 0.0:
        return 0.0, regime
    x = speed * k2hat * dt / c.adhesive_force
    steady = c.adhesive_force * overlap_rate / speed
    increment = overlap_rate * dt - (fn - steady) * math.expm1(-x) / k2hat
    return increment / dt, regime


def contact_force(c: LawConstants, overlap: float, normal_velocity: float, plastic_overlap: float,
                  dt: float, *, published_order: bool = True,
                  overlap_velocity: float | None = None) -> tuple[float, float, float, int]:
    """(force pushing apart [N], f_n [N], updated delta_p [m], regime) for one step (spec 2, steps 1-8).

    k2hat is evaluated from delta_p after the loading-branch update, in the published implementation's order
    (the engine's); published_order=False evaluates it before, only to show where the order matters.
    overlap_velocity is -dδ/dt [m/s] when it differs from the centres' normal_velocity (growing radii).
    """
    k2hat = c.k1 * (1.0 + c.slope * plastic_overlap)
    loading = overlap / (1.0 + 1.0 / (c.slope * overlap))
    plastic_overlap = max(plastic_overlap, min(loading, c.fluid_limit))
    if published_order:
        k2hat = c.k1 * (1.0 + c.slope * plastic_overlap)
    elastic = k2hat * (overlap - plastic_overlap)
    if elastic < -c.kc * overlap:
        plastic_overlap = (1.0 + c.kc / k2hat) * overlap
        elastic = -c.kc * overlap
    fn = elastic - c.gamma_n * normal_velocity
    if c.consistent:
        speed = normal_velocity if overlap_velocity is None else overlap_velocity
        rate, regime = consistent_rate(c, overlap, fn, -speed, k2hat, dt)
    else:
        rate, regime = plastic_rate(c, overlap, fn)
    plastic_overlap = min(max(plastic_overlap + rate * dt, 0.0), c.fluid_limit)
    return fn - c.adhesive_force, fn, plastic_overlap, regime


def integrate_pair(p: PairParameters, *, t_end: float, output_interval: float,
                   dt: float | None = None, published_order: bool = True) -> dict[str, np.ndarray]:
    """Spheres R1, R2 with centres (1 - 1e-5)(R1 + R2) apart, at rest: outputs every output_interval.

    A temperature program (p.temperature_factors) scales C1 and gamma at every step as the engine does.

    neck_ratio is the paper's a/R = sqrt(delta/D); neck_radius is a = sqrt(delta D) [m]; radius1, radius2
    are the spheres' radii [m] and distance the centre distance [m] at each output.
    The steps are the engine's (parameters.step_schedule: the late step after the first collision times);
    dt given: that one step throughout.
    """
    schedule = step_schedule(p, t_end, output_interval)
    outputs = schedule.outputs
    if dt is not None:
        per_output = max(1, round(output_interval / dt))
        dt = output_interval / per_output
        schedule = StepSchedule(dt, per_output, outputs, outputs, dt, per_output)
    dt, per_output = schedule.dt, schedule.per_output
    growing = p.mass_conservation
    volumes = (doublet.engine_volume(p.radius, p.density), doublet.engine_volume(p.second_radius, p.density))
    base = p
    if growing:   # the engine's law constants come from the initial radii (m / rho)^(1/3), as the engine has them
        initial = tuple(doublet.radius_of_volume(v) for v in volumes)
        base = replace(p, radius=initial[0], radius2=None if initial[1] == initial[0] else initial[1])
    c = law_constants(base)
    table = p.temperature_factors
    factors = None

    def scaled_constants(t: float) -> LawConstants:
        nonlocal factors, c
        scaled = table.at(t)
        if scaled != factors:
            factors = scaled
            c = law_constants(replace(base, fluidity=p.fluidity * scaled[0],
                                      surface_tension=p.surface_tension * scaled[1]))
        return c

    if table is not None:
        scaled_constants(0.0)   # the set-up force at step 0 already sees the program at t = 0
    inverse_mass = 1.0 / sphere_mass(p.density, p.radius) + 1.0 / sphere_mass(p.density, p.second_radius)
    contact_distance = p.radius + p.second_radius
    diameter = p.diameter
    distance = (1.0 - law.INITIAL_OVERLAP) * contact_distance   # centre distance
    rel_velocity = 0.0                          # v2 - v1 along the line of centres (> 0 separating)
    plastic = 0.0
    radii = (p.radius, p.second_radius)

    def geometry(distance: float, velocity: float) -> tuple[float, float | None]:
        """(overlap [m], -dδ/dt or None), and the radii the engine would hold, at this centre distance."""
        nonlocal radii
        if not growing:
            return contact_distance - distance, None
        solved = doublet.conserving_radii(volumes[0], volumes[1], distance)
        if solved is None:
            raise ValueError(f"no volume-conserving doublet at the centre distance {distance:g} m")
        radii = solved
        overlap = radii[0] + radii[1] - distance
        return overlap, velocity * (1.0 - doublet.radius_growth(radii[0], radii[1], distance))

    # set-up force: history not updated (LIGGGHTS computes it with shearupdate off)
    overlap, speed = geometry(distance, 0.0)
    force, fn, _, regime = contact_force(c, overlap, 0.0, plastic, dt, overlap_velocity=speed)
    half = 0.5 * dt
    names = ("time_s", "neck_ratio", "plastic_overlap", "normal_force", "regime", "radius1", "radius2", "distance")
    out = {k: np.zeros(outputs + 1) for k in names}
    out["regime"][0] = 1
    out["neck_ratio"][0] = math.sqrt(overlap / diameter)
    out["radius1"][0], out["radius2"][0], out["distance"][0] = radii[0], radii[1], distance
    step = 0
    for k in range(1, outputs + 1):
        if k == schedule.early_outputs + 1:
            # the later, larger step: the engine's set-up run before it recomputes the force (history kept)
            dt, per_output = schedule.dt_late, schedule.per_output_late
            half = 0.5 * dt
            overlap, speed = geometry(distance, rel_velocity)
            if overlap > 0:
                force, fn, _, regime = contact_force(c, overlap, rel_velocity, plastic, dt, overlap_velocity=speed)
            else:
                force = 0.0
        for _ in range(per_output):
            # each particle: v += dt/2 F/m (equal and opposite), so v2 - v1 changes by dt/2 F (1/m1 + 1/m2)
            rel_velocity += half * force * inverse_mass
            distance += dt * rel_velocity
            overlap, speed = geometry(distance, rel_velocity)
            if table is not None:
                # the engine's simulated time of this step's force: ntimestep * dt (sinter_temperature_program.h)
                scaled_constants((step + 1) * dt)
            if overlap > 0:
                force, fn, plastic, regime = contact_force(c, overlap, rel_velocity, plastic, dt,
                                                           published_order=published_order, overlap_velocity=speed)
            else:
                force, fn, plastic, regime = 0.0, 0.0, 0.0, 0
            rel_velocity += half * force * inverse_mass
            step += 1
        overlap = max(overlap, 0.0)
        out["radius1"][k], out["radius2"][k], out["distance"][k] = radii[0], radii[1], distance
        out["time_s"][k] = k * output_interval
        out["neck_ratio"][k] = math.sqrt(overlap / diameter)
        out["plastic_overlap"][k] = plastic
        out["normal_force"][k] = fn
        out["regime"][k] = regime
    out["neck_radius"] = np.sqrt(out["neck_ratio"] ** 2 * diameter * diameter)
    out["dt"] = np.array(schedule.dt)
    out["dt_late"] = np.array(schedule.dt_late)
    return out

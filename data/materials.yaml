# sinterflow's single source of truth for material data and published parameters.
# Every quantity is SI and carries its unit and source.  "paper" is
# Alvarez et al. (2021), "A discrete element method framework for modelling the
# visco-elastic sintering kinetics in virgin and aged polymer powders".
# "spec" is docs/sintering-model.md of the sinterflow specification.

schema: 1

# ---------------------------------------------------------------------------
# System properties (paper Table 1) and the numerical contact law that sinterflow
# uses by default.
# ---------------------------------------------------------------------------
system:
  density:
    value: 1000.0
    unit: kg/m^3
    source: paper Table 1
  # Table 1 sets k1 = beta E R with beta = 1.  With E ~ 2 GPa that gives a collision
  # time near 1e-7 s and ~1e10 steps for a 20 s neck-growth curve.  The paper itself
  # states that the system stiffnesses "only have a negligible effect on the sintering
  # behaviour": sinterflow therefore uses, like the reference implementation's drivers
  # (spec section 4), a numerical stiffness k1 = 10 N/m^2 * R.
  stiffness_per_radius:
    value: 10.0
    unit: N/m^2
    source: spec section 4 (reference drivers); paper Table 1 prints beta*E*R with beta = 1
  unloading_ratio:
    value: 10.0
    unit: "1"
    source: spec section 4 (k2max = 10 k1); paper Table 1 prints k2 = 2.0 k1
  cohesion_ratio:
    value: 1.0
    unit: "1"
    source: paper Table 1 (kc = 1.0 k1)
  restitution:
    value: 0.1
    unit: "1"
    source: paper Table 1
  plasticity_depth:
    value: 1.45
    unit: "1"
    source: spec section 4; with the reference fluid limit full merging ends at a/R = 1.269 ~ 2^(1/3)
  adhesion_ratio:
    value: 0.0016
    unit: 1/m
    note: adhesion per unit length f_a = adhesion_ratio * k1 (reference formulation only)
    source: spec section 4
  timestep_fraction:
    value: 0.02
    unit: "1"
    note: dt = timestep_fraction * tc (tc/50); spec section 4 shows tc/50 is as accurate as tc/1000
    source: paper eq. (14), Table 1
  # A pair's step after its first collision times (sinterflow.physics.parameters.step_schedule).  The
  # adhesive collision and its damped rebound need tc/50; the creep that follows is quasi-static.  Numerical
  # choices, not material data: halving both steps changes a/R by less than 1e-4 for every shipped config
  # (README "Speed", `make bench`); tc/10 is unstable.  late_timestep_fraction <= timestep_fraction keeps one step.
  # Every step is also at most tc2/5, tc2 the collision time at k2max (parameters.STIFF_TIMESTEP_FRACTION).
  late_timestep_fraction:
    value: 0.05
    unit: "1"
    note: dt = late_timestep_fraction * tc (tc/20) after the first early_collision_times collision times
    source: sinterflow's time-step convergence measurements (README "Speed"; tests/test_engine.py)
  early_collision_times:
    value: 100.0
    unit: "1"
    note: the first step lasts at least this many collision times, rounded up to whole output intervals
    source: sinterflow's time-step convergence measurements (README "Speed"; tests/test_engine.py)

# ---------------------------------------------------------------------------
# Powder beds (sinterflow bed): the contact of gravity deposition (LIGGGHTS' stock
# hertz with tangential history and rolling_friction cdt), of the build plate
# (fix wall/gran, the same stock model) and the friction of the sintering stage.
# ---------------------------------------------------------------------------
bed_contact:
  friction_coefficient:
    value: 0.5
    unit: "1"
    source: Silbert et al. (2001), Phys. Rev. E 64, 051302 (frictional spheres, mu = 0.5)
  tangential_stiffness_ratio:
    value: 0.2857142857142857
    unit: "1"
    note: kt = 2/7 k1 in the sintering stage (the sintering law has no tangential stiffness of its own)
    source: Silbert et al. (2001), Phys. Rev. E 64, 051302 (kt = 2/7 kn)
  rolling_friction:
    value: 0.0
    unit: "1"
    note: no measured value for PA12 powder was found, so none is assumed; bed.rolling_friction sets one
    source: none (0 = no rolling resistance)
  deposition_youngs_modulus:
    value: 1.0e6
    unit: Pa
    note: numerical, not PA12's 1.94e9 Pa; settled overlaps stay far below 1 % of R (each run checks and reports it)
    source: sinterflow numerical choice (a Hertz collision time ~2e-5 s instead of ~1e-6 s for R = 32 µm)
  deposition_restitution:
    value: 0.1
    unit: "1"
    source: paper Table 1 (the restitution of the sintering law, reused so that the deposited bed settles fast)

# ---------------------------------------------------------------------------
# Materials (paper Table 2).  compliance is C0 = 1/(2E) as Table 2 lists it
# (the paper's text defines C0 = (1 - nu^2)/E; see spec section 3).
# ---------------------------------------------------------------------------
materials:
  PA12:
    name: polyamide 12 (PA2200)
    youngs_modulus: {value: 1.94e9, unit: Pa, source: paper Table 2}
    surface_tension: {value: 40.0e-3, unit: N/m, source: paper Table 2}
    poisson_ratio: {value: 0.35, unit: "1", source: paper Table 2}
    compliance: {value: 2.58e-10, unit: 1/Pa, source: paper Table 2 (= 1/(2E))}
  PS:
    name: polystyrene
    youngs_modulus: {value: 1.23e9, unit: Pa, source: paper Table 2}
    surface_tension: {value: 35.6e-3, unit: N/m, source: paper Table 2}
    poisson_ratio: {value: 0.34, unit: "1", source: paper Table 2}
    compliance: {value: 4.08e-10, unit: 1/Pa, source: paper Table 2 (= 1/(2E))}
  PEEK:
    name: PEEK 450PF
    youngs_modulus: {value: 3.60e9, unit: Pa, source: paper Table 2}
    surface_tension: {value: 35.0e-3, unit: N/m, source: paper Table 2}
    poisson_ratio: {value: 0.40, unit: "1", source: paper Table 2}
    compliance: {value: 1.39e-10, unit: 1/Pa, source: paper Table 2 (= 1/(2E))}
  PEK:
    name: PEK HP3
    # The paper gives no Table 2 row for PEK HP3; its simulations reuse the PEEK values.
    youngs_modulus: {value: 3.60e9, unit: Pa, source: "paper Table 2 (PEEK 450PF row, assumed)"}
    surface_tension: {value: 35.0e-3, unit: N/m, source: "paper Table 2 (PEEK 450PF row, assumed)"}
    poisson_ratio: {value: 0.40, unit: "1", source: "paper Table 2 (PEEK 450PF row, assumed)"}
    compliance: {value: 1.39e-10, unit: 1/Pa, source: "paper Table 2 (PEEK 450PF row, assumed)"}

# ---------------------------------------------------------------------------
# Published calibrated parameters (paper Tables 4 and 5; reference formulation).
# separation_distance in m, fluidity in the reference formulation's units
# (nominally 1/(Pa s)), cv_percent is the published coefficient of variation.
# ---------------------------------------------------------------------------
published:
  - {material: PA12, state: virgin, radius: 32.1e-6, separation_distance: 0.28e-6, separation_distance_cv_percent: 3.0,
     fluidity: 2.42, fluidity_cv_percent: 1.0, source: paper Tables 4 and 5}
  - {material: PA12, state: aged1, radius: 33.7e-6, separation_distance: 0.29e-6, separation_distance_cv_percent: 2.0,
     fluidity: 1.01, fluidity_cv_percent: 0.1, source: paper Table 5 (radius of the first-aged curve calibrated here)}
  - {material: PA12, state: aged2, radius: 32.1e-6, separation_distance: 0.31e-6, separation_distance_cv_percent: 2.0,
     fluidity: 0.49, fluidity_cv_percent: 0.1, source: paper Table 5 (no curve; radius assumed equal to virgin)}
  - {material: PS, state: virgin, radius: 30.0e-6, separation_distance: 0.15e-6, separation_distance_cv_percent: 1.0,
     fluidity: 65.20, fluidity_cv_percent: 1.0, source: paper Table 4}
  - {material: PS, state: virgin, radius: 60.0e-6, separation_distance: 0.41e-6, separation_distance_cv_percent: 1.0,
     fluidity: 27.20, fluidity_cv_percent: 1.0, source: paper Table 4}
  - {material: PEEK, state: virgin, radius: 25.0e-6, separation_distance: 0.45e-6, separation_distance_cv_percent: 2.0,
     fluidity: 0.30, fluidity_cv_percent: 1.0, source: paper Table 4}
  - {material: PEK, state: virgin, radius: 25.0e-6, separation_distance: 0.31e-6, separation_distance_cv_percent: 2.0,
     fluidity: 0.35, fluidity_cv_percent: 1.0, source: paper Table 4}

# Frenkel viscosities fitted by the paper (spec section 6), Pa s.
frenkel_viscosity:
  - {material: PA12, state: virgin, value: 3355.0, unit: Pa s, source: paper}
  - {material: PS, state: virgin, value: 93.0, unit: Pa s, source: paper}
  - {material: PEEK, state: virgin, value: 23000.0, unit: Pa s, source: paper}
  - {material: PA12, state: aged1, value: 7550.0, unit: Pa s, source: paper}
  - {material: PA12, state: aged2, value: 12500.0, unit: Pa s, source: paper}

# Characteristic times the paper reports (spec section 7), s.
reported_times:
  - {material: PA12, state: virgin, t_vis: 0.5, neck_ratio_at_t_vis: 0.22, t_neck_ratio_1: 3.7, t_full_merging: 5.6}
  - {material: PA12, state: aged1, t_vis: 1.1, t_neck_ratio_1: 7.7}
  - {material: PA12, state: aged2, t_vis: 1.9, t_neck_ratio_1: 13.0}
  - {material: PS, state: virgin, radius: 30.0e-6, t_vis: 0.01, t_full_merging: 0.11}
  - {material: PS, state: virgin, radius: 60.0e-6, t_vis: 0.01, t_full_merging: 0.27}
  - {material: PEEK, state: virgin, t_vis: 12.0}
  - {material: PEK, state: virgin, t_vis: 9.0}

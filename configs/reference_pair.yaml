# The reference two-particle test of the sintering-model specification, section 4:
# two equal spheres, R = 32.1 µm, k1 = 10 R, k2max = 10 k1, kc = k1, phi_f = 1.45, e = 0.1,
# f_a = 0.0016 k1, C0 = 1/(2 * 1.65e9) 1/Pa, gamma = 0.041 N/m, reference formulation, 20 s,
# output every 1/6 s.  Sanity figure: a/R ~ 0.163 at t = 1 s for C1 = 0.1, delta_c = 1e-7 m.
description: spec section 4 reference pair
material: PA12
state: virgin
radius: 32.1e-6              # m
formulation: reference
fluid_limit: reference       # delta_f = k2max/(k2max - k1) phi_f D
parameters:
  fluidity: 0.1              # C1, reference formulation's nominal 1/(Pa s)
  separation_distance: 1.0e-7  # delta_c [m]
contact:
  compliance: 3.0303030303030303e-10   # 1/(2 * 1.65e9) [1/Pa]
  surface_tension: 0.041               # [N/m]
t_end: 20.0                  # s
output_interval: 0.16666666666666666  # s

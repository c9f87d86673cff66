# Polystyrene, R = 30 µm (Hejmady et al. series; a non-isothermal, laser-heated pair).
# PS sinters within ~0.1 s, so the numerical stiffness is raised 100-fold (tc ~ 0.17 ms at R = 30 µm)
# to keep the collision time far below the sintering time; the quasi-static law does not depend on it.
description: PS virgin, R = 30 µm
material: PS
state: virgin
radius: 30.0e-6                 # m
formulation: consistent
# As in the paper, the plasticity depth is set so that merging ends at the measured a/R = 1.1
# (the PS pair does not relax to a sphere): a/R_final^2 = k2max/(k2max - k1) phi_f = 1.1^2.
contact:
  stiffness_per_radius: 1000.0   # N/m^2 (k1 = 1000 R)
  plasticity_depth: 1.089        # phi_f [-] (0.9 * 1.1^2)
parameters:
  # posterior mean of `sinterflow calibrate configs/ps_r30.yaml --formulation consistent`
  # (RMSE 0.0503 in a/R; data/shipped_calibrations.yaml holds its provenance)
  consistent:
    separation_distance: 4.256e-8  # m
    fluidity: 8.670e-4             # 1/(Pa s)
t_end: 1.1                       # s
output_interval: 0.005           # s
calibration:
  data:
    - file: ../data/neck_growth/raw/PS_virgin_R30.00um_Hejmady_Rseries.csv
      radius: 30.0e-6
  parameters:
    consistent:
      separation_distance: {param_min: 1.0e-8, param_max: 9.0e-6, log_scale: true}
      fluidity: {param_min: 1.0e-6, param_max: 1.0e-1, log_scale: true}
    reference:
      separation_distance: {param_min: 1.0e-8, param_max: 9.0e-6, log_scale: true}
      fluidity: {param_min: 1.0e-3, param_max: 1000.0, log_scale: true}
  num_samples: 50
  max_iterations: 40               # an upper bound (measured: 12-14 iterations)
  # The reference posterior is curved: proposals of one Gaussian each reached the ESS in 33 iterations with δc's
  # mean 0.17 std off, 0.86 of its std and a log10 δc-C1 correlation of -0.77 against the exact (grid) posterior's
  # -0.51; with two components 14 iterations, within 0.03 std, 2 % and -0.54 (tests/test_calibration.py)
  max_components: {reference: 2}
  ess_target: 0.3
  tol: 0.05                        # converged: posterior mean and std moved < tol·std, ESS >= 1/tol² = 400
  sigma_start: 0.7
  seed: 1

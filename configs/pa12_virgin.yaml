# Virgin PA12 (PA2200): the paper's calibration curve Exp91D, R = 32.1 µm (raw points).
description: PA12 virgin, Exp91D
material: PA12
state: virgin
radius: 32.1e-6                  # m
formulation: consistent          # calibrate/simulate --formulation reference for the paper's parameterisation
parameters:                      # values used by `sinterflow simulate` (posterior means of a calibration)
  # posterior mean of `sinterflow calibrate configs/pa12_virgin.yaml --formulation consistent`
  # (RMSE 0.0304 in a/R; data/shipped_calibrations.yaml holds its provenance)
  consistent:
    separation_distance: 5.960e-7  # m
    fluidity: 2.720e-5             # 1/(Pa s)
  # reference: the paper's Table 4 values (delta_c = 0.28 µm, C1 = 2.42) unless given here
t_end: 20.0                      # s
output_interval: 0.16666666666666666  # s
calibration:
  data:
    - file: ../data/neck_growth/raw/PA12_virgin_R32.10um_exp91D.csv
      radius: 32.1e-6
  parameters:
    consistent:
      separation_distance: {param_min: 1.0e-8, param_max: 9.0e-6, log_scale: true}
      fluidity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}
    reference:                   # the paper's box (spec section 7)
      separation_distance: {param_min: 1.0e-8, param_max: 9.0e-6, log_scale: true}
      fluidity: {param_min: 1.0e-3, param_max: 10.0, log_scale: true}
  num_samples: 50
  max_iterations: 25               # an upper bound: the run stops when converged (tol)
  ess_target: 0.3
  tol: 0.05                        # converged: posterior mean and std moved < tol·std, ESS >= 1/tol² = 400
  sigma_start: 0.7
  seed: 1

# First-aged PA12 (PA2200 after one build cycle): R = 33.7 µm.  Only a spline-interpolated curve
# exists for this state (derived/, 1/6 s grid; its dip at 16.3-17.0 s is an artefact of the source).
description: PA12 first aged, R = 33.7 µm
material: PA12
state: aged1
radius: 33.7e-6                  # m
formulation: consistent
parameters:
  # posterior mean of `sinterflow calibrate configs/pa12_aged1.yaml --formulation consistent`
  # (RMSE 0.0330 in a/R; data/shipped_calibrations.yaml holds its provenance)
  consistent:
    separation_distance: 6.143e-7  # m
    fluidity: 1.328e-5             # 1/(Pa s)
t_end: 20.0                      # s
output_interval: 0.16666666666666666  # s
calibration:
  data:
    - file: ../data/neck_growth/derived/PA12_aged-1_R33.70um_spline121_MDPM.csv
      radius: 33.7e-6
  parameters:
    consistent:
      separation_distance: {param_min: 1.0e-8, param_max: 9.0e-6, log_scale: true}
      fluidity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}
    reference:
      separation_distance: {param_min: 1.0e-8, param_max: 9.0e-6, log_scale: true}
      fluidity: {param_min: 1.0e-3, param_max: 10.0, log_scale: true}
  num_samples: 50
  max_iterations: 25               # an upper bound: the run stops when converged (tol)
  ess_target: 0.3
  tol: 0.05                        # converged: posterior mean and std moved < tol·std, ESS >= 1/tol² = 400
  sigma_start: 0.7
  seed: 1

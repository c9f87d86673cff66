# Second-aged PA12: no measured curve exists; simulated with the paper's Table 5 values
# (reference formulation: delta_c = 0.31 µm, C1 = 0.49), radius assumed equal to the virgin Exp91D one.
description: PA12 second aged (Table 5, no data)
material: PA12
state: aged2
radius: 32.1e-6                  # m
formulation: reference           # parameters from data/materials.yaml (published)
t_end: 30.0                      # s
output_interval: 0.16666666666666666  # s

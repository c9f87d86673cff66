# PEEK 450PF: no measured curve here; simulated with the paper's Table 4 values (reference formulation:
# delta_c = 0.45 µm, C1 = 0.30), R = 25 µm.
description: PEEK 450PF (Table 4, no data)
material: PEEK
state: virgin
radius: 25.0e-6                  # m
formulation: reference           # parameters from data/materials.yaml (published)
t_end: 120.0                     # s
output_interval: 0.5             # s

# PEK HP3: no measured curve here; simulated with the paper's Table 4 values (reference formulation:
# delta_c = 0.31 µm, C1 = 0.35), R = 25 µm. Table 2 has no PEK row: the PEEK 450PF values are used.
description: PEK HP3 (Table 4, no data)
material: PEK
state: virgin
radius: 25.0e-6                  # m
formulation: reference           # parameters from data/materials.yaml (published)
t_end: 120.0                     # s
output_interval: 0.5             # s

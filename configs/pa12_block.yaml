# A free-standing simple-cubic block of 4 x 4 x 4 virgin PA12 particles (R = 32.1 µm), no gravity: the
# lattice of the many-particle checks (tests/test_particles.py). Nearest neighbours start (1 - 1e-5) 2R apart,
# as in a pair run; second neighbours (face diagonals) touch at a/R = sqrt(2 - sqrt(2)) = 0.77 (t ≈ 2.2 s).
description: PA12 virgin, simple-cubic block 4 x 4 x 4
material: PA12
state: virgin
radius: 32.1e-6                  # m
lattice: {type: sc, n: [4, 4, 4]}   # sc: particles per axis; fcc: unit cells per axis
boundary: free
formulation: consistent
parameters:
  consistent:
    separation_distance: 6.5e-7  # m (posterior mean of the Exp91D calibration, as pa12_virgin.yaml)
    fluidity: 2.7e-5             # 1/(Pa s)
t_end: 3.0                       # s
output_interval: 0.16666666666666666  # s

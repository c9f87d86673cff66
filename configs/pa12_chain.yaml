# A short chain of five virgin PA12 particles of two radii (particles: pa12_chain.csv), free-standing, no
# gravity: every contact sinters on its own history. Law and parameters as configs/pa12_virgin.yaml.
description: PA12 virgin, chain of five particles (R = 32.1 and 24.0 µm)
material: PA12
state: virgin
particles: pa12_chain.csv        # columns x, y, z, radius [m]
boundary: free                   # or periodic, or one per axis: [periodic, free, free] (then give box:)
formulation: consistent
parameters:
  consistent:
    separation_distance: 6.5e-7  # m (posterior mean of the Exp91D calibration, as pa12_virgin.yaml)
    fluidity: 2.7e-5             # 1/(Pa s)
t_end: 2.5                       # s (next-nearest particles of the chain touch at about 2.7 s)
output_interval: 0.16666666666666666  # s

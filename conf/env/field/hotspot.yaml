# The paper's hotspot: one normalised isotropic Gaussian at (0, -50), variance 53.673 m^2 (an
# all-zero estimate then has the paper's RMSE of 2.55e-4 on the 1 m grid).
_target_: stmcts.world.fields.GaussianHotspots
hotspots:
  - mean: [0.0, -50.0]
    variance: 53.673
diffusion: 0.0  # [m^2 per step]

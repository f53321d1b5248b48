# The paper's hotspot spreading like a spill: its variance grows by 0.9 m^2 a step (it doubles
# in the 60-step mission) while its mass stays 1.
_target_: stmcts.world.fields.GaussianHotspots
hotspots:
  - mean: [0.0, -50.0]
    variance: 53.673
diffusion: 0.9  # [m^2 per step]

# A steady solid-body vortex about the centre (spatially varying): at radius 50 m it carries
# the paper's hotspot round the paper's circle, but it shears a wide blob.
_target_: stmcts.world.currents.VortexCurrent
centre: [0.0, 0.0]  # [m]
period: 60.0  # [time steps per revolution]
max_speed: 10.0  # [m per time step]

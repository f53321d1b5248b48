# A separable space-time SE kernel (STAMP): samples weigh exp(-age^2 / 2 l_t^2); dropped below
# min_correlation (with these values: after 6 steps).
_target_: stmcts.models.spacetime.SpaceTimeModel
time_lengthscale: 2.0  # [steps]: l / |v|, the time the current takes to carry the field one length scale
min_correlation: 0.01

# Baseline (a reference): MPTS predicting with the true current, i.e. a perfect forecast.
_target_: stmcts.planners.oracle.Oracle
iterations: 200
rollout_depth: 2
final: pareto_front  # pareto_front | most_visited | best_mean
arv_condition_on_path: true
time_budget_ms: null
backup: sum  # sum (the paper) | horizon
horizon: null  # edges from the root with backup=horizon; null: 1 + rollout_depth
tie_tolerance: 1.0e-06  # values closer than this are ties (0: exact)
arv_compress_above: 64  # more samples: ARV data compressed onto 196 anchors (up to about 2e-6 sigma_f^2 from the exact within 17 m of the robot in the states measured); null: exact
core: compiled  # compiled (Numba) | python (the reference search)
scale_floor: 0.0  # floor on the hotspot objective's span, in sensor-noise std per edge (0: none)
reach: beacon  # beacon: approach the hotspot field's peak, or the last sighting, from beyond reach_radius | none (the paper's)
reach_radius: 20.0  # [m]
information: interest  # interest: ARV weighted by the hotspot field above the detection level | arv (the paper's, Eq. 4)
lookahead: action_index  # action_index (the paper: tau = s) | data_age | an integer tau
predictor: auto  # auto (= median_shift for the oracle) | median_shift | advect

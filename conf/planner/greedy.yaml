# Baseline: no tree; the best single primitive on MPTS's rewards (uniform from their Pareto front).
_target_: stmcts.planners.greedy.Greedy
lookahead: action_index  # action_index | data_age | an integer tau
predictor: median_shift  # median_shift | advect
tie_tolerance: 1.0e-06

# Baseline: no tree; the best single primitive on MPTS's rewards (uniform from their Pareto front).
_target_: stmcts.planners.greedy.Greedy
lookahead: action_index  # action_index | data_age | an integer tau
predictor: auto  # auto (the model's own prediction if it has one, else median_shift, the paper) | median_shift | advect | model
tie_tolerance: 1.0e-06

# Baseline: no tree; the best single primitive on MPTS's rewards (uniform from their Pareto front).
_target_: stmcts.planners.greedy.Greedy
lookahead: action_index  # action_index | data_age | an integer tau
predictor: auto  # auto (the model's own prediction if it has one, else median_shift, the paper) | median_shift | advect | model
tie_tolerance: 1.0e-06
reach: beacon  # beacon: approach the hotspot field's peak, or the last sighting, from beyond reach_radius | none (the paper's)
reach_radius: 20.0  # [m]
information: interest  # interest: ARV weighted by the hotspot field above the detection level | arv (the paper's, Eq. 4)

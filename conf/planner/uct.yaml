# UCT: ARV only, UCB1 selection (Eq. 11), the root child with the highest mean return.
_target_: stmcts.planners.uct.UCT
iterations: 200
rollout_depth: 2
final: best_mean  # pareto_front | most_visited | best_mean
exploration: 1.0  # c in r + c sqrt(2 ln n / n_k)
arv_condition_on_path: true
time_budget_ms: null
backup: sum  # sum (the paper) | horizon
horizon: null  # edges from the root with backup=horizon; null: 1 + rollout_depth
tie_tolerance: 1.0e-06  # values closer than this are ties (0: exact)
arv_compress_above: 64  # more samples: ARV data compressed onto 196 anchors (up to about 2e-6 sigma_f^2 from the exact within 17 m of the robot in the states measured); null: exact
core: compiled  # compiled (Numba) | python (the reference search)
reach: none  # none only: UCT has no hotspot objective (a key so that one override sets every planner's)
information: arv  # arv only (likewise)

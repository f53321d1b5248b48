# Baseline: a boustrophedon sweep of the field, ignoring the data; lanes `spacing` apart.
_target_: stmcts.planners.lawnmower.Lawnmower
spacing: 30.0  # [m]; five lanes: one sweep of the field in the paper's 60 steps
reach: none  # none only: the sweep has no objectives (a key so that one override sets every planner's)
information: arv  # arv only (likewise)

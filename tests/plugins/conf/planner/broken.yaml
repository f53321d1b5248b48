_target_: broken_planner.NotAPlanner

_target_: straight_planner.Straight
turn_penalty: 1.0

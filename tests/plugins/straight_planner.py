from dataclasses import dataclass

import numpy as np

from stmcts.planners.protocol import Decision


@dataclass
class Straight:
    """Always the valid primitive whose end heading turns least."""

    name = "straight"
    turn_penalty: float = 1.0  # a config key of its own: planner.turn_penalty

    def reset(self, ctx):  # once per mission: primitives, grid, bounds, forecast, ...
        self.ctx = ctx

    def plan(self, view, rng):  # view: the model's posterior (view.gp), pose, step t, action s
        lib = self.ctx.library
        valid = np.flatnonzero(lib.valid(view.pose, *self.ctx.bounds))
        if valid.size == 0:
            return Decision(-1)  # the mission turns the robot in place
        return Decision(int(valid[np.argmin(self.turn_penalty * np.abs(lib.ends[valid, 2]))]))

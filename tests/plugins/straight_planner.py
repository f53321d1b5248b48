"""A planner defined outside the package, for the open-interface test: the valid primitive
nearest straight ahead, every time."""

from dataclasses import dataclass

import numpy as np

from stmcts.planners.protocol import Decision


@dataclass
class Straight:
    """Always the valid primitive whose end heading turns least."""

    name = "straight"
    turn_penalty: float = 1.0  # a config key of its own

    def reset(self, ctx):
        self.ctx = ctx

    def plan(self, view, rng):
        lib = self.ctx.library
        valid = np.flatnonzero(lib.valid(view.pose, *self.ctx.bounds))
        if valid.size == 0:
            return Decision(-1)
        k = int(valid[np.argmin(self.turn_penalty * np.abs(lib.ends[valid, 2]))])
        return Decision(k)


class NotAPlanner:
    def reset(self, ctx):
        pass

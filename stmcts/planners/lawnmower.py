"""A baseline that ignores the data: a boustrophedon (lawnmower) sweep of the field.

Lanes run along x, `spacing` apart, the outer ones `spacing / 2` from the edges, in the order
that starts at the corner nearest the robot; at the last lane the sweep runs back. Each
decision takes the valid primitive whose end point is nearest the current waypoint (a lane's
end), and a waypoint counts as reached within one primitive's length.

Spacing. 30 m by default: the robot covers about 12.5 m a step, 750 m in the paper's 60 steps,
and five 120 m lanes 30 m apart with their four 30 m turns take 720 m, one sweep of the field in
one mission. The hotspot can be sensed from about 20 m, so with 30 m between lanes no point of
the field is more than 15 m from the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stmcts.components import check, finite
from stmcts.planners.protocol import Decision, PlannerContext, View
from stmcts.planners.reach import Information, Reach


@dataclass
class Lawnmower:
    """reach and information take the paper's values only (the sweep has no objectives): they are
    keys so that one override sets every planner's."""

    spacing: float = 30.0  # [m] between lanes
    reach: Reach = Reach.none
    information: Information = Information.arv

    name: ClassVar[str] = "lawnmower"
    baseline: ClassVar[bool] = True

    def __post_init__(self) -> None:
        # at most 2 million lanes on the widest field allowed (2e6 m): the route is built at once
        check(finite(self.spacing) and 1.0 <= self.spacing <= 1e6, "spacing", self.spacing, "a distance in [1, 1e6] m")
        check(str(self.reach) == "none", "reach", str(self.reach), "none (the lawnmower has no objectives)")
        check(str(self.information) == "arv", "information", str(self.information), "arv (the lawnmower has no objectives)")

    def reset(self, ctx: PlannerContext) -> None:
        self.ctx = ctx
        self._route: list[np.ndarray] | None = None
        self._next = 0

    def _build_route(self, pose: np.ndarray) -> list[np.ndarray]:
        lo, hi = self.ctx.bounds
        m = min(self.spacing / 2.0, (hi - lo) / 2.0)
        n = max(1, int(math.floor((hi - lo - 2 * m) / self.spacing + 1e-9)) + 1)
        ys = lo + m + self.spacing * np.arange(n)
        xs = (lo + m, hi - m)
        # start at the corner nearest the robot: flip the lanes' order and direction to suit
        if abs(pose[1] - ys[-1]) < abs(pose[1] - ys[0]):
            ys = ys[::-1]
        first = 0 if abs(pose[0] - xs[0]) <= abs(pose[0] - xs[1]) else 1
        route = []
        for i, y in enumerate(ys):
            a = xs[(first + i) % 2]
            b = xs[(first + i + 1) % 2]
            route += [np.array([a, y]), np.array([b, y])]
        return route + route[-2::-1]  # there and back

    def plan(self, view: View, rng: np.random.Generator) -> Decision:
        lib, (lo, hi) = self.ctx.library, self.ctx.bounds
        if self._route is None:
            self._route = self._build_route(view.pose)
        reach = float(np.max(np.hypot(lib.ends[:, 0], lib.ends[:, 1])))
        while np.hypot(*(self._route[self._next % len(self._route)] - view.pose[:2])) <= reach:
            self._next += 1
        goal = self._route[self._next % len(self._route)]
        valid = np.flatnonzero(lib.valid(view.pose, lo, hi, self.ctx.land))
        if valid.size == 0:
            return Decision(-1)
        ends = np.array([lib.end_pose(view.pose, int(k))[:2] for k in valid])
        d = np.hypot(*(ends - goal).T)
        best = np.flatnonzero(d <= d.min() + 1e-9)
        return Decision(int(valid[best[int(rng.integers(best.size))] if best.size > 1 else best[0]]))

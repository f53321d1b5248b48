"""A baseline without a tree: the best single primitive on MPTS's rewards.

Every valid primitive from the pose gets MPTS's reward vector [hotspot(the forecast of the
estimate), ARV]; the pick is uniform from their Pareto front (near-ties included), as MPTS's
final action is. It plans one primitive ahead, where MPTS plans a tree of them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stmcts.components import check, finite
from stmcts.pareto import pareto_front_small, snap_ties
from stmcts.planners.lookahead import Prediction, check_lookahead, lookahead_span, predicted_field
from stmcts.planners.problem import PathProblem
from stmcts.planners.protocol import Decision, PlannerContext, View
from stmcts.planners.reach import Information, Objectives, Reach, check_reach_radius
from stmcts.rewards import PathInformation


@dataclass
class Greedy:
    """reach, reach_radius, information: MPTS's, and at its defaults (:mod:`stmcts.planners.reach`)."""

    lookahead: str = "action_index"
    predictor: Prediction = Prediction.auto
    tie_tolerance: float = 1e-6
    reach: Reach = Reach.beacon
    reach_radius: float = 20.0
    information: Information = Information.interest

    name: ClassVar[str] = "greedy"
    baseline: ClassVar[bool] = True

    def __post_init__(self) -> None:
        self.predictor = Prediction(self.predictor)
        check_lookahead(self.lookahead)
        t = self.tie_tolerance
        check(finite(t) and 0 <= t <= 0.01, "tie_tolerance", t, "a number in [0, 0.01]")
        self.reach, self.information = Reach(self.reach), Information(self.information)
        check_reach_radius(self.reach_radius)

    def reset(self, ctx: PlannerContext) -> None:
        self.ctx = ctx
        self._objectives = Objectives(self.reach, self.reach_radius, self.information, ctx.grid, ctx.sensor_noise_std)

    def plan(self, view: View, rng: np.random.Generator) -> Decision:
        ctx = self.ctx
        field = predicted_field(view.gp, ctx.forecast.on_grid, ctx.grid, self.lookahead, self.predictor, view.t, view.s,
                                view.data_time, view.ahead)
        start, steps = lookahead_span(self.lookahead, view.t, view.s, view.data_time)
        field, weights = self._objectives(view.gp, field, view.pose, start + steps, ctx.forecast)
        info = PathInformation(view.gp, ctx.library, weights=weights)
        problem = PathProblem(ctx.library, ctx.bounds, info, field, ctx.grid, land=ctx.land)
        root = problem.root(view.pose)
        acts = np.flatnonzero(root.valid)
        if acts.size == 0:
            return Decision(-1)
        R = [list(problem.rewards(root, int(k))[0]) for k in acts]
        # both objectives on [0, 1] over the candidates, so the tolerance is relative
        cols = np.array(R)
        span = np.ptp(cols, axis=0)
        scaled = [[(v - lo) / s if s > 0 else 0.0 for v, lo, s in zip(r, cols.min(axis=0), span)] for r in R]
        front = pareto_front_small(snap_ties(scaled, self.tie_tolerance) if self.tie_tolerance > 0 else scaled)
        i = front[int(rng.integers(len(front)))]
        peak = tuple(float(v) for v in ctx.grid.points()[int(np.argmax(field))])
        return Decision(int(acts[i]), R[i][0], R[i][1], len(front), iterations=len(acts), field_peak=peak)

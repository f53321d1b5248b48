"""MPTS, model-predictive tree search: [hotspot(the estimate predicted ahead with the *forecast*
current), ARV], Pareto-UCB selection (Eq. 5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stmcts.planners.lookahead import Prediction, check_lookahead, lookahead_span, predicted_field
from stmcts.planners.pareto import ParetoMCTS
from stmcts.planners.protocol import View
from stmcts.planners.reach import Information, Reach


@dataclass
class MPTS(ParetoMCTS):
    """lookahead: 'action_index' (the paper: the s-th action of a step uses the forecast τ = s
        steps ahead), 'data_age' (to t + s from the time of the model's data), or an integer τ.
    predictor: auto (the model's own prediction where it has one, model=transport; else the
        paper's median_shift), median_shift, advect (semi-Lagrangian), or model.
    """

    lookahead: str = "action_index"
    predictor: Prediction = Prediction.auto
    # Not the paper's (none, arv): measured, they find the hotspot again and keep it, with every
    # model (docs/robustness.md); +experiment=paper sets the paper's.
    reach: Reach = Reach.beacon
    information: Information = Information.interest

    name: ClassVar[str] = "mpts"

    def __post_init__(self) -> None:
        super().__post_init__()
        self.predictor = Prediction(self.predictor)
        check_lookahead(self.lookahead)

    def velocity(self, t: int) -> np.ndarray:
        """(ny, nx, 2) current the prediction uses at step t: the forecast."""
        return self.ctx.forecast.on_grid(t)

    def point_velocity(self):
        """What carries a sighting on: the forecast, v̂(t, xy)."""
        return self.ctx.forecast

    def field_time(self, view: View) -> float:
        """The time the hotspot field describes: the look-ahead's target."""
        start, steps = lookahead_span(self.lookahead, view.t, view.s, view.data_time)
        return start + steps

    def hotspot_field(self, view: View) -> np.ndarray | None:
        return predicted_field(view.gp, self.velocity, self.ctx.grid, self.lookahead, self.predictor, view.t, view.s,
                               view.data_time, view.ahead)

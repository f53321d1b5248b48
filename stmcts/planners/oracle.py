"""A reference, not a fair competitor: MPTS with the true current and a noise-free forecast.

The gap between MPTS and the oracle is what a perfect forecast would be worth. The oracle
always predicts on the grid with the true current (``predictor=auto`` is the median shift for
it, whatever the model): a model's own prediction would use the forecast. The model itself is
the mission's, so with ``model=transport`` its samples are still carried by the forecast."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stmcts.components import check
from stmcts.planners.lookahead import Prediction, predicted_field
from stmcts.planners.mpts import MPTS
from stmcts.planners.protocol import View


@dataclass
class Oracle(MPTS):
    name: ClassVar[str] = "oracle"
    baseline: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check(self.predictor is not Prediction.model, "predictor", str(self.predictor),
              "auto, median_shift or advect (the oracle predicts with the true current, not the model)")

    def velocity(self, t: int) -> np.ndarray:
        grid = self.ctx.grid
        return self.ctx.true_current(t, self._grid_points).reshape(*grid.shape, 2)

    def point_velocity(self):
        """What carries a sighting on: the true current."""
        return self.ctx.true_current

    def hotspot_field(self, view: View) -> np.ndarray | None:
        return predicted_field(view.gp, self.velocity, self.ctx.grid, self.lookahead, self.predictor, view.t, view.s,
                               view.data_time, None)

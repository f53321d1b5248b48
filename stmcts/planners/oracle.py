"""A reference, not a fair competitor: MPTS with the true current and a noise-free forecast.

The gap between MPTS and the oracle is what a perfect forecast would be worth."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stmcts.planners.mpts import MPTS


@dataclass
class Oracle(MPTS):
    name: ClassVar[str] = "oracle"
    baseline: ClassVar[bool] = True

    def velocity(self, t: int) -> np.ndarray:
        grid = self.ctx.grid
        return self.ctx.true_current(t, self._grid_points).reshape(*grid.shape, 2)

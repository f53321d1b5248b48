"""Pareto MCTS: [hotspot(current estimate), ARV], Pareto-UCB selection (Eq. 5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from stmcts.components import nonnegative
from stmcts.planners.protocol import View
from stmcts.planners.tree import TreePlanner


@dataclass
class ParetoMCTS(TreePlanner):
    """The hotspot reward averages the GP's current estimate over the path.

    scale_floor: floor on the hotspot objective's span per edge, in units of the sensor's noise
        std: a spread of the (predicted) field smaller than that is not worth steering for, so
        an estimate fitted to noise alone does not span [0, 1]. 0: none (scale-free, the paper).
    """

    scale_floor: float = 0.0

    name: ClassVar[str] = "pareto"

    def __post_init__(self) -> None:
        super().__post_init__()
        nonnegative("scale_floor", self.scale_floor)

    def span_floor(self) -> tuple[float, ...]:
        return (self.scale_floor * self.ctx.sensor_noise_std, 0.0)

    def hotspot_field(self, view: View) -> np.ndarray | None:
        return view.gp.predict_mean_grid(self.ctx.grid.axis)

"""Pareto MCTS: [hotspot(current estimate), ARV], Pareto-UCB selection (Eq. 5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from typing import Callable

from stmcts.components import check, finite, nonnegative
from stmcts.planners.protocol import PlannerContext, View
from stmcts.planners.reach import Beacon, Information, Reach, detection_level, interest_weights, shows_hotspot
from stmcts.planners.tree import TreePlanner
from stmcts.world.grid import Bilinear


@dataclass
class ParetoMCTS(TreePlanner):
    """The hotspot reward averages the GP's current estimate over the path.

    scale_floor: floor on the hotspot objective's span per edge, in units of the sensor's noise
        std: a spread of the (predicted) field smaller than that is not worth steering for, so
        an estimate fitted to noise alone does not span [0, 1]. 0: none (scale-free, the paper).
    reach: none (the paper) or beacon: beyond reach_radius of the hotspot field's peak, or of
        the last sighting, approach it (:mod:`stmcts.planners.reach`).
    reach_radius: [m] the distance from the peak beyond which the beacon steers.
    information: arv (the paper's, Eq. 4) or interest (ARV weighted by the hotspot field).
    """

    scale_floor: float = 0.0
    reach: Reach = Reach.none
    reach_radius: float = 20.0
    information: Information = Information.arv

    name: ClassVar[str] = "pareto"

    def __post_init__(self) -> None:
        super().__post_init__()
        nonnegative("scale_floor", self.scale_floor)
        self.reach, self.information = Reach(self.reach), Information(self.information)
        r = self.reach_radius
        check(finite(r) and 0 < r <= 1e6, "reach_radius", r, "a distance in (0, 1e6] m")

    def reset(self, ctx: PlannerContext) -> None:
        super().reset(ctx)
        self._beacon = Beacon(self.reach_radius, ctx.grid)
        self._level = detection_level(ctx.sensor_noise_std)

    def field_time(self, view: View) -> float:
        """The time step the hotspot field describes: the present, for the current estimate."""
        return float(view.t)

    def point_velocity(self) -> Callable[[int, np.ndarray], np.ndarray] | None:
        """What carries a sighting on: nothing (Pareto MCTS has no forecast)."""
        return None

    def objectives(self, view: View, field: np.ndarray) -> tuple[np.ndarray, Bilinear | None]:
        if self.reach is Reach.none and self.information is Information.arv:
            return field, None  # the paper's
        shown = shows_hotspot(view.gp, field, self._level)
        weights = interest_weights(field, self.ctx.grid, self._level) if shown and self.information is Information.interest else None
        if self.reach is Reach.beacon:
            field = self._beacon.field(field, shown, view.pose, self.field_time(view), self.point_velocity())
        return field, weights

    def span_floor(self) -> tuple[float, ...]:
        return (self.scale_floor * self.ctx.sensor_noise_std, 0.0)

    def hotspot_field(self, view: View) -> np.ndarray | None:
        return view.gp.predict_mean_grid(self.ctx.grid.axis)

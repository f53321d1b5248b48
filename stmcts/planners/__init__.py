"""UCT, Pareto MCTS and MPTS: one search (:mod:`stmcts.planners.search`), three reward vectors.

=========  ==================================  ============  ===============
planner    reward vector                       selection     final action
=========  ==================================  ============  ===============
uct        [ARV]                               UCB1          best mean
pareto     [hotspot(estimate), ARV]            Pareto-UCB    Pareto front
mpts       [hotspot(forecast τ ahead), ARV]    Pareto-UCB    Pareto front
=========  ==================================  ============  ===============

The planners see the GP, the primitive library and the *forecast* current; never the truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Callable

import numpy as np

from stmcts.env import Grid, bilinear
from stmcts.gp import GaussianProcess
from stmcts.planners.search import FinalRule, Problem, SearchParams, SearchResult, Selection, search
from stmcts.predictor import PredictorKind, predict
from stmcts.primitives import PrimitiveLibrary, inside
from stmcts.rewards import ArvFactors, Conditioning, PathInformation

__all__ = [
    "FinalRule", "PathProblem", "Planner", "PlannerKind", "Problem", "RobotState", "SearchParams",
    "SearchResult", "Selection", "search",
]


class PlannerKind(StrEnum):
    uct = "uct"
    pareto = "pareto"
    mpts = "mpts"


@dataclass(frozen=True)
class RobotState:
    """A search state: pose (3,), validity (K,) and reward vectors (K, D) of every primitive
    from here, and what a child needs: the placed points (K, M, 2), the ARV conditioning of
    this node and the batch factors that extend it."""

    pose: np.ndarray
    valid: np.ndarray
    rewards: np.ndarray
    points: np.ndarray
    cond: Conditioning
    factors: ArvFactors


class PathProblem:
    """The informative-path-planning problem of one decision, for :func:`search`.

    Objectives, in order: [hotspot] if a field is given, then ARV (the paper's [f_hotspot, f_ARV]).
    All K primitives are evaluated together when a state is created (one kernel call, one
    batched solve), so taking an action in the search is an index look-up.
    """

    def __init__(
        self,
        library: PrimitiveLibrary,
        bounds: tuple[float, float],
        info: PathInformation,
        field: np.ndarray | None,
        grid: Grid,
        condition_on_path: bool = True,
    ):
        self.library = library
        self.lo, self.hi = bounds
        self.info = info
        self.field = field
        self.grid = grid
        self.condition_on_path = condition_on_path
        self.n_actions = library.size
        self.n_objectives = 2 if field is not None else 1
        self._weights = info.mask / library.counts[:, None]  # (K, M): mean over real points

    def state_at(self, pose: np.ndarray, cond: Conditioning) -> RobotState:
        pts = self.library.place_points(pose)
        valid = inside(pts, self.lo, self.hi)
        arv, factors = self.info.batch(cond, pts)
        if self.field is None:
            rewards = arv[:, None]
        else:
            hot = np.sum(bilinear(self.field, self.grid, pts) * self._weights, axis=1)  # Eq. (3)
            rewards = np.column_stack([hot, arv])
        return RobotState(pose, valid, rewards, pts, cond, factors)

    def root(self, pose: np.ndarray) -> RobotState:
        return self.state_at(np.asarray(pose, dtype=float), self.info.root)

    def valid(self, state: RobotState) -> np.ndarray:
        return state.valid

    def step(self, state: RobotState, action: int, need_next: bool) -> tuple[np.ndarray, RobotState | None]:
        r = state.rewards[action]
        if not need_next:
            return r, None
        if self.condition_on_path:
            X = state.points[action, : self.library.counts[action]]
            cond = self.info.extend(state.cond, state.factors, action, X)
        else:
            cond = self.info.root
        return r, self.state_at(self.library.end_pose(state.pose, action), cond)


def lookahead_steps(lookahead: str | int, action_index: int) -> int:
    """τ for the s-th action of a time step: s itself ('action_index', the paper) or a fixed int."""
    if lookahead == "action_index":
        return action_index
    return int(lookahead)


@dataclass
class Planner:
    """Plans one action: builds the rewards from the model (and forecast), then searches."""

    kind: PlannerKind
    params: SearchParams
    library: PrimitiveLibrary
    grid: Grid
    bounds: tuple[float, float]
    lookahead: str = "action_index"
    predictor: PredictorKind = PredictorKind.median_shift
    condition_on_path: bool = True
    forecast_on_grid: Callable[[int], np.ndarray] | None = None  # t -> (ny, nx, 2) forecast v̂

    def __post_init__(self) -> None:
        self._grid_points = self.grid.points()

    def hotspot_field(self, gp: GaussianProcess, t: int, action_index: int) -> np.ndarray | None:
        """The field the hotspot reward averages: none (UCT), the estimate (Pareto MCTS), or the
        estimate predicted τ steps ahead with the forecast current (MPTS)."""
        if self.kind is PlannerKind.uct:
            return None
        estimate = gp.predict_mean(self._grid_points).reshape(self.grid.shape)
        if self.kind is PlannerKind.pareto:
            return estimate
        tau = lookahead_steps(self.lookahead, action_index)
        if tau == 0:
            return estimate
        if self.forecast_on_grid is None:
            raise ValueError("MPTS needs a forecast current")
        return predict(estimate, self.forecast_on_grid, t, tau, self.grid, self.predictor)

    def problem(self, gp: GaussianProcess, t: int, action_index: int) -> PathProblem:
        info = PathInformation(gp, self.library.points, self.library.counts)
        field = self.hotspot_field(gp, t, action_index)
        return PathProblem(self.library, self.bounds, info, field, self.grid, self.condition_on_path)

    def plan(self, gp: GaussianProcess, pose: np.ndarray, t: int, action_index: int, rng: np.random.Generator) -> "Decision":
        problem = self.problem(gp, t, action_index)
        result = search(problem, problem.root(pose), self.params, rng)
        peak = None
        if problem.field is not None:  # where the (predicted) hotspot reward is highest, for plots
            peak = tuple(self._grid_points[int(np.argmax(problem.field))])
        return Decision(result, peak)


@dataclass(frozen=True)
class Decision:
    """A planned action: the search's result and the peak (x, y) [m] of the field the hotspot
    reward averaged (the estimate for Pareto MCTS, its forecast for MPTS; None for UCT)."""

    result: SearchResult
    field_peak: tuple[float, float] | None


#: Child selection per planner (the final-action rule comes from the config: conf/planner/*.yaml).
SELECTION: dict[PlannerKind, Selection] = {
    PlannerKind.uct: Selection.ucb1,
    PlannerKind.pareto: Selection.pareto_ucb,
    PlannerKind.mpts: Selection.pareto_ucb,
}

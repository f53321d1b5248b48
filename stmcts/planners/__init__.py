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

from stmcts.world.grid import Bilinear, Grid
from stmcts.gp import GaussianProcess
from stmcts.planners.search import (
    Backup, FinalRule, Problem, RandomRollout, SearchParams, SearchResult, Selection, search,
)
from stmcts.predictor import PredictorKind, predict
from stmcts.primitives import PrimitiveLibrary, inside
from stmcts.rewards import ArvFactors, Conditioning, PathInformation

__all__ = [
    "Backup", "FinalRule", "PathProblem", "Planner", "PlannerKind", "Problem", "RandomRollout", "RobotState", "SearchParams",
    "SearchResult", "Selection", "search",
]


class PlannerKind(StrEnum):
    uct = "uct"
    pareto = "pareto"
    mpts = "mpts"


@dataclass(frozen=True)
class RobotState:
    """A search state: the pose (3,), the validity (K,) of every primitive from here, and the
    ARV conditioning of this node (its data and path). ``points`` (K, M, 2) holds the placed
    primitives when validity needed them (near the field's edge); elsewhere each primitive is
    placed when it is taken."""

    pose: np.ndarray
    valid: np.ndarray
    cond: Conditioning
    points: np.ndarray | None = None

    def placed(self, library: PrimitiveLibrary, k: int) -> np.ndarray:
        """World points (counts[k], 2) of primitive k from this state."""
        if self.points is None:
            return library.place_points(self.pose, k)
        return self.points[k, : library.counts[k]]


class PathProblem:
    """The informative-path-planning problem of one decision, for :func:`search`.

    Objectives, in order: [hotspot] if a field is given, then ARV (the paper's [f_hotspot, f_ARV]).
    Each primitive is evaluated when the search takes it from a state, in expansion or in a
    rollout. Evaluating all K of a node's primitives at once would mostly be wasted: most nodes
    are never expanded, and the others get two or three of their children.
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
        self._hotspot = Bilinear(field, grid) if field is not None else None
        self._all_valid = np.ones(library.size, dtype=bool)  # shared by every state inside the field
        self._all_actions = np.arange(library.size)
        self._all_valid.flags.writeable = self._all_actions.flags.writeable = False

    def state_at(self, pose: np.ndarray, cond: Conditioning) -> RobotState:
        if self.library.all_inside(pose, self.lo, self.hi):
            return RobotState(pose, self._all_valid, cond)
        pts = self.library.place_points(pose)
        return RobotState(pose, inside(pts, self.lo, self.hi), cond, pts)

    def root(self, pose: np.ndarray) -> RobotState:
        return self.state_at(np.asarray(pose, dtype=float), self.info.root)

    def valid(self, state: RobotState) -> np.ndarray:
        return state.valid

    def rewards(self, state: RobotState, k: int) -> tuple[tuple[float, ...], ArvFactors, np.ndarray]:
        """Reward vector of primitive k from state, its ARV factors and its points."""
        X = state.placed(self.library, k)
        value, factors = self.info.single(state.cond, k, X)
        return self._vector(X, value), factors, X

    def _vector(self, X: np.ndarray, arv: float) -> tuple[float, ...]:
        if self._hotspot is None:
            return (arv,)
        return (self._hotspot.mean(X), arv)  # Eq. (3)

    def step(self, state: RobotState, action: int) -> tuple[tuple[float, ...], RobotState]:
        r, factors, X = self.rewards(state, action)
        cond = self.info.extend(state.cond, factors, X) if self.condition_on_path else self.info.root
        return r, self.state_at(self.library.end_pose(state.pose, action), cond)

    def rollout(self, state: RobotState, depth: int, rng: np.random.Generator) -> list[float]:
        """:class:`RandomRollout`'s rollout, with the same draws and rewards, minus the states.

        A rollout takes one primitive per step, so only that one is placed and evaluated. Its
        last step needs no conditioning of its own either: the ARV of primitive a right after
        primitive b comes from b's factors by one Schur complement (:meth:`arv_after`).
        """
        G = [0.0] * self.n_objectives
        for j in range(depth):
            acts = self._all_actions if state.valid is self._all_valid else np.flatnonzero(state.valid)
            if acts.size == 0:
                break
            a = int(acts[rng.integers(acts.size)])
            if j > 0 and j + 1 == depth and self.condition_on_path:  # after b, given state.cond
                X = state.placed(self.library, a)
                r = self._vector(X, self.info.arv_after(state.cond, factors, b, a, X))
            else:
                r, factors, X = self.rewards(state, a)
            for i, v in enumerate(r):
                G[i] += v
            if j + 1 < depth:
                cond = state.cond
                if self.condition_on_path and j + 2 < depth:  # the next step is not the last
                    cond = self.info.extend(cond, factors, X)
                state, b = self.state_at(self.library.end_pose(state.pose, a), cond), a
        return G


def lookahead_span(lookahead: str | int, t: int, action_index: int, data_time: float | None = None) -> tuple[float, float]:
    """(start, steps) of the look-ahead for the s-th action of step t: the prediction starts from
    the estimate at time `start` and runs `steps` steps of the forecast.

    * 'action_index' (the paper): from t, τ = s steps, for a GP that holds only step t's data.
    * 'data_age': the same target t + s, but from the time the model's data describe
      (`data_time`, the mean step of its samples): with a window that still holds step t − 1's
      samples, the estimate shows the hotspot where it was, and the prediction must first carry
      it to t.
    * an integer τ: from t, τ steps, for every action.
    """
    if lookahead == "action_index":
        return float(t), float(action_index)
    if lookahead == "data_age":
        start = float(t) if data_time is None else min(float(data_time), float(t))
        return start, float(t + action_index) - start
    return float(t), float(int(lookahead))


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

    def hotspot_field(self, gp: GaussianProcess, t: int, action_index: int, data_time: float | None = None) -> np.ndarray | None:
        """The field the hotspot reward averages: none (UCT), the estimate (Pareto MCTS), or the
        estimate predicted ahead with the forecast current (MPTS; :func:`lookahead_span`)."""
        if self.kind is PlannerKind.uct:
            return None
        estimate = gp.predict_mean_grid(self.grid.axis)
        if self.kind is PlannerKind.pareto:
            return estimate
        start, steps = lookahead_span(self.lookahead, t, action_index, data_time)
        if steps == 0:
            return estimate
        if self.forecast_on_grid is None:
            raise ValueError("MPTS needs a forecast current")
        return predict(estimate, self.forecast_on_grid, start, steps, self.grid, self.predictor)

    def problem(self, gp: GaussianProcess, t: int, action_index: int, data_time: float | None = None) -> PathProblem:
        info = PathInformation(gp, self.library)
        field = self.hotspot_field(gp, t, action_index, data_time)
        return PathProblem(self.library, self.bounds, info, field, self.grid, self.condition_on_path)

    def plan(
        self, gp: GaussianProcess, pose: np.ndarray, t: int, action_index: int, rng: np.random.Generator,
        data_time: float | None = None,
    ) -> "Decision":
        """The action for the s-th move of step t; `data_time` is the mean step of the model's
        samples (for ``lookahead='data_age'``)."""
        problem = self.problem(gp, t, action_index, data_time)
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

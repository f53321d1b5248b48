"""The informative-path-planning problem of one decision, in the form :func:`search` takes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stmcts.primitives import PrimitiveLibrary, inside
from stmcts.rewards import ArvFactors, Conditioning, PathInformation
from stmcts.world.grid import Bilinear, Grid
from stmcts.world.land import Land


@dataclass(frozen=True)
class RobotState:
    """A search state: the pose (3,), the validity (K,) of every primitive from here, and the
    ARV conditioning of this node (its data and path). ``points`` (K, M, 2) holds the placed
    primitives when validity needed them (near the field's edge or land); elsewhere each
    primitive is placed when it is taken."""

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
    A primitive is valid when it stays inside `bounds` and off `land` (None: no land).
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
        land: Land | None = None,
    ):
        self.library = library
        self.lo, self.hi = bounds
        self.land = land
        self.info = info
        self.field = field
        self.grid = grid
        self.condition_on_path = condition_on_path
        self.n_actions = library.size
        self.n_objectives = 2 if field is not None else 1
        self._hotspot = Bilinear(field, grid) if field is not None else None
        self._all_valid = np.ones(library.size, dtype=bool)  # shared by every state clear of edges and land
        self._all_actions = np.arange(library.size)
        self._all_valid.flags.writeable = self._all_actions.flags.writeable = False

    def state_at(self, pose: np.ndarray, cond: Conditioning) -> RobotState:
        if self.library.all_inside(pose, self.lo, self.hi, self.land):
            return RobotState(pose, self._all_valid, cond)
        pts = self.library.place_points(pose)
        return RobotState(pose, inside(pts, self.lo, self.hi, self.land), cond, pts)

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
        """The rewards of `action` from state and the state it leads to (compiled twin: ``_expand``
        in :mod:`stmcts.planners.core.tree`)."""
        r, factors, X = self.rewards(state, action)
        cond = self.info.extend(state.cond, factors, X) if self.condition_on_path else self.info.root
        return r, self.state_at(self.library.end_pose(state.pose, action), cond)

    def rollout(self, state: RobotState, depth: int, rng: np.random.Generator) -> list[float]:
        """:class:`RandomRollout`'s rollout, with the same draws and rewards, minus the states.

        A rollout takes one primitive per step, so only that one is placed and evaluated. Its
        last step needs no conditioning of its own either: the ARV of primitive a right after
        primitive b comes from b's factors by one Schur complement (:meth:`arv_after`). Compiled
        twin: ``_rollout`` in :mod:`stmcts.planners.core.tree`.
        """
        G = [0.0] * self.n_objectives
        for j in range(depth):
            acts = self._all_actions if state.valid is self._all_valid else np.flatnonzero(state.valid)
            if acts.size == 0:
                break
            a = int(acts[rng.integers(acts.size)])
            if j > 0 and j + 1 == depth and self.condition_on_path:  # after b, given state.cond
                X = state.placed(self.library, a)
                r = self._vector(X, self.info.arv_after(state.cond, factors, b, a, X))  # noqa: F821 - set at j - 1
            else:
                r, factors, X = self.rewards(state, a)
            for i, v in enumerate(r):
                G[i] += v
            if j + 1 < depth:
                cond = state.cond
                if self.condition_on_path and j + 2 < depth:  # the next step is not the last
                    cond = self.info.extend(cond, factors, X)
                state, b = self.state_at(self.library.end_pose(state.pose, a), cond), a  # noqa: F841 - read at j + 1
        return G

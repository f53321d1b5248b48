"""The paper's model: a spatial GP of the last `window` actions' samples (sliding)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from stmcts.components import check
from stmcts.gp import GaussianProcess
from stmcts.models.protocol import ModelContext


@dataclass
class WindowModel:
    """A spatial GP fitted to the samples of the last `window` actions (5: one time step's worth,
    sliding, so the model is never empty at the start of a step; the paper resets it every
    step). ``window=null`` keeps every sample: the GP then grows by rank-m Cholesky updates
    (unless the hyperparameters are refitted)."""

    window: int | None = 5  # [actions]; null: every sample

    def __post_init__(self) -> None:
        if self.window is not None:
            check(self.window >= 1, "window", self.window, "null or an integer >= 1")

    def reset(self, ctx: ModelContext) -> None:
        self.ctx = ctx
        self.gp: GaussianProcess = ctx.new_gp()
        self._actions: deque[tuple[np.ndarray, np.ndarray, int]] = deque(maxlen=self.window)
        self._time_sum, self._count = 0.0, 0  # over every sample kept with window=null

    def observe(self, X: np.ndarray, y: np.ndarray, t: int) -> None:
        self._time_sum += t * X.shape[0]
        self._count += X.shape[0]
        if self.window is None and not self.ctx.optimize:
            self.gp.update(X, y)  # every sample kept, θ fixed: a rank-m update of the factor
            return
        self._actions.append((X, y, t))
        Xw = np.vstack([a[0] for a in self._actions])
        yw = np.concatenate([a[1] for a in self._actions])
        self.gp.fit(Xw, yw, optimize=self.ctx.optimize and Xw.shape[0] > 0)

    def at(self, t: int) -> GaussianProcess:
        return self.gp

    def data_time(self, t: int) -> float | None:
        if self.window is None:
            return self._time_sum / self._count if self._count else None
        n = sum(a[0].shape[0] for a in self._actions)
        return sum(a[2] * a[0].shape[0] for a in self._actions) / n if n else None

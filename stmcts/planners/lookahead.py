"""The look-ahead of MPTS (Sec. IV-A, Eq. 12): which forecast of the field a decision rewards."""

from __future__ import annotations

from typing import Callable

import numpy as np

from stmcts.components import check
from stmcts.predictor import PredictorKind, predict
from stmcts.world.grid import Grid

MAX_LOOKAHEAD = 1000  # steps


def check_lookahead(value: str) -> None:
    ok = value in ("action_index", "data_age") or (value.isdigit() and int(value) <= MAX_LOOKAHEAD)
    check(ok, "lookahead", value, f"'action_index', 'data_age' or an integer in [0, {MAX_LOOKAHEAD}]")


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


def predicted_field(
    estimate: np.ndarray, velocity_at: Callable[[int], np.ndarray], grid: Grid, lookahead: str, predictor: PredictorKind,
    t: int, s: int, data_time: float | None,
) -> np.ndarray:
    """The estimate (ny, nx) carried ahead by `velocity_at` (t -> (ny, nx, 2)) as `lookahead` says."""
    start, steps = lookahead_span(lookahead, t, s, data_time)
    if steps == 0:
        return estimate
    return predict(estimate, velocity_at, start, steps, grid, predictor)

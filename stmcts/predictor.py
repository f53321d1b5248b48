"""The environment simulator (Sec. IV-A): from an estimate on the grid and the *forecast*
current, predict the field 1, 2, ... steps ahead.

Two predictors:

* ``median_shift`` (the paper, Sec. V-A): cells whose estimate exceeds the median of the field
  are displaced by the forecast current at that cell, and the field is rebuilt on the grid by
  bilinear splatting; cells that receive nothing keep the median (the field's background).
* ``advect``: semi-Lagrangian, f̂^{t+1}(x) = f̂^t(x − v̂(t, x)); also right for currents that
  vary in space.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import StrEnum

import numpy as np

from stmcts.world.grid import Grid, bilinear


class PredictorKind(StrEnum):
    median_shift = "median_shift"
    advect = "advect"


def median_shift(field: np.ndarray, velocity: np.ndarray, grid: Grid) -> np.ndarray:
    """One step of the paper's predictor. field (ny, nx); velocity (ny, nx, 2) [m/step].

    Compiled (:func:`stmcts.splat.median_shift_splat`, the same arithmetic in the same order, so
    the same bits as :func:`median_shift_reference`, tested); the reference where Numba is missing."""
    fast = _compiled()
    if fast is None:
        return median_shift_reference(field, velocity, grid)
    field = np.ascontiguousarray(field, dtype=float)
    med = float(np.median(field))
    out = np.where(field > med, med, field)
    fast(field, np.ascontiguousarray(velocity, dtype=float), float(grid.spacing), med, out)
    return out


_KERNEL: list = []


def _compiled():
    if not _KERNEL:
        try:
            from stmcts.splat import splat

            _KERNEL.append(splat)
        except Exception:  # noqa: BLE001 - no Numba: the reference
            _KERNEL.append(None)
    return _KERNEL[0]


def median_shift_reference(field: np.ndarray, velocity: np.ndarray, grid: Grid) -> np.ndarray:
    """:func:`median_shift` in numpy (the reference its compiled twin,
    :func:`stmcts.splat.median_shift_splat`, is tested against)."""
    med = float(np.median(field))
    hot = field > med
    out = np.where(hot, med, field)
    if not hot.any():
        return out
    iy, ix = np.nonzero(hot)
    vals = field[iy, ix]
    # target position in cell units
    u = ix + velocity[iy, ix, 0] / grid.spacing
    v = iy + velocity[iy, ix, 1] / grid.spacing
    i0, j0 = np.floor(u).astype(np.intp), np.floor(v).astype(np.intp)
    fu, fv = u - i0, v - j0
    ny, nx = field.shape
    acc = np.zeros(field.size)
    wsum = np.zeros(field.size)
    for di, dj, w in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
        ii, jj = i0 + di, j0 + dj
        ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        flat = jj[ok] * nx + ii[ok]
        acc += np.bincount(flat, w[ok] * vals[ok], minlength=field.size)
        wsum += np.bincount(flat, w[ok], minlength=field.size)
    acc, wsum = acc.reshape(field.shape), wsum.reshape(field.shape)
    # Normalised splatting; a cell covered by less than a quarter of a source cell stays background.
    covered = wsum > 0.25
    out[covered] = np.maximum(acc[covered] / wsum[covered], med)
    return out


def advect(field: np.ndarray, velocity: np.ndarray, grid: Grid) -> np.ndarray:
    """One semi-Lagrangian step: sample the field upstream at x − v̂(x) (bilinear, edge-clamped)."""
    pts = grid.points() - velocity.reshape(-1, 2)
    return bilinear(field, grid, pts).reshape(field.shape)


PREDICTORS: dict[PredictorKind, Callable[[np.ndarray, np.ndarray, Grid], np.ndarray]] = {
    PredictorKind.median_shift: median_shift,
    PredictorKind.advect: advect,
}


def predict(
    estimate: np.ndarray,
    velocity_at: Callable[[int], np.ndarray],
    t0: float,
    steps: float,
    grid: Grid,
    kind: PredictorKind = PredictorKind.median_shift,
) -> np.ndarray:
    """f̂ at time t0 + steps from the estimate at time t0, by the predictor applied once per
    time step [k, k + 1] the interval crosses, with the forecast velocity on the grid
    `velocity_at(k)` (ny, nx, 2) [m per step] times the fraction of that step inside the
    interval. For integer t0 and steps: `steps` whole steps, the k-th with v̂(t0 + k)."""
    step = PREDICTORS[PredictorKind(kind)]
    field = np.asarray(estimate, dtype=float)
    t, end = float(t0), float(t0) + float(steps)
    while t < end - 1e-9:
        k = max(math.floor(t + 1e-9), 0)
        nxt = min(float(k + 1), end)
        frac = nxt - t
        v = velocity_at(k)
        field = step(field, v if frac == 1.0 else frac * v, grid)
        t = nxt
    return field

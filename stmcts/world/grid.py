"""The evaluation and prediction grid, bilinear interpolation on it, and the RMSE."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grid:
    """A regular square grid over [lo, hi]^2 with the given spacing (both ends included).

    Arrays on the grid have shape (ny, nx) and are indexed [iy, ix].
    """

    lo: float = -75.0
    hi: float = 75.0
    spacing: float = 1.0

    @property
    def axis(self) -> np.ndarray:
        n = int(round((self.hi - self.lo) / self.spacing)) + 1
        return self.lo + self.spacing * np.arange(n)

    @property
    def shape(self) -> tuple[int, int]:
        n = self.axis.size
        return (n, n)

    def points(self) -> np.ndarray:
        """(ny*nx, 2) cell centres [m], row-major (y outer, x inner)."""
        gx, gy = np.meshgrid(self.axis, self.axis)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(n,) bool: points of xy (n, 2) inside the closed field."""
        xy = np.asarray(xy, dtype=float)
        return np.all((xy >= self.lo) & (xy <= self.hi), axis=-1)


def bilinear(field: np.ndarray, grid: Grid, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a grid field (ny, nx) at points xy (..., 2) [m].

    Points outside the grid take the value of the nearest edge cell.
    """
    return Bilinear(field, grid)(xy)


class Bilinear:
    """Bilinear interpolation of one grid field, tabulated for many small queries (the tree
    search's hotspot reward): each cell's coefficients (f00, f01 − f00, f10 − f00,
    f11 − f10 − f01 + f00) are stored once, so a query is one gather and one contraction.
    Points outside the grid take the value of the nearest edge cell."""

    def __init__(self, field: np.ndarray, grid: Grid):
        f00, f01, f10, f11 = field[:-1, :-1], field[:-1, 1:], field[1:, :-1], field[1:, 1:]
        self.table = np.stack([f00, f01 - f00, f10 - f00, f11 - f10 - f01 + f00], axis=-1).reshape(-1, 4)
        self.lo, self.spacing, self.n = grid.lo, grid.spacing, field.shape[0]
        self._stride = np.array([1, self.n - 1])  # (i, j) -> cell j * (n - 1) + i

    def _terms(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For points xy (m, 2): their cells' coefficients (m, 4) and the monomials
        (1, fu, fv, fu·fv) (m, 4) of their positions in the cell."""
        uv = (xy - self.lo) / self.spacing
        np.maximum(uv, 0.0, out=uv)
        np.minimum(uv, self.n - 1.0, out=uv)
        ij = uv.astype(np.intp)
        np.minimum(ij, self.n - 2, out=ij)
        uv -= ij  # (fu, fv)
        w = np.empty((xy.shape[0], 4))
        w[:, 0] = 1.0
        w[:, 1:3] = uv
        np.multiply(uv[:, 0], uv[:, 1], out=w[:, 3])
        return self.table[ij @ self._stride], w

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """The interpolated field at points xy (..., 2) [m]."""
        xy = np.asarray(xy, dtype=float)
        c, w = self._terms(xy.reshape(-1, 2))
        return np.einsum("ij,ij->i", c, w).reshape(xy.shape[:-1])

    def mean(self, xy: np.ndarray) -> float:
        """Mean of the interpolated field over the points xy (m, 2) [m], in one contraction."""
        c, w = self._terms(xy)
        return float(np.einsum("ij,ij->", c, w)) / xy.shape[0]


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Root mean square error between two fields of equal shape."""
    d = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    return float(np.sqrt(np.mean(d * d)))
